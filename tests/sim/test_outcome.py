"""The one judge of a diagnosis (offline, on the bus, in a replay): per fault interval, for
every fault kind, for faults that end and for several faults at once.

The unit cases give ``outcomes`` alarm states made by hand; the end-to-end case runs a scenario
written for this test (not a shipped preset) offline and on the embedded bus.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from numpy.typing import NDArray

from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run, bus_outcomes
from gateway.sim.outcome import Outcome, evaluate, fault_intervals, outcomes, summary_ok
from gateway.sim.scenario import FaultSpec, Scenario, generate
from gateway.sim.simulate import simulate
from gateway.synthesis.design import FilterDesign

CYCLES = 100
T = np.arange(CYCLES) * 0.01
IDS = (1, 2, 3)
MEMBERS = {1: (1, 2, 3)}  # one gateway that monitors every agent


def _mask(*ranges: tuple[int, int]) -> NDArray[np.bool_]:
    m = np.zeros(CYCLES, dtype=bool)
    for a, b in ranges:
        m[a:b] = True
    return m


def _judge(
    faulty: dict[int, NDArray[np.bool_]], alarm: dict[int, NDArray[np.bool_]]
) -> dict[int, Outcome]:
    """Rows of gateway 1 (one run) about each agent, from per-agent masks."""
    f = np.stack([faulty.get(j, _mask()) for j in IDS], axis=-1)[:, None, :]
    a = np.stack([alarm.get(j, _mask()) for j in IDS], axis=-1)[:, None, :]
    return {r.monitored: r for r in outcomes(T, {1: a}, MEMBERS, f, IDS)}


def test_fault_intervals_are_the_maximal_runs_of_the_mask() -> None:
    assert fault_intervals(_mask()) == []
    assert fault_intervals(_mask((0, 5), (7, 8), (99, 100))) == [(0, 5), (7, 8), (99, 100)]
    assert fault_intervals(np.ones(4, dtype=bool)) == [(0, 4)]


def test_an_alarm_still_up_after_its_fault_ended_is_the_fault_not_a_false_alarm() -> None:
    rows = _judge({2: _mask((10, 20))}, {2: _mask((13, 25))})
    r = rows[2]
    assert (r.onset, r.detected_at, r.missed, r.isolated, r.false_alarms) == (
        T[10],
        T[13],
        0,
        True,
        0,
    )
    assert r.delay == pytest.approx(0.03)
    assert all(rows[j].false_alarms == 0 and rows[j].isolated is None for j in (1, 3))


def test_an_alarm_that_rises_after_the_fault_ended_is_false() -> None:
    r = _judge({2: _mask((10, 20))}, {2: _mask((13, 18), (30, 35))})[2]
    assert (r.missed, r.isolated, r.false_alarms) == (0, True, 1)


def test_a_fault_that_comes_back_is_judged_per_interval() -> None:
    faulty = {1: _mask((10, 20), (50, 60))}
    both = _judge(faulty, {1: _mask((12, 21), (52, 58))})[1]
    assert (both.detected_at, both.missed, both.isolated, both.false_alarms) == (T[12], 0, True, 0)
    second_missed = _judge(faulty, {1: _mask((12, 21))})[1]
    assert (second_missed.detected_at, second_missed.missed, second_missed.isolated) == (
        T[12],
        1,
        False,
    )
    first_missed = _judge(faulty, {1: _mask((52, 58))})[1]
    assert (first_missed.detected_at, first_missed.missed, first_missed.isolated) == (
        None,
        1,
        False,
    )


def test_several_faults_at_once_are_each_right_while_their_agent_is_faulty() -> None:
    faulty = {1: _mask((10, 40)), 3: _mask((20, 60))}
    rows = _judge(faulty, {1: _mask((11, 41)), 3: _mask((22, 61))})
    assert [(rows[j].isolated, rows[j].false_alarms) for j in IDS] == [
        (True, 0),
        (None, 0),
        (True, 0),
    ]
    # Agent 3 blamed before its own fault began, during agent 1's: wrong for both rows.
    rows = _judge(faulty, {1: _mask((11, 41)), 3: _mask((15, 61))})
    assert (rows[1].isolated, rows[3].isolated, rows[3].false_alarms) == (False, True, 1)
    # A healthy agent blamed during a fault: that fault is not isolated.
    rows = _judge(faulty, {1: _mask((11, 41)), 2: _mask((30, 31)), 3: _mask((22, 61))})
    assert (rows[1].isolated, rows[3].isolated, rows[2].false_alarms) == (False, False, 1)


def test_an_alarm_up_before_the_onset_is_false_and_then_detects() -> None:
    r = _judge({1: _mask((30, 100))}, {1: _mask((25, 100))})[1]
    assert (r.detected_at, r.false_alarms, r.isolated) == (T[30], 1, True)


# --- the truth table: where a fault is present, by its specification --------------------------


def test_faulty_is_the_specified_window_for_every_kind(system: SystemConfig) -> None:
    faults = (
        FaultSpec(1, "oscillation", onset=0.5, size=0.2, end=1.5, frequency_hz=1.0),
        FaultSpec(2, "jam", onset=0.3, size=0.0, end=0.9),
        FaultSpec(3, "sensor_bias", onset=1.2, size=0.05),
        FaultSpec(2, "loss_of_effectiveness", onset=1.0, size=0.5, end=1.8),
    )
    scenario = Scenario("kinds", duration=2.0, faults=faults, seed=3)
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    signals = generate(scenario, system.agent_ids, 0.001, bounds, [3])
    t = signals.t
    expected = np.zeros((t.size, 3), dtype=bool)
    for fault in faults:
        expected[:, system.agent_ids.index(fault.agent)] |= fault.active(t)
    np.testing.assert_array_equal(signals.faulty[:, 0, :], expected)
    # The values alone miss a cycle where the oscillation is 0 (its onset): faulty all the same.
    assert signals.f[500, 0, 0] == 0.0 and signals.faulty[500, 0, 0]


# --- end to end: the same scenario judged offline and on the bus ------------------------------

MIXED = Scenario(
    "test-mixed-kinds",
    duration=12.0,
    faults=(
        FaultSpec(1, "step", onset=2.0, size=0.3, end=4.0),  # intermittent: it ends
        FaultSpec(2, "sensor_bias", onset=5.5, size=0.05, end=7.5),
        FaultSpec(3, "jam", onset=9.0, size=0.0),
    ),
    seed=41,
)


def test_a_scenario_of_every_kind_is_judged_alike_offline_and_on_the_bus(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
) -> None:
    hil = build_and_run(
        system, designs, thresholds, MIXED, channel=f"outcome-{threading.get_ident()}"
    )
    bus = bus_outcomes(hil.observer, hil.signals, hil.cycles, system)
    offline = evaluate(simulate(system, designs, hil.signals), thresholds)
    for rows, where in ((bus, "bus"), (offline, "offline")):
        faulty_rows = [r for r in rows if r.onset is not None]
        # Every gateway that monitors a faulty agent has a row for it.
        assert len(faulty_rows) == sum(
            len(system.topology.monitored(i)) for i in system.agent_ids
        ), where
        assert summary_ok(rows), (where, [r for r in rows if r.false_alarms or r.isolated is False])
    # The bus's old table (the additive fault only) took the sensor bias and the jam for
    # healthy: on this run it counted their alarms as false.
    zeros = np.zeros_like(hil.signals.present)
    additive_only = dataclasses.replace(hil.signals, jam=zeros, sensor=zeros * 0.0, present=zeros)
    old = bus_outcomes(hil.observer, additive_only, hil.cycles, system)
    assert sum(r.false_alarms for r in old) > 0
