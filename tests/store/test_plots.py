"""The residual figures: both thresholds inside the y-range, the fault onset and the first
alarm marked, units on the axes (read off the matplotlib figure, not the PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import scenario_signals
from gateway.sim.outcome import alarm_series
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.sim.simulate import simulate
from gateway.store.plots import residual_figure, residual_figures
from gateway.synthesis.design import FilterDesign

SCENARIO = Scenario(
    "plots", duration=3.0, seed=8, faults=(FaultSpec(agent=2, kind="step", onset=2.0, size=0.3),)
)


def test_thresholds_in_range_onset_and_alarm_marked_units_named(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    result = simulate(system, designs, scenario_signals(system, SCENARIO))
    alarms = alarm_series(result, thresholds)
    fig = residual_figure(result, thresholds, SCENARIO, 1, alarms=alarms)
    th = thresholds.gateways[1]
    for q, ax in enumerate(fig.axes):
        low, high = ax.get_ylim()
        assert low < th.lower[q] and th.upper[q] < high, (q, (low, high))
        assert ax.get_ylabel().endswith("[cmd]")
    labels = {q: [line.get_label() for line in ax.get_lines()] for q, ax in enumerate(fig.axes)}
    q2 = designs[1].members.index(2)
    assert "fault at 2 s" in labels[q2]
    alarm = [label for label in labels[q2] if label.startswith("alarm at ")]
    assert len(alarm) == 1 and 2.0 < float(alarm[0].split()[2]) < 2.02, alarm
    others = [q for q in labels if q != q2]
    assert all(not any(x.startswith("alarm") for x in labels[q]) for q in others)
    assert fig.axes[-1].get_xlabel() == "time [s]"
    plt.close(fig)
    paths = residual_figures(result, thresholds, SCENARIO, tmp_path, alarms=alarms)
    assert [p.name for p in paths] == [f"residuals_agent{i}.png" for i in (1, 2, 3)]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert np.isfinite(result.residuals[1]).all()
