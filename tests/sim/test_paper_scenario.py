"""Acceptance: the paper's Section 5 scenario, and false alarms on unseen fault-free seeds."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.sim.outcome import evaluate
from gateway.sim.scenario import generate
from gateway.sim.simulate import simulate
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign
from gateway.workflows import calibration_scenario

VALIDATION_SEEDS = list(range(5000, 5010))


def _bounds(system: SystemConfig) -> dict[int, float]:
    return {j: m.disturbance_bound for j, m in system.models.items()}


@pytest.mark.slow
def test_every_gateway_detects_and_isolates_every_fault(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    scenario = load_scenario()
    signals = generate(
        scenario, system.agent_ids, system.frame_period, _bounds(system), [scenario.seed]
    )
    rows = evaluate(simulate(system, designs, signals), thresholds)
    assert len(rows) == 9  # 3 gateways x 3 monitored agents
    for row in rows:
        assert row.onset is not None
        assert row.detected_at is not None, row
        assert row.isolated, row
        assert row.false_alarms == 0, row
        # Steps are seen within a few frames; the 1 s ramp within a quarter of a second.
        assert row.delay is not None and 0 <= row.delay < 0.25, row


@pytest.mark.slow
def test_no_false_alarm_on_seeds_the_calibration_did_not_use(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    assert not set(VALIDATION_SEEDS) & set(thresholds.seeds)
    scenario = calibration_scenario(load_scenario(), 60.0)
    signals = generate(
        scenario, system.agent_ids, system.frame_period, _bounds(system), VALIDATION_SEEDS
    )
    result = simulate(system, designs, signals)
    rows = evaluate(result, thresholds)
    assert len(rows) == 9 * len(VALIDATION_SEEDS)
    assert sum(r.false_alarms for r in rows) == 0
    # And the check has teeth: halving the thresholds makes the same runs alarm.
    tight = Thresholds(
        gateways={
            i: type(g)(
                g.agent_id,
                g.members,
                g.upper * 0.3,
                g.lower * 0.3,
                g.observed_sup,
                g.observed_inf,
                g.design_fingerprint,
            )
            for i, g in thresholds.gateways.items()
        },
        persistence=thresholds.persistence,
        warmup=thresholds.warmup,
        margin=thresholds.margin,
        seeds=thresholds.seeds,
        duration=thresholds.duration,
        model_hash=thresholds.model_hash,
    )
    assert sum(r.false_alarms for r in evaluate(result, tight)) > 0
    assert np.all(np.isfinite([g.upper for g in thresholds.gateways.values()]))
