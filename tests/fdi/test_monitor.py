"""The gateway's decision core driven frame by frame (:class:`gateway.fdi.monitor.GatewayMonitor`).

In the style of h11's state-machine tests: decoded frame values go in (no CAN, no codec), one
:class:`~gateway.fdi.monitor.CycleReport` per cycle comes out, and each case asserts the exact
sequence of verdicts. The commands and positions are a fault-free trajectory of the paper
preset simulated offline (:func:`gateway.sim.simulate.simulate`), so every residual stays inside
its threshold unless a case spoils a frame.

The start-up warm-up is a parameter of every case (``MonitorConfig(warmup_cycles=...)``), not
the default 200. After a gap the recovery bound (:mod:`gateway.fdi.recovery`) decides how long
a component stays NOT_READY: no cycle after the one-cycle gaps of a lost or bad position frame,
some after a cycle without a command (the filter may be one step behind the plants), read off
the monitor's event "frames back after g cycles, NOT_READY for w" where a case depends on it.

A verdict is written one letter per monitored agent, in the gateway's member order (its own
agent first): ``O`` OK, ``F`` FAULT, ``C`` COMM_LOST, ``N`` NOT_READY, ``D`` DATA_INVALID.

The module is over 500 lines because the tables and the frame driver they all run on belong
together, and a driver used by this file alone has no better home.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pytest

from gateway.bus.protocol import AgentState, Counter, Counters
from gateway.fdi.monitor import COMMAND, CycleReport, GatewayMonitor, MonitorConfig
from gateway.fdi.thresholds import Thresholds
from gateway.model.agents import FloatArray
from gateway.model.system import SystemConfig
from gateway.sim.scenario import Scenario, generate
from gateway.sim.simulate import simulate
from gateway.synthesis.design import FilterDesign

COUNTERS = Counters(alive=Counter(16), cycle=Counter(4096))  # the DBC's moduli
GATEWAY = 1  # monitors agents (1, 2, 3), its own first
AGENTS = (1, 2, 3)
DEADLINE = 2
CYCLES = 40  # cycles a case runs
SIM_RTOL, SIM_ATOL = 1e-13, 1e-11  # live filter against the compiled simulation (tests/sim)
SPOILT = 10  # the cycle of a case's missing or spoilt frame
LETTER = {
    AgentState.OK: "O",
    AgentState.FAULT: "F",
    AgentState.COMM_LOST: "C",
    AgentState.NOT_READY: "N",
    AgentState.DATA_INVALID: "D",
}


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A fault-free run, per plant step: commands, positions (as on the bus), residuals."""

    agent_ids: tuple[int, ...]
    u: FloatArray  # (steps, agents)
    y: FloatArray  # (steps, agents)
    residual: FloatArray  # (steps, m) of gateway GATEWAY's filter
    dt: float


# --- frames: what a case feeds, in order ----------------------------------------------------
# ``cycle`` counts from the case's first SYNC; on the bus its counter is ``first + cycle``
# wrapped. ``row`` is the plant step whose values the frame carries (the cycle, unless the FCC
# skipped one). ``alive`` is the E2E alive counter, by default the cycle's (as the FCC sends it).


@dataclass(frozen=True, slots=True)
class Sync:
    """The FCC command frame of a cycle."""

    cycle: int
    row: int | None = None
    alive: int | None = None


@dataclass(frozen=True, slots=True)
class Position:
    """An ECU's position frame of a cycle; ``offset`` is added to the true position."""

    agent: int
    cycle: int
    row: int | None = None
    alive: int | None = None
    offset: float = 0.0


@dataclass(frozen=True, slots=True)
class BadFrame:
    """A frame that failed its CRC/length/range checks; ``cycle`` None: counter unreadable."""

    source: int
    cycle: int | None


Frame = Sync | Position | BadFrame
Script = list[Frame]


def nominal(cycles: int = CYCLES) -> Script:
    """Every cycle as the rig sends it: the SYNC, then the position frames."""
    script: Script = []
    for k in range(cycles):
        script += [Sync(k), *(Position(j, k) for j in AGENTS)]
    return script


def unanswered(cycle: int) -> Script:
    """:func:`nominal` without any frame of ``cycle``: no ECU stepped on it (it had no valid
    SYNC), so the frames after it carry the plant one step behind the cycle counter."""
    return [
        replace(f, row=f.cycle - 1) if f.cycle > cycle else f for f in nominal() if f.cycle != cycle
    ]


