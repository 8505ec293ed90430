"""Seeded jitter on the embedded bus: the injector alone, then on the rig.

The injector (:class:`JitterInjector`) is checked against counts done here (binomial bounds,
a uniform delay histogram), the rig's bus by its own frames: every frame the run logged, in
send order, with their timestamps and counters.
"""

from __future__ import annotations

import itertools
import math
import threading
from collections import Counter
from dataclasses import dataclass

import can
import numpy as np
import pytest
from numpy.typing import NDArray

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import AgentState
from gateway.errors import ConfigError
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.jitter import BusJitter, JitterCounts, JitterInjector
from gateway.runtime.rig import build_and_run, bus_outcomes, status_history
from gateway.sim.outcome import Outcome
from gateway.sim.scenario import Scenario
from gateway.store.config import load_scenario, preset_path
from gateway.synthesis.design import FilterDesign
from gateway.workflows import DEMO_SCENARIO

# --- BusJitter ---------------------------------------------------------------------------------


def test_defaults_are_the_issues_figures() -> None:
    jitter = BusJitter(seed=2022)
    assert (jitter.delay_fraction, jitter.max_delay_cycles, jitter.drop_fraction) == (
        0.05,
        5,
        0.001,
    )
    with pytest.raises(TypeError):
        BusJitter()  # type: ignore[call-arg]  # no default seed: a run says which one it used


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"delay_fraction": 1.5}, "jitter.delay_fraction: expected a fraction in [0, 1], got 1.5"),
        (
            {"delay_fraction": -0.1},
            "jitter.delay_fraction: expected a fraction in [0, 1], got -0.1",
        ),
        (
            {"delay_fraction": math.nan},
            "jitter.delay_fraction: expected a fraction in [0, 1], got nan",
        ),
        (
            {"delay_fraction": "0.1"},
            "jitter.delay_fraction: expected a fraction in [0, 1], got '0.1'",
        ),
        ({"drop_fraction": 2}, "jitter.drop_fraction: expected a fraction in [0, 1], got 2"),
        ({"drop_fraction": True}, "jitter.drop_fraction: expected a fraction in [0, 1], got True"),
        (
            {"delay_fraction": 0.7, "drop_fraction": 0.4},
            "jitter: expected delay_fraction + drop_fraction <= 1 (a frame is delayed, dropped or"
            " on time), got 0.7 + 0.4",
        ),
        ({"max_delay_cycles": 0}, "jitter.max_delay_cycles: expected an integer >= 1, got 0"),
        ({"max_delay_cycles": 2.0}, "jitter.max_delay_cycles: expected an integer >= 1, got 2.0"),
        ({"seed": -1}, "jitter.seed: expected an integer >= 0, got -1"),
        ({"seed": 1.0}, "jitter.seed: expected an integer >= 0, got 1.0"),
    ],
)
def test_bad_values_are_refused_with_field_expectation_and_value(
    kwargs: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        BusJitter(**{"seed": 1, **kwargs})  # type: ignore[arg-type]
    assert str(exc.value) == message


def test_it_is_a_frozen_value() -> None:
    jitter = BusJitter(seed=1)
    with pytest.raises(AttributeError):
        jitter.seed = 2  # type: ignore[misc]
    assert jitter == BusJitter(seed=1)


# --- JitterInjector ------------------------------------------------------------------------------


def _play(jitter: BusJitter, cycles: int, per_cycle: int = 3) -> list[tuple[int, int, str]]:
    """Offer ``per_cycle`` frames a cycle; (sent at cycle, frame's cycle, name) in send order.

    As the runner does: at each cycle first what is due, then that cycle's own frames.
    """
    injector: JitterInjector[tuple[int, str]] = JitterInjector(jitter)
    sent: list[tuple[int, int, str]] = []
    for k in range(cycles):
        sent += [(k, c, name) for c, name in injector.due(k)]
        for n in range(per_cycle):
            if injector.offer((k, f"f{n}"), k):
                sent.append((k, k, f"f{n}"))
    return sent


def test_same_seed_same_decisions_other_seed_others() -> None:
    a = _play(BusJitter(seed=7, delay_fraction=0.2), 2000)
    assert a == _play(BusJitter(seed=7, delay_fraction=0.2), 2000)
    assert a != _play(BusJitter(seed=8, delay_fraction=0.2), 2000)


def test_a_delayed_frame_comes_after_its_delay_in_hold_order_and_once() -> None:
    jitter = BusJitter(seed=3, delay_fraction=0.3, max_delay_cycles=4, drop_fraction=0.0)
    cycles = 3000
    injector: JitterInjector[tuple[int, int]] = JitterInjector(jitter)
    held: list[tuple[int, int]] = []
    returned: list[tuple[int, int]] = []
    for k in range(cycles):
        due = injector.due(k)
        assert all(1 <= k - c <= 4 for c, _ in due)
        # Frames due in the same cycle leave in the order they were held.
        order = [item for item in held if item in due]
        assert due == order
        returned += due
        for n in range(3):
            if not injector.offer((k, n), k):
                held.append((k, n))
    counts = injector.counts
    assert counts.offered == 3 * cycles
    assert counts.delayed == len(held)
    assert counts.dropped == 0
    # Held at the end: only frames of the last 4 cycles, never returned.
    assert len(set(returned)) == len(returned) and set(returned) <= set(held)
    left = set(held) - set(returned)
    assert counts.undelivered == len(left)
    assert all(c >= cycles - 4 for c, _ in left)


def test_observed_fractions_and_delays_match_the_configuration() -> None:
    jitter = BusJitter(seed=2022)  # 5 % delayed by 1..5 cycles, 0.1 % dropped
    cycles = 100_000
    injector: JitterInjector[tuple[int, int]] = JitterInjector(jitter)
    delays: Counter[int] = Counter()
    for k in range(cycles):
        for c, _ in injector.due(k):
            delays[k - c] += 1
        for n in range(3):
            injector.offer((k, n), k)
    counts = injector.counts
    n = counts.offered
    assert n == 300_000

    def within(seen: int, p: float, trials: int) -> bool:
        return abs(seen - p * trials) <= 5 * math.sqrt(trials * p * (1 - p))  # 5 sigma

    assert within(counts.delayed, 0.05, n), counts
    assert within(counts.dropped, 0.001, n), counts
    assert sorted(delays) == [1, 2, 3, 4, 5]
    delivered = sum(delays.values())
    assert delivered + counts.undelivered == counts.delayed
    for d in range(1, 6):
        assert within(delays[d], 0.2, delivered), delays


def test_extremes() -> None:
    every = _play(BusJitter(seed=1, delay_fraction=1.0, max_delay_cycles=1, drop_fraction=0.0), 50)
    # Everything one cycle late, nothing lost but the last cycle's frames.
    assert [(s - c) for s, c, _ in every] == [1] * 147
    assert _play(BusJitter(seed=1, delay_fraction=0.0, drop_fraction=1.0), 50) == []
    clean = _play(BusJitter(seed=1, delay_fraction=0.0, drop_fraction=0.0), 50)
    assert clean == [(k, k, f"f{n}") for k in range(50) for n in range(3)]


# --- on the embedded bus -------------------------------------------------------------------------


def test_only_position_frames_move_and_the_bus_stays_in_time_order(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    frames: list[can.Message] = []
    jitter = BusJitter(seed=5, delay_fraction=0.2, max_delay_cycles=3, drop_fraction=0.02)
    scenario = Scenario("jitter", duration=0.5, seed=4)
    run = build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        channel=f"test-jitter-{threading.get_ident()}",
        log=frames.append,
        jitter=jitter,
    )
    codec = FrameCodec(agents=system.agent_ids)
    cycles = run.cycles
    assert cycles == 500
    counts = run.jitter
    assert isinstance(counts, JitterCounts)
    assert counts.offered == 3 * cycles
    assert counts.delayed > 0 and counts.dropped > 0
    # Strictly increasing timestamps in send (= log) order.
    assert all(a.timestamp < b.timestamp for a, b in itertools.pairwise(frames))
    command = codec.frame_id("command")
    positions = {codec.frame_id("position", j): j for j in system.agent_ids}
    # The SYNC: every cycle, in order, on its 1 ms grid.
    syncs = [m for m in frames if m.arbitration_id == command]
    assert len(syncs) == cycles
    start_us = round(syncs[0].timestamp * 1e6)
    period_us = round(system.frame_period * 1e6)
    assert [round(m.timestamp * 1e6) - start_us for m in syncs] == [
        k * period_us for k in range(cycles)
    ]
    # Positions: each sent once at most, the missing ones are exactly the dropped and the
    # undelivered; the late ones come after the SYNC of the cycle they were due in.
    sent = [
        (k, positions[m.arbitration_id], codec.decode(m).cycle)  # type: ignore[union-attr]
        for k, m in _by_cycle(frames, command)
        if m.arbitration_id in positions
    ]
    assert len(sent) == 3 * cycles - counts.dropped - counts.undelivered
    assert len({(j, c) for _, j, c in sent}) == len(sent)
    late = [(k, j, c) for k, j, c in sent if k != c]
    assert len(late) == counts.delayed - counts.undelivered
    assert all(1 <= k - c <= 3 for k, _, c in late)
    # Nothing else was touched: one status frame per gateway every 10 cycles at least.
    status = {codec.frame_id("status", i) for i in system.agent_ids}
    assert sum(m.arbitration_id in status for m in frames) >= 3 * cycles // 10


def _by_cycle(frames: list[can.Message], command: int) -> list[tuple[int, can.Message]]:
    """(cycle of the latest SYNC, frame) for every frame (the run starts at cycle 0)."""
    out: list[tuple[int, can.Message]] = []
    k = -1
    for m in frames:
        if m.arbitration_id == command:
            k += 1
        out.append((k, m))
    return out


# --- the paper scenario, clean and jittered ----------------------------------------------------

DEMO_JITTER = BusJitter(delay_fraction=0.05, max_delay_cycles=5, drop_fraction=0.001, seed=2022)
"""What ``hil-fdi demo --jitter 0.05:5 --drop 0.001`` injects (``--jitter-seed`` 2022)."""


@dataclass(frozen=True)
class DemoRun:
    """The rows read off the bus and, per gateway, the states it reported per cycle."""

    rows: list[Outcome]
    history: dict[int, NDArray[np.int64]]
    cycles: int
    jitter: JitterCounts | None


def _demo(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    jitter: BusJitter | None,
) -> DemoRun:
    """``hil-fdi demo``'s run on the embedded bus, read off the bus."""
    scenario = load_scenario(preset_path(DEMO_SCENARIO))
    run = build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        channel=f"test-demo-{threading.get_ident()}-{jitter is not None}",
        jitter=jitter,
    )
    rows = bus_outcomes(run.observer, run.signals, run.cycles, system)
    history = {i: status_history(run.observer, i, run.cycles) for i in system.agent_ids}
    return DemoRun(rows, history, run.cycles, run.jitter)


