"""PNG figures of residuals against thresholds, one per gateway (the paper's Figs 5, 7-9)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on a rig PC or in CI
import matplotlib.pyplot as plt
import numpy as np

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
) -> list[Path]:
    """One PNG per gateway: each monitored agent's residual, its band and the fault onsets."""
    output_dir(out_dir, "figures directory")
    t = result.signals.t
    onsets = scenario.fault_onsets()
    paths: list[Path] = []
    for i, r in sorted(result.residuals.items()):
        th = thresholds.gateways[i]
        members = result.members[i]
        fig, axes = plt.subplots(len(members), 1, figsize=(9, 2.3 * len(members)), sharex=True)
        axes_list = np.atleast_1d(axes)
        for q, (ax, j) in enumerate(zip(axes_list, members, strict=True)):
            ax.plot(t, r[:, run, q], lw=0.7, color="tab:blue", label=f"r_{i}{q + 1} (agent {j})")
            ax.axhline(th.upper[q], color="tab:red", lw=0.8, ls="--", label="thresholds")
            ax.axhline(th.lower[q], color="tab:red", lw=0.8, ls="--")
            if j in onsets:
                ax.axvline(onsets[j], color="k", lw=0.8, ls=":", label=f"fault of agent {j}")
            ax.set_ylabel(f"agent {j}")
            ax.legend(loc="best", fontsize=7)
            ax.grid(alpha=0.3)
        axes_list[-1].set_xlabel("time [s]")
        fig.suptitle(f"Gateway of agent {i}: residuals against thresholds ({scenario.name})")
        fig.tight_layout()
        path = out_dir / f"residuals_agent{i}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
