"""Fault confirmation on the bus: a persistent fault is one FAULT, held until it has healed;
the per-cycle decision rides along in ``GW_Status`` ``TestFailed``.

Status frames are decoded with cantools from the DBC, on the embedded bus, for scenarios
written for these tests.
"""

from __future__ import annotations

import pytest
from status_tap import fault_episodes, tapped_run

from gateway.fdi.monitor import MonitorConfig
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign

JAM = Scenario(
    "test-jam", duration=8.0, faults=(FaultSpec(3, "jam", onset=2.0, size=0.0),), seed=41
)
STEP_THAT_ENDS = Scenario(
    "test-step-ends",
    duration=6.0,
    faults=(FaultSpec(1, "step", onset=2.0, size=0.3, end=3.0),),
    seed=41,
)


def test_a_jam_is_one_fault_held_while_it_lasts(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    tap = tapped_run(system, designs, thresholds, JAM)
    onset = round(2.0 / system.frame_period)
    for gateway in system.agent_ids:
        h = tap.history(gateway, 3)
        assert fault_episodes(h) == 1, gateway
        first = next(c for c, s, _ in h if s == "FAULT")
        assert onset <= first < onset + 100, (gateway, first)
        assert all(s == "FAULT" for c, s, _ in h if c >= first), gateway
        # The per-cycle decision still dips during the jam: on the bus in TestFailed.
        held = [failed for c, s, failed in h if c >= first]
        assert any(held) and not all(held), gateway
        # The other agents stay OK.
        for other in (1, 2):
            assert fault_episodes(tap.history(gateway, other)) == 0, (gateway, other)


def test_without_confirmation_the_same_jam_flickers(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    tap = tapped_run(system, designs, thresholds, JAM, MonitorConfig(heal_seconds=0.0))
    for gateway in system.agent_ids:
        h = tap.history(gateway, 3)
        assert fault_episodes(h) > 5, gateway
        # heal 0: the verdict is the per-cycle decision.
        assert all((s == "FAULT") == failed for _, s, failed in h), gateway


@pytest.mark.parametrize("heal_seconds", [0.5, 1.0])
def test_a_fault_that_ends_heals_after_the_heal_time(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    heal_seconds: float,
) -> None:
    monitor = MonitorConfig(heal_seconds=heal_seconds)
    tap = tapped_run(system, designs, thresholds, STEP_THAT_ENDS, monitor)
    heal = round(heal_seconds / system.frame_period)
    end = round(3.0 / system.frame_period)
    for gateway in system.agent_ids:
        h = tap.history(gateway, 1)
        assert fault_episodes(h) == 1, gateway
        last_failed = max(c for c, _, failed in h if failed)
        healed = next(c for c, s, _ in h if s == "OK" and c > end)
        # The decision clears within ~50 cycles of the end; the verdict heal cycles later.
        assert end <= last_failed < end + 60, (gateway, last_failed)
        assert last_failed + heal <= healed <= last_failed + heal + 20, (gateway, healed)