def edit(script: Script, changes: Mapping[Frame, Sequence[Frame]]) -> Script:
    """``script`` with each frame of ``changes`` replaced by its frames (none: dropped)."""
    return [new for frame in script for new in changes.get(frame, (frame,))]


def verdicts(*runs: tuple[int, str]) -> list[str]:
    """Expand ``(count, verdict)`` runs: ``verdicts((2, "NNN"), (1, "OOO"))``."""
    return [verdict for count, verdict in runs for _ in range(count)]


def recovered(
    warmup: int, spoilt: Sequence[tuple[int, str]], back: str, resume: int = 0
) -> list[str]:
    """Warm-up, OK up to SPOILT, the ``spoilt`` runs, ``back`` for ``resume`` cycles, then OK.

    ``resume`` is what the recovery bound asks after the gap (:mod:`gateway.fdi.recovery`):
    nothing after the few cycles these cases lose, whatever the start-up warm-up.
    """
    done = SPOILT + sum(count for count, _ in spoilt) + resume
    ok = "O" * len(back)
    return verdicts(
        (warmup, "N" * len(back)),
        (SPOILT - warmup, ok),
        *spoilt,
        (resume, back),
        (CYCLES - done, ok),
    )[:CYCLES]


@dataclass
class Drive:
    """What the monitor returned for each frame of a script."""

    monitor: GatewayMonitor
    returned: list[tuple[Frame, list[CycleReport]]]

    @property
    def reports(self) -> list[CycleReport]:
        return [r for _, reports in self.returned for r in reports]

    @property
    def verdicts(self) -> list[str]:
        return ["".join(LETTER[s] for s in r.states) for r in self.reports]

    def column(self, agent: int) -> str:
        """The verdicts about ``agent``, one letter per cycle."""
        q = AGENTS.index(agent)
        return "".join(v[q] for v in self.verdicts)

    def waits(self) -> dict[int, int]:
        """Per agent, the NOT_READY cycles the recovery bound gave it after its (last) gap."""
        found = {}
        for r in self.reports:
            for e in r.events:
                m = re.fullmatch(
                    r"agent (\d+): frames back after \d+ cycles, NOT_READY for (\d+).*", e
                )
                if m:
                    found[int(m[1])] = int(m[2])
        return found

    def closed_by(self, cycle: int) -> Frame:
        """The frame whose call returned the report of ``cycle`` (counted from the first)."""
        first = self.reports[0].cycle
        return next(f for f, rs in self.returned if any(r.cycle == first + cycle for r in rs))


MonitorFactory = Callable[..., GatewayMonitor]


@pytest.fixture(scope="module")
def trajectory(system: SystemConfig, designs: dict[int, FilterDesign]) -> Trajectory:
    scenario = Scenario("monitor", duration=0.1, seed=11)
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    signals = generate(
        scenario, system.agent_ids, system.frame_period, bounds, [11], with_faults=False
    )
    result = simulate(system, {GATEWAY: designs[GATEWAY]}, signals)
    assert system.agent_ids == AGENTS
    assert designs[GATEWAY].members == AGENTS
    return Trajectory(
        system.agent_ids,
        signals.u[:, 0, :],
        result.positions[:, 0, :],
        result.residuals[GATEWAY][:, 0, :],
        system.frame_period,
    )


@pytest.fixture(params=[0, 5], ids=lambda w: f"warmup={w}")
def warmup(request: pytest.FixtureRequest) -> int:
    value: int = request.param
    return value


@pytest.fixture
def make_monitor(
    designs: dict[int, FilterDesign], thresholds: Thresholds, warmup: int
) -> MonitorFactory:
    def make(heal_seconds: float = 1.0) -> GatewayMonitor:
        return GatewayMonitor(
            designs[GATEWAY],
            thresholds.gateways[GATEWAY],
            thresholds.persistence,
            MonitorConfig(
                deadline_cycles=DEADLINE, warmup_cycles=warmup, heal_seconds=heal_seconds
            ),
            counters=COUNTERS,
        )

    return make


