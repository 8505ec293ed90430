"""PNG figures of residuals against thresholds, one per gateway (the paper's Figs 5, 7-9)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on a rig PC or in CI
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from gateway.fdi.thresholds import Thresholds
from gateway.sim.scenario import Scenario
from gateway.sim.simulate import SimulationResult
from gateway.store.artifacts import output_dir


def residual_figures(
    result: SimulationResult,
    thresholds: Thresholds,
    scenario: Scenario,
    out_dir: Path,
    run: int = 0,
    alarms: Mapping[int, NDArray[np.bool_]] | None = None,
) -> list[Path]:
    """One PNG per gateway (:func:`residual_figure`), ``residuals_agent<i>.png``."""
    output_dir(out_dir, "figures directory")
    paths: list[Path] = []
    for i in sorted(result.residuals):
        fig = residual_figure(result, thresholds, scenario, i, run, alarms)
        path = out_dir / f"residuals_agent{i}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def residual_figure(
    result: SimulationResult,
    thresholds: Thresholds,
    scenario: Scenario,
    gateway: int,
    run: int = 0,
    alarms: Mapping[int, NDArray[np.bool_]] | None = None,
) -> Figure:
    """Gateway ``gateway``'s residuals, one axis per monitored agent: the residual, both
    thresholds (always inside the y-range), the scenario's fault onset and, with ``alarms``
    (:func:`gateway.sim.outcome.alarm_series`), where the alarm was first raised."""
    t = result.signals.t
    onsets = scenario.fault_onsets()
    r = result.residuals[gateway]
    th = thresholds.gateways[gateway]
    members = result.members[gateway]
    fig, axes = plt.subplots(len(members), 1, figsize=(9, 2.3 * len(members)), sharex=True)
    axes_list = np.atleast_1d(axes)
    for q, (ax, j) in enumerate(zip(axes_list, members, strict=True)):
        series = r[:, run, q]
        ax.plot(t, series, lw=0.7, color="tab:blue", label=f"residual, agent {j}")
        ax.axhline(th.upper[q], color="tab:red", lw=0.8, ls="--", label="thresholds")
        ax.axhline(th.lower[q], color="tab:red", lw=0.8, ls="--")
        if j in onsets:
            ax.axvline(onsets[j], color="k", lw=0.8, ls=":", label=f"fault at {onsets[j]:g} s")
        if alarms is not None:
            raised = np.flatnonzero(alarms[gateway][:, run, q])
            if raised.size:
                first = float(t[raised[0]])
                ax.axvline(first, color="tab:red", lw=1.0, label=f"alarm at {first:.3f} s")
        finite = series[np.isfinite(series)]
        low = min(float(th.lower[q]), float(finite.min()) if finite.size else 0.0)
        high = max(float(th.upper[q]), float(finite.max()) if finite.size else 0.0)
        pad = 0.05 * (high - low) or 1e-9
        ax.set_ylim(low - pad, high + pad)
        ax.set_ylabel(f"r, agent {j} [cmd]")
        ax.legend(loc="best", fontsize=7)
        ax.grid(alpha=0.3)
    axes_list[-1].set_xlabel("time [s]")
    fig.suptitle(f"Gateway of agent {gateway}: residuals against thresholds ({scenario.name})")
    fig.tight_layout()
    return fig
