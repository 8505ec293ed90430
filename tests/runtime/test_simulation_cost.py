"""``simulation_cost``: the figures ``hil-fdi bench --simulation`` prints (no limit asserted)."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.model.system import SystemConfig
from gateway.runtime.bench import simulation_cost
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign


def test_simulation_cost_times_one_run_and_a_batch(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    scenario = dataclasses.replace(load_scenario(), duration=0.2, faults=())
    cost = simulation_cost(system, designs, scenario, batch=3, repeats=2)
    assert (cost.duration, cost.batch, cost.repeats) == (0.2, 3, 2)
    assert cost.single_seconds > 0 and cost.batch_seconds > 0 and cost.first_call_seconds > 0
    assert cost.single == pytest.approx(0.2 / cost.single_seconds)
    assert cost.batched == pytest.approx(3 * 0.2 / cost.batch_seconds)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cost.batch = 4  # type: ignore[misc]