def drive(monitor: GatewayMonitor, trajectory: Trajectory, script: Script, first: int = 0) -> Drive:
    """Feed ``script`` to ``monitor``; the first SYNC's cycle counter is ``first``."""
    column = {j: c for c, j in enumerate(trajectory.agent_ids)}
    returned: list[tuple[Frame, list[CycleReport]]] = []
    for frame in script:
        if isinstance(frame, BadFrame):
            counter = None if frame.cycle is None else COUNTERS.cycle.wrap(first + frame.cycle)
            returned.append((frame, monitor.on_bad_frame(frame.source, counter)))
            continue
        counter = COUNTERS.cycle.wrap(first + frame.cycle)
        alive = COUNTERS.alive.wrap(first + frame.cycle) if frame.alive is None else frame.alive
        row = frame.cycle if frame.row is None else frame.row
        timestamp = (first + frame.cycle) * trajectory.dt
        if isinstance(frame, Sync):
            commands = {j: float(trajectory.u[row, c]) for j, c in column.items()}
            returned.append((frame, monitor.on_command(counter, alive, commands, timestamp)))
        else:
            position = float(trajectory.y[row, column[frame.agent]]) + frame.offset
            reports = monitor.on_position(frame.agent, counter, alive, position, timestamp)
            returned.append((frame, reports))
    run = Drive(monitor, returned)
    cycles = [r.cycle for r in run.reports]
    assert cycles == list(range(first, first + len(cycles))), "cycles lost or out of order"
    return run


# --- start-up ---------------------------------------------------------------------------------
# Each test runs its table in a loop (as h11's do), the row named in the assertion message: one
# pytest item per row would cost more in the no_leaks fixture than the rows themselves.