@pytest.fixture(scope="module")
def clean_demo(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> DemoRun:
    return _demo(system, designs, thresholds, None)


@pytest.mark.slow
def test_paper_scenario_with_jitter_is_detected_and_isolated_like_the_clean_run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    clean_demo: DemoRun,
) -> None:
    """Late and lost position frames (5 % up to 5 cycles late, 0.1 % lost) must not cost a
    detection: every gateway detects and isolates every fault it monitors within 20 cycles
    of the clean run, with no FAULT before an onset (``docs/timing.md``, late frames)."""
    jittered = _demo(system, designs, thresholds, DEMO_JITTER)
    assert jittered.cycles == clean_demo.cycles == 44_000
    counts = jittered.jitter
    assert counts is not None and counts.offered == 3 * 44_000
    scenario = load_scenario(preset_path(DEMO_SCENARIO))
    onsets = {j: round(t / system.frame_period) for j, t in scenario.fault_onsets().items()}
    period = system.frame_period
    # What happened, whatever the verdict: in the assertion messages.
    lines = [
        f"jitter {counts}",
        "gateway agent: clean detection cycle, jittered detection cycle (difference);"
        " after the first 1000 cycles: OK, NOT_READY, COMM_LOST, FAULT cycles; FAULT cycles"
        " before the onset",
    ]
    failures: list[str] = []
    clean_rows = {(r.agent, r.monitored): r for r in clean_demo.rows}
    for row in jittered.rows:
        i, j = row.agent, row.monitored
        clean = clean_rows[(i, j)]
        states = jittered.history[i][:, j - 1]
        after_startup = states[round(1.0 / period) :]
        seen = [
            int(np.sum(after_startup == s))
            for s in (AgentState.OK, AgentState.NOT_READY, AgentState.COMM_LOST, AgentState.FAULT)
        ]
        early = int(np.sum(states[: onsets.get(j, len(states))] == AgentState.FAULT))
        c = None if clean.detected_at is None else round(clean.detected_at / period)
        d = None if row.detected_at is None else round(row.detected_at / period)
        lines.append(
            f"  {i} {j}: {c}, {d} ({None if c is None or d is None else d - c});"
            f" {', '.join(map(str, seen))}; {early}"
        )
        assert clean.onset is None or clean.isolated, clean  # the reference itself
        if row.onset is not None and not row.isolated:
            failures.append(f"gateway {i} did not detect and isolate agent {j}'s fault")
        if c is not None and d is not None and abs(d - c) > 20:
            failures.append(f"gateway {i}, agent {j}: detected at {d}, clean {c}")
        if row.false_alarms or early:
            failures.append(
                f"gateway {i}, agent {j}: {row.false_alarms} false alarms,"
                f" {early} FAULT cycles before the onset"
            )
    print("\n".join(lines))
    assert not failures, "\n".join([*failures, *lines])