def test_warm_up_is_not_ready_then_ok(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    run = drive(make_monitor(), trajectory, nominal())
    assert run.verdicts == verdicts((warmup, "NNN"), (CYCLES - warmup, "OOO"))
    # One report per cycle, returned by the cycle's last position frame.
    assert [f for f, reports in run.returned if reports] == [Position(3, k) for k in range(CYCLES)]
    # The frames of each cycle were put together: the residuals are the offline simulation's
    # (its compiled loop sums as the live filter does but for BLAS's order: SIM_RTOL, SIM_ATOL).
    np.testing.assert_allclose(
        [r.residual for r in run.reports],
        trajectory.residual[:CYCLES],
        rtol=SIM_RTOL,
        atol=SIM_ATOL,
    )
    assert run.monitor.health[COMMAND].received == CYCLES


def test_frames_before_the_first_sync_are_not_aligned(
    make_monitor: MonitorFactory, trajectory: Trajectory
) -> None:
    monitor = make_monitor()
    run = drive(monitor, trajectory, [Position(1, 0), Position(2, 0), BadFrame(3, 0)])
    assert all(reports == [] for _, reports in run.returned)
    assert (monitor.health[1].received, monitor.health[3].invalid) == (0, 1)
    assert monitor.states == (AgentState.NOT_READY,) * 3


# --- a position frame that does not come ------------------------------------------------------

MISSING = [  # (agent whose frame of cycle SPOILT does not come, verdict of that cycle)
    (3, "OOC"),  # a neighbour: only its block needs its frame
    (2, "OCO"),
    (1, "CCC"),  # the gateway's own agent: every z_1j = y_1 - y_j needs y_1
]


def test_missing_position_is_comm_lost_in_its_cycle_then_warm_up(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for agent, lost in MISSING:
        run = drive(make_monitor(), trajectory, edit(nominal(), {Position(agent, SPOILT): []}))
        assert run.verdicts == recovered(warmup, [(1, lost)], lost.replace("C", "N")), agent
        # The cycle waits for the frame until the SYNC of cycle SPOILT + DEADLINE closes it,
        # with the complete cycles held back behind it, in the same call.
        for cycle in range(SPOILT, SPOILT + DEADLINE):
            assert run.closed_by(cycle) == Sync(SPOILT + DEADLINE), agent
        health = run.monitor.health[agent]
        assert (health.missing, health.counter_jumps) == (1, 0), agent  # alive moved on


def test_late_position_frame_corrects_the_filter_afterwards(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    """A position frame after its deadline: its cycle stays COMM_LOST, but the filter is stepped
    again from that cycle with it, so the residuals are the on-time ones from then on and the
    component is evaluated at once."""
    for agent, lost in MISSING:
        for delay in (2, 3, 5):
            late = Position(agent, SPOILT)
            after = Sync(SPOILT + delay)
            run = drive(
                make_monitor(), trajectory, edit(nominal(), {late: [], after: [after, late]})
            )
            case = (agent, delay)
            assert run.verdicts == recovered(warmup, [(1, lost)], lost), case
            assert (run.monitor.health[agent].late, run.monitor.late_used) == (1, 1), case
            np.testing.assert_allclose(
                [r.residual for r in run.reports[SPOILT + delay :]],
                trajectory.residual[SPOILT + delay : CYCLES],
                rtol=0,
                atol=1e-12,
                err_msg=str(case),
            )


def test_missing_position_at_the_counter_wrap(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    first = 4096 - SPOILT - 1  # the spoilt cycle has counter 4095, its deadline SYNC 1
    run = drive(make_monitor(), trajectory, edit(nominal(), {Position(3, SPOILT): []}), first)
    assert run.verdicts == recovered(warmup, [(1, "OOC")], "OON")
    assert run.reports[SPOILT].counter == 4095
    assert run.closed_by(SPOILT) == Sync(SPOILT + DEADLINE)  # sent with counter 1


# --- a frame that fails its checks ------------------------------------------------------------

BAD_POSITIONS = [  # (the bad frame, in place of its source's position of cycle SPOILT, verdict)
    (BadFrame(3, SPOILT), "OOD"),
    (BadFrame(3, None), "OOD"),  # counter unreadable: blamed on the latest SYNC's cycle
    (BadFrame(2, SPOILT), "ODO"),
    (BadFrame(1, SPOILT), "DDD"),  # the gateway's own agent
]


def test_bad_position_frame_is_data_invalid_for_its_source(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for bad, invalid in BAD_POSITIONS:
        run = drive(
            make_monitor(), trajectory, edit(nominal(), {Position(bad.source, SPOILT): [bad]})
        )
        assert run.verdicts == recovered(warmup, [(1, invalid)], invalid.replace("D", "N")), bad
        assert run.closed_by(SPOILT) == (bad if bad.source == 3 else Position(3, SPOILT)), bad
        health = run.monitor.health[bad.source]
        assert (health.invalid, health.missing) == (1, 0), bad


def _unreadable(script: Script) -> Script:
    return [BadFrame(f.source, None) if isinstance(f, BadFrame) else f for f in script]


# A SYNC whose E2E check fails for every receiver: no ECU steps or answers in its cycle.
_REJECTED_BY_ALL = edit(
    unanswered(SPOILT),
    {Sync(SPOILT + 1, row=SPOILT): [BadFrame(COMMAND, SPOILT), Sync(SPOILT + 1, row=SPOILT)]},
)
BAD_COMMANDS = [
    # (what, the frames, verdicts from cycle SPOILT - 1 on, the frame closing cycle SPOILT,
    # cycles counted as missing a command)
    (
        "every-node-rejects-it",
        _REJECTED_BY_ALL,
        [(1, "OOO"), (1, "DDD")],
        Sync(SPOILT + DEADLINE, row=SPOILT + 1),
        0,
    ),
    (
        "counter-unreadable",  # blamed on the next open cycle, SPOILT
        _unreadable(_REJECTED_BY_ALL),
        [(1, "OOO"), (1, "DDD")],
        Sync(SPOILT + DEADLINE, row=SPOILT + 1),
        0,
    ),
    # Unreadable while the previous cycle still waits for a frame: blamed on that cycle, whose
    # SYNC was good, and the bad SYNC's own cycle is COMM_LOST. (The runtime never passes the
    # counter of a bad frame.)
    (
        "counter-unreadable-previous-cycle-open",
        edit(_unreadable(_REJECTED_BY_ALL), {Position(3, SPOILT - 1): []}),
        [(1, "DDD"), (1, "CCC")],
        Sync(SPOILT + DEADLINE, row=SPOILT + 1),
        1,
    ),
    # Only the gateway rejects it; the ECUs stepped and answered.
    (
        "rejected-at-gateway-only",
        edit(nominal(), {Sync(SPOILT): [BadFrame(COMMAND, SPOILT)]}),
        [(1, "OOO"), (1, "DDD")],
        Sync(SPOILT + 1),  # a bad SYNC does not advance the loop: the next one closes it
        0,
    ),
]


def test_bad_command_frame_is_data_invalid_for_every_agent(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for case, script, spoilt, closing, missing in BAD_COMMANDS:
        run = drive(make_monitor(), trajectory, script)
        waits = run.waits()
        assert sorted(waits) == list(AGENTS), case
        for q, agent in enumerate(AGENTS):
            expected = verdicts(
                (warmup, "N"),
                (SPOILT - 1 - warmup, "O"),
                *[(count, v[q]) for count, v in spoilt],
                (waits[agent], "N"),
                (CYCLES - SPOILT - 1 - waits[agent], "O"),
            )[:CYCLES]
            assert run.column(agent) == "".join(expected), (case, agent)
        assert run.closed_by(SPOILT) == closing, case
        assert np.isnan(run.reports[SPOILT].residual).all(), case  # the filter did not step
        health = run.monitor.health[COMMAND]
        assert (health.invalid, health.missing) == (1, missing), case


# --- the command frame (SYNC) -----------------------------------------------------------------

MISSING_COMMAND = [  # (what, the frames, the frame that closes cycle SPOILT)
    ("fcc-skipped-a-cycle", unanswered(SPOILT), Sync(SPOILT + DEADLINE, row=SPOILT + 1)),
    # The ECUs got the SYNC (they stepped and answered), the gateway did not.
    ("lost-at-gateway", edit(nominal(), {Sync(SPOILT): []}), Sync(SPOILT + DEADLINE)),
]


def test_missing_command_is_comm_lost_for_every_agent(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for case, script, closing in MISSING_COMMAND:
        run = drive(make_monitor(), trajectory, script)
        waits = run.waits()
        for agent in AGENTS:
            expected = recovered(warmup, [(1, "C")], "N", waits[agent])
            assert run.column(agent) == "".join(expected), (case, agent)
        # The slow EHA block (agent 3) needs longer than the others to absorb a filter that may
        # be one step behind its plant.
        assert waits[3] > max(waits[1], waits[2]), case
        assert run.closed_by(SPOILT) == closing, case
        assert np.isnan(run.reports[SPOILT].residual).all(), case  # the filter did not step
        assert run.monitor.health[COMMAND].missing == 1, case


EXTRA_SYNCS = [  # (what, the SYNC they follow, the extra SYNCs)
    ("repeated-before-its-positions", Sync(SPOILT), [Sync(SPOILT)]),
    ("repeated-other-alive", Sync(SPOILT), [Sync(SPOILT, alive=0)]),
    ("repeated-after-its-cycle", Sync(SPOILT + 3), [Sync(SPOILT)]),
    ("old", Sync(SPOILT + 3), [Sync(SPOILT - 5), Sync(0)]),
]


def test_repeated_or_old_sync_is_ignored_and_counted_late(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for case, after, syncs in EXTRA_SYNCS:
        run = drive(make_monitor(), trajectory, edit(nominal(), {after: [after, *syncs]}))
        assert run.verdicts == verdicts((warmup, "NNN"), (CYCLES - warmup, "OOO")), case
        i = run.returned.index((after, [])) + 1
        assert run.returned[i : i + len(syncs)] == [(s, []) for s in syncs], case
        health = run.monitor.health[COMMAND]
        counts = (health.late, health.received, health.counter_jumps)
        assert counts == (len(syncs), CYCLES, 0), case


# --- counters on the bus ----------------------------------------------------------------------


def test_cycle_counter_wraps_and_cycles_stay_aligned(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for first in (0, 4096 - 12, 4095):
        run = drive(make_monitor(), trajectory, nominal(), first)
        assert run.verdicts == verdicts((warmup, "NNN"), (CYCLES - warmup, "OOO")), first
        # Today the unwrapped cycle starts at the first SYNC's counter (not at 0).
        assert [r.cycle for r in run.reports] == list(range(first, first + CYCLES)), first
        assert [r.counter for r in run.reports] == [(first + k) % 4096 for k in range(CYCLES)]
        assert run.monitor.last_counter == (first + CYCLES - 1) % 4096, first
        residuals = [r.residual for r in run.reports]
        np.testing.assert_allclose(
            residuals,
            trajectory.residual[:CYCLES],
            rtol=SIM_RTOL,
            atol=SIM_ATOL,
            err_msg=str(first),
        )


def _alive(cycle: int, steps: int = 0) -> int:
    """The alive counter ``steps`` after the one of ``cycle``."""
    return COUNTERS.alive.advance(COUNTERS.alive.wrap(cycle), steps)


ALIVE = [
    # (what, frames replaced, verdicts from cycle SPOILT on, then for a warm-up, counter jumps)
    # One frame whose counter jumps: that cycle, and the next one too (its counter is checked
    # against the bad one), are DATA_INVALID.
    (
        "one-frame-jumps",
        {Position(3, SPOILT): [Position(3, SPOILT, alive=_alive(SPOILT, 5))]},
        [(2, "OOD")],
        "OON",
        2,
    ),
    (
        "one-frame-repeats-the-last",
        {Position(3, SPOILT): [Position(3, SPOILT, alive=_alive(SPOILT, -1))]},
        [(2, "OOD")],
        "OON",
        2,
    ),
    # A sender whose counter restarts at 0 and counts on from there: one cycle.
    (
        "sender-restarts",
        {Position(3, k): [Position(3, k, alive=_alive(k - SPOILT))] for k in range(SPOILT, CYCLES)},
        [(1, "OOD")],
        "OON",
        1,
    ),
    # An ECU silent for 3 cycles whose counter stopped meanwhile (as sim_ecus' EcuNode does):
    # COMM_LOST while silent; its first frame back advanced the counter by 1 in 4 cycles, which
    # a sender that did not answer does: no jump.
    (
        "silent-ecu-counter-stopped",
        {
            **{Position(3, k): [] for k in range(SPOILT, SPOILT + 3)},
            **{
                Position(3, k): [Position(3, k, alive=_alive(k, -3))]
                for k in range(SPOILT + 3, CYCLES)
            },
        },
        [(3, "OOC")],
        "OON",
        0,
    ),
    # Agent 3's frame of cycle SPOILT comes after its frame of SPOILT + 1, within the deadline
    # and with the right counter (a loaded host's receive path reorders frames): checked
    # against the newer frame, it fits, and nothing is lost.
    (
        "reordered-within-deadline",
        {
            Position(3, SPOILT): [],
            Position(3, SPOILT + 1): [Position(3, SPOILT + 1), Position(3, SPOILT)],
        },
        [],
        "OOO",
        0,
    ),
    # The same, but the older frame repeats the newer one's counter: a jump for its cycle only
    # (the newer frame stays the reference, so the next one is fine).
    (
        "reordered-with-a-repeated-counter",
        {
            Position(3, SPOILT): [],
            Position(3, SPOILT + 1): [
                Position(3, SPOILT + 1),
                Position(3, SPOILT, alive=_alive(SPOILT, 1)),
            ],
        },
        [(1, "OOD")],
        "OON",
        1,
    ),
    # The SYNC of cycle SPOILT comes after the one of SPOILT + 1 (its positions came first).
    (
        "reordered-command",
        {Sync(SPOILT): [], Sync(SPOILT + 1): [Sync(SPOILT + 1), Sync(SPOILT)]},
        [],
        "OOO",
        0,
    ),
    # A frame lost on the bus: the counter moved on with the cycle, no jump.
    ("frame-lost", {Position(3, SPOILT): []}, [(1, "OOC")], "OON", 0),
    # A duplicated position frame (same cycle, same counter) before its cycle closed; the
    # second is refused before its counter is looked at.
    (
        "duplicated-position",
        {Position(2, SPOILT): [Position(2, SPOILT), Position(2, SPOILT)]},
        [(1, "ODO")],
        "ONO",
        0,
    ),
    # A SYNC whose alive counter jumped is refused (it does not become the reference of the
    # next one): its cycle only is DATA_INVALID, and the next SYNC is in sequence again.
    (
        "command-jumps",
        {Sync(SPOILT): [Sync(SPOILT, alive=_alive(SPOILT, 5))]},
        [(1, "DDD")],
        "NNN",
        1,
    ),
]


def test_alive_counter_jump_is_data_invalid(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    for case, changes, spoilt, back, jumps in ALIVE:
        run = drive(make_monitor(), trajectory, edit(nominal(), changes))
        waits = run.waits()
        for q, agent in enumerate(AGENTS):
            runs = [(count, v[q]) for count, v in spoilt]
            expected = recovered(warmup, runs, back[q], waits.get(agent, 0))
            assert run.column(agent) == "".join(expected), (case, agent)
        if case != "command-jumps":  # a lost or bad position frame costs its cycles only
            assert set(waits.values()) <= {0}, case
        assert sum(h.counter_jumps for h in run.monitor.health.values()) == jumps, case
        reordered = sum(h.reordered for h in run.monitor.health.values())
        assert reordered == case.startswith("reordered"), case


# --- the SYNC's sequence check ----------------------------------------------------------------
# A CRC-valid FCC_Command that does not follow the loop's (forged, or random junk that passed the
# 8-bit CRC: 1 in 256): (case, the forged SYNC's cycle, its alive counter, the cycle the
# gateway blames for it or None). It comes between the SYNC of SPOILT and that cycle's positions.
FORGED = [
    # far ahead, the alive counter agreeing with the cycle: it used to open ~2,000 phantom
    # cycles in one call (each COMM_LOST) and leave the real SYNCs "late" for 2 s
    ("2047-ahead", SPOILT + 2047, _alive(SPOILT + 2047), None),
    ("16-ahead", SPOILT + 16, _alive(SPOILT + 16), None),  # just outside the window
    ("2000-behind", SPOILT - 2000, _alive(SPOILT - 2000), None),
    # within the window, its alive counter not explained by the cycles: that cycle's SYNC is
    # invalid (the real one may still come: the cycle is DATA_INVALID all the same)
    ("3-ahead-bad-alive", SPOILT + 3, _alive(SPOILT, 5), SPOILT + 3),
]


def test_a_sync_out_of_sequence_moves_nothing(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    clean = drive(make_monitor(), trajectory, nominal())
    for case, cycle, alive, blamed in FORGED:
        forged = Sync(cycle, row=SPOILT, alive=alive)
        script = edit(nominal(), {Sync(SPOILT): [Sync(SPOILT), forged]})
        run = drive(make_monitor(), trajectory, script, first=3000)
        returned = dict((id(f), r) for f, r in run.returned)
        assert returned[id(script[script.index(forged)])] == [], case  # no cycle closed by it
        expected = clean.verdicts
        if blamed is not None:
            expected = [*expected[:blamed], "DDD", *expected[blamed + 1 :]]
        assert run.verdicts[: blamed or CYCLES] == expected[: blamed or CYCLES], case
        assert run.monitor.health[COMMAND].counter_jumps == 1, case
        assert run.monitor.sync_check.resyncs == 0, case
        events = [e for r in run.reports for e in r.events]
        assert any(e.startswith("SYNC refused: counter") for e in events), (case, events)


def test_a_restarted_fcc_is_followed_after_two_syncs_in_sequence(
    make_monitor: MonitorFactory, trajectory: Trajectory, warmup: int
) -> None:
    """The FCC's counters start again from 0 at SPOILT (a restart): the first SYNC is refused,
    the second, in sequence with it, is followed; only those cycles are lost."""
    script: Script = []
    for frame in nominal():
        if isinstance(frame, BadFrame) or frame.cycle < SPOILT:
            script.append(frame)
        else:  # counted from 0 on the bus again, 3,000 cycles back; same plant rows
            script.append(replace(frame, cycle=frame.cycle - 3000, row=frame.cycle))
    monitor = make_monitor()
    column = {j: c for c, j in enumerate(trajectory.agent_ids)}
    reports: list[CycleReport] = []
    for frame in script:
        assert not isinstance(frame, BadFrame)
        counter, alive = COUNTERS.cycle.wrap(3000 + frame.cycle), COUNTERS.alive.wrap(frame.cycle)
        row = frame.cycle if frame.row is None else frame.row
        if isinstance(frame, Sync):
            commands = {j: float(trajectory.u[row, c]) for j, c in column.items()}
            reports += monitor.on_command(counter, alive, commands, row * trajectory.dt)
        else:
            y = float(trajectory.y[row, column[frame.agent]])
            reports += monitor.on_position(frame.agent, counter, alive, y, row * trajectory.dt)
    assert monitor.sync_check.resyncs == 1
    assert monitor.health[COMMAND].counter_jumps == 1  # the first SYNC after the restart
    assert not any(AgentState.FAULT in r.states for r in reports)
    events = [e for r in reports for e in r.events]
    assert any(e.startswith("SYNC re-synchronised: following counter") for e in events), events
    # Stepped again from the second SYNC after the restart on, every cycle.
    stepped = [r.counter for r in reports if np.isfinite(r.residual).any()]
    assert stepped[-CYCLES + SPOILT + 1 :] == [
        COUNTERS.cycle.wrap(k) for k in range(SPOILT + 1, CYCLES)
    ]


# --- a fault ----------------------------------------------------------------------------------


def _offset(designs: Mapping[int, FilterDesign], thresholds: Thresholds, agent: int) -> float:
    """A position offset that moves the agent's residual by 20 threshold bands at once, through
    the filter's feed-through ``D_z``."""
    q = AGENTS.index(agent)
    th = thresholds.gateways[GATEWAY]
    return float(20.0 * (th.upper[q] - th.lower[q]) / abs(designs[GATEWAY].D_z[q, q]))


def test_large_position_offset_is_fault_after_persistence_for_that_agent_only(
    make_monitor: MonitorFactory,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    trajectory: Trajectory,
    warmup: int,
) -> None:
    # Onset 1, not 0: a first cycle whose positions are not all 0 is not plants at rest, so the
    # gateway takes it for a join mid-run (tests/fdi/test_recovery.py).
    for agent, sign, onset in itertools.product(AGENTS, (1.0, -1.0), (SPOILT, 1)):
        case = f"agent {agent}, sign {sign}, onset {onset}"
        offset = sign * _offset(designs, thresholds, agent)
        changes: dict[Frame, list[Frame]] = {
            Position(agent, k): [Position(agent, k, offset=offset)] for k in range(onset, CYCLES)
        }
        run = drive(make_monitor(), trajectory, edit(nominal(), changes))
        # Only evaluated cycles count towards the persistence: k of them, from the onset or the
        # end of the warm-up, whichever is later.
        raised = max(onset, warmup) + thresholds.persistence.k - 1
        faulty = "".join("F" if j == agent else "O" for j in AGENTS)
        assert run.verdicts == verdicts(
            (warmup, "NNN"), (raised - warmup, "OOO"), (CYCLES - raised, faulty)
        ), case
        events = [e for r in run.reports for e in r.events]
        assert events == [f"agent {agent}: OK -> FAULT (cycle {raised})"], case


def _offset_from_cycle_1_and_one_frame_lost(
    designs: Mapping[int, FilterDesign], thresholds: Thresholds
) -> Script:
    """Agent 3's position is offset from cycle 1 on, and its frame of cycle SPOILT is lost."""
    offset = _offset(designs, thresholds, 3)
    changes: dict[Frame, list[Frame]] = {
        Position(3, k): [Position(3, k, offset=offset)] for k in range(1, CYCLES)
    }
    changes[Position(3, SPOILT)] = []
    return edit(nominal(), changes)


@pytest.mark.parametrize("heal_seconds", [0.0, 1.0], ids=["decision", "confirmed"])
def test_a_frame_lost_during_a_fault(
    make_monitor: MonitorFactory,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    trajectory: Trajectory,
    warmup: int,
    heal_seconds: float,
) -> None:
    script = _offset_from_cycle_1_and_one_frame_lost(designs, thresholds)
    run = drive(make_monitor(heal_seconds=heal_seconds), trajectory, script)
    k = thresholds.persistence.k
    raised = max(1, warmup) + k - 1
    wait = run.waits()[3]  # the fault's corrections are not counted as healthy ones: short
    back = SPOILT + 1 + wait
    again = back + k - 1  # the decision's persistence counts afresh after the wait
    before = (
        (warmup, "NNN"),
        (raised - warmup, "OOO"),
        (SPOILT - raised, "OOF"),
        (1, "OOC"),
        (wait, "OON"),
    )
    # The decision (test_failed) restarts after the gap either way.
    assert [r.test_failed for r in run.reports[back : again + 1]] == [0] * (k - 1) + [0b100]
    events = [e for r in run.reports for e in r.events if "FAULT" in e]
    if heal_seconds == 0.0:
        # Without confirmation the verdict is the decision: forgotten during the gap.
        assert run.verdicts == verdicts(*before, (k - 1, "OOO"), (CYCLES - again, "OOF"))
        last = f"agent 3: OK -> FAULT (cycle {again})"
    else:
        # Confirmed: the gap neither fails nor heals, FAULT on the first evaluated cycle.
        assert run.verdicts == verdicts(*before, (CYCLES - back, "OOF"))
        last = f"agent 3: {'NOT_READY' if wait else 'COMM_LOST'} -> FAULT (cycle {back})"
    assert events == [
        f"agent 3: OK -> FAULT (cycle {raised})",
        f"agent 3: FAULT -> COMM_LOST (cycle {SPOILT})",
        last,
    ]
    assert f"agent 3: COMM_LOST (cycle {SPOILT})" in [e for r in run.reports for e in r.events]
