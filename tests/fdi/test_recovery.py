"""After a gap or a join: the recovery bound holds, and a healthy agent is never FAULT.

The frames are a fault-free run of the paper scenario at the 1 ms preset, simulated offline and
fed to the gateways' monitors as decoded values (no CAN): frames of one source lost for ``g``
cycles (its blocks coast), every frame lost (the gateway off the bus while the plants move on),
and gateways started mid-run. Before the recovery bound, gaps of more than ~150 cycles and every
join gave FAULT on healthy agent 3 (the slow EHA block) at gap + 202 cycles, after the fixed
200-cycle warm-up.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
import pytest

from gateway.bus.protocol import AgentState, Counter, Counters
from gateway.fdi.monitor import CycleReport, GatewayMonitor, MonitorConfig
from gateway.fdi.recovery import Missed
from gateway.fdi.thresholds import Thresholds
from gateway.model.agents import FloatArray
from gateway.model.system import SystemConfig
from gateway.sim.scenario import generate
from gateway.sim.simulate import simulate
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign

COUNTERS = Counters(alive=Counter(16), cycle=Counter(4096))
CYCLES = 14_000  # 14 s: room for a 10,000-cycle gap and what follows it


@dataclass(frozen=True, slots=True)
class Run:
    u: FloatArray  # (cycles, agents)
    y: FloatArray  # (cycles, agents), as on the bus
    agent_ids: tuple[int, ...]


@pytest.fixture(scope="module")
def run(system: SystemConfig, designs: dict[int, FilterDesign]) -> Run:
    scenario = replace(load_scenario(), duration=CYCLES * system.frame_period, faults=())
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    signals = generate(
        scenario, system.agent_ids, system.frame_period, bounds, [scenario.seed], with_faults=False
    )
    result = simulate(system, designs, signals)
    return Run(signals.u[:, 0, :], result.positions[:, 0, :], system.agent_ids)


def monitor(designs: dict[int, FilterDesign], thresholds: Thresholds, agent: int) -> GatewayMonitor:
    return GatewayMonitor(
        designs[agent],
        thresholds.gateways[agent],
        thresholds.persistence,
        MonitorConfig(),  # the defaults the rig runs: deadline 2 cycles, start-up 200
        counters=COUNTERS,
    )


def feed(
    m: GatewayMonitor,
    run: Run,
    cycles: Iterable[int],
    lost: dict[int, range] | None = None,
) -> list[CycleReport]:
    """SYNC and positions of ``cycles``; ``lost[source]``: cycles whose frame of that source (0:
    every frame of the cycle) does not come. The ECUs answer every SYNC they get, so a lost
    SYNC is lost at this gateway only: the plants moved on."""
    lost = lost or {}
    reports: list[CycleReport] = []
    column = {j: c for c, j in enumerate(run.agent_ids)}
    for k in cycles:
        if k in lost.get(0, ()):
            continue
        counter, alive = COUNTERS.cycle.wrap(k), COUNTERS.alive.wrap(k)
        commands = {j: float(run.u[k, c]) for j, c in column.items()}
        reports += m.on_command(counter, alive, commands, k * 1e-3)
        for j in m.members:
            if k not in lost.get(j, ()):
                reports += m.on_position(j, counter, alive, float(run.y[k, column[j]]), k * 1e-3)
    return reports


def faults(reports: list[CycleReport], members: tuple[int, ...]) -> list[tuple[int, int]]:
    return [
        (r.cycle, members[q])
        for r in reports
        for q, s in enumerate(r.states)
        if s is AgentState.FAULT
    ]


GAPS = [1, 5, 150, 200, 1_000, 10_000]
START = 2_500  # the gaps start after the start-up, on a moving plant
AFTER = 2_000  # cycles run after a gap: more than the longest wait the bound gives (~800)


@pytest.fixture(scope="module")
def started(
    designs: dict[int, FilterDesign], thresholds: Thresholds, run: Run
) -> dict[int, GatewayMonitor]:
    """Each gateway's monitor, started with the loop and run up to START."""
    monitors = {}
    for gateway in run.agent_ids:
        m = monitor(designs, thresholds, gateway)
        reports = feed(m, run, range(START))
        assert all(s is AgentState.OK for s in reports[-1].states)
        monitors[gateway] = m
    return monitors


@pytest.mark.parametrize("source", ["eha-neighbour", "own", "every-frame"])
def test_no_false_fault_after_gaps_of_1_to_10000_cycles(
    started: dict[int, GatewayMonitor], run: Run, source: str
) -> None:
    for gateway, warm in started.items():
        lost_source = {"eha-neighbour": 3 if gateway != 3 else 1, "own": gateway}.get(source, 0)
        for gap in GAPS:
            m = copy.deepcopy(warm)
            end = min(START + gap + AFTER, CYCLES)
            reports = feed(m, run, range(START, end), {lost_source: range(START, START + gap)})
            assert faults(reports, m.members) == [], (gateway, source, gap)
            # Evaluated again before the end of the run, every component.
            assert all(s is AgentState.OK for s in reports[-1].states), (gateway, source, gap)


@pytest.mark.parametrize("join", [1, 150, 777, 4_096, 9_001])
def test_no_false_fault_for_a_gateway_that_joins_mid_run(
    designs: dict[int, FilterDesign], thresholds: Thresholds, run: Run, join: int
) -> None:
    for gateway in run.agent_ids:
        m = monitor(designs, thresholds, gateway)
        reports = feed(m, run, range(join, min(join + 4_000, CYCLES)))
        assert faults(reports, m.members) == [], (gateway, join)
        ready = [r.cycle for r in reports if all(s is AgentState.OK for s in r.states)]
        assert ready, (gateway, join)
        # Mid-run, the join bound asks for more than the 200-cycle floor for the EHA block.
        assert ready[0] - reports[0].cycle > 200, (gateway, join)


def test_one_lost_or_late_frame_costs_its_cycle_only(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    for gateway, warm in started.items():
        for source in run.agent_ids:
            m = copy.deepcopy(warm)
            reports = feed(m, run, range(START, START + 500), {source: range(START, START + 1)})
            not_ok = [r.cycle for r in reports if any(s is not AgentState.OK for s in r.states)]
            assert not_ok == [START], (gateway, source)


def test_a_gap_of_whole_counter_wraps_is_seen_on_the_receive_clock(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    """Every frame lost for exactly twice the 4,096 values of the cycle counter: the first
    SYNC after the gap has the counter that follows the last one before it. Its receive time,
    8.2 s later, places it 8,192 cycles on, so the gap is coasted and waited for as any other.
    Seen on the overloaded rig: gateway 1 lost 12,289 cycles (3 wraps and 1), took the next
    SYNC for the next cycle, and reported its healthy agent FAULT 3 cycles later.

    The first SYNC after a gap longer than the sequence window is refused (it could be a
    forged frame); the second, in sequence with it, moves the gateway on: one cycle more."""
    wraps = 2 * COUNTERS.cycle.modulo
    for gateway, warm in started.items():
        m = copy.deepcopy(warm)
        end = START + wraps + AFTER
        reports = feed(m, run, range(START, end), {0: range(START, START + wraps)})
        assert faults(reports, m.members) == [], gateway
        # The first cycle stepped after the gap. (The positions of the refused SYNC's cycle are
        # taken for the cycle nearest the latest accepted SYNC: that cycle had no SYNC.)
        back = [r.cycle for r in reports if np.isfinite(r.residual).any()]
        assert back[0] == START + wraps + 1, gateway  # the cycle numbers go on with the loop's
        assert m.health[0].missing == wraps + 1, gateway
        assert m.sync_check.resyncs == 1, gateway
        assert all(s is AgentState.OK for s in reports[-1].states), gateway


def test_a_late_frame_during_the_wait_after_a_gap_keeps_that_wait(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    """Every frame lost for 1,000 cycles, then, while the bound still keeps the blocks
    NOT_READY, one own frame comes 3 cycles late, after its deadline: the filter is stepped
    again with it, and the monitor decides from then on exactly as if it had come on time.
    The repair of that one-cycle gap used to clear the wait of the long gap before it, which
    the rig showed as a FAULT on a healthy agent 8 cycles after a 1,122-cycle gap."""
    gap = range(START, START + 1_000)
    late = START + 1_000 + 3  # the third cycle back, well inside the wait (about 300 cycles)
    end = START + 1_000 + AFTER
    for gateway, warm in started.items():
        on_time, delayed = copy.deepcopy(warm), copy.deepcopy(warm)
        reference = feed(on_time, run, range(START, end), {0: gap})
        own = gateway
        reports = feed(delayed, run, range(START, late + 3), {0: gap, own: range(late, late + 1)})
        [closed] = [r for r in reports if r.cycle == late]  # by the SYNC two cycles later
        assert closed.states[0] is AgentState.COMM_LOST, gateway
        y = float(run.y[late, run.agent_ids.index(own)])
        delayed.on_position(own, COUNTERS.cycle.wrap(late), COUNTERS.alive.wrap(late), y, 0.0)
        assert delayed.late_used == 1, gateway
        reports += feed(delayed, run, range(late + 3, end))
        assert faults(reports, delayed.members) == [], gateway
        after = [r.states for r in reports if r.cycle > late]
        assert after == [r.states for r in reference if r.cycle > late], gateway
        waiting = [r.cycle for r in reports if AgentState.NOT_READY in r.states]
        assert waiting and waiting[-1] > late + 100, gateway  # the long gap's wait still holds


def _coast(
    warm: GatewayMonitor, run: Run, agent: int, gap: int, end: int
) -> tuple[list[CycleReport], FloatArray, Missed, int]:
    """Reports of a copy of ``warm`` whose ``agent`` frames are lost for ``gap`` cycles from
    START, with the error bound (in states, and of the missed correction) and the wait the
    recovery gave when they came back."""
    m = copy.deepcopy(warm)
    q = m.members.index(agent)
    at_resume: list[tuple[FloatArray, Missed, int]] = []
    resume = m.recovery.resume

    def spy(component: int) -> tuple[int, int]:
        result = resume(component)
        if component == q:
            coefficients, states = m.recovery.missed[q]
            missed = coefficients.copy(), states.copy()
            at_resume.append((m.recovery.error[q].copy(), missed, result[1]))
        return result

    m.recovery.resume = spy  # type: ignore[method-assign]
    reports = feed(m, run, range(START, end), {agent: range(START, START + gap)})
    [(error, missed, wait)] = at_resume
    return reports, error, missed, wait


def test_the_bound_holds_for_the_coasted_filter(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    """The residual of a filter that coasted ``g`` cycles differs from the uninterrupted one's by
    at most the bound, ``D_q[k] · |e|`` plus that of the last coasted cycle's missed correction
    (``min(B_q[k] · |w|, D_q[k] · |nu|)``, ``w`` its coefficients in the block's correction
    basis), on every cycle after the gap."""
    gateway, agent = 1, 3
    warm = started[gateway]
    q = warm.members.index(agent)
    block = warm.recovery.blocks[q]
    for gap in (1, 5, 50, 300):
        end = START + gap + 3_000
        ref = {r.cycle: r.residual for r in feed(copy.deepcopy(warm), run, range(START, end))}
        reports, error, missed, wait = _coast(warm, run, agent, gap, end)
        back = [r for r in reports if r.cycle >= START + gap]
        diff = np.array([abs(r.residual[q] - ref[r.cycle][q]) for r in back])
        n = min(len(diff), block.decay.shape[0])
        coefficients, states = missed
        transient = block.decay[:n] @ error + np.minimum(
            block.basis_decay[:n] @ coefficients, block.decay[:n] @ states
        )
        bound = np.concatenate([transient, np.full(len(diff) - n, 0.0)])
        assert np.all(diff <= bound + 1e-12), (gap, float(np.max(diff - bound)))
        # ... and it waits until the bound fits the headroom, no longer.
        assert bound[wait] <= block.headroom and (wait == 0 or bound[wait - 1] > block.headroom)
        print(
            f"gap {gap}: wait {wait} cycles, largest deviation {diff.max():.2e}"
            f" (bound {bound.max():.2e})"
        )


def test_the_steady_cycle_path_decides_as_the_general_one(
    designs: dict[int, FilterDesign], thresholds: Thresholds, run: Run
) -> None:
    """The monitor's shortcut for a cycle with every frame in (``_process_steady``) gives the
    reports of its general path, bit for bit: through the start-up, gaps, a lost SYNC, a late
    frame and a step fault that raises FAULT, and leaves it."""
    faulty = copy.deepcopy(run)
    column = run.agent_ids.index(3)
    faulty.y[3_000:3_400, column] += 0.05  # a sensor step on agent 3 for 400 cycles
    lost = {2: range(1_000, 1_003), 0: range(2_000, 2_001), 3: range(4_000, 4_300)}
    for gateway in run.agent_ids:
        fast, general = monitor(designs, thresholds, gateway), monitor(designs, thresholds, gateway)
        general._steady = lambda p: False  # type: ignore[method-assign]
        a = feed(fast, faulty, range(1_005), lost)
        b = feed(general, faulty, range(1_005), lost)
        y = float(faulty.y[1_001, faulty.agent_ids.index(2)])
        for m in (fast, general):  # the frame of agent 2 for cycle 1001 comes 4 cycles late
            m.on_position(2, 1_001, 1_001 % 16, y, 1.004)
        assert fast.late_used == general.late_used == (2 in fast.members)
        a += feed(fast, faulty, range(1_005, 6_000), lost)
        b += feed(general, faulty, range(1_005, 6_000), lost)
        assert len(a) == len(b) == 6_000, gateway
        q = fast.members.index(3)
        assert any(r.states[q] is AgentState.FAULT for r in a if r.cycle < 3_500), gateway
        events = [e for r in a for e in r.events if e.startswith("agent 3: FAULT ->")]
        assert events, gateway  # and leaves it again (OK, or COMM_LOST in the gap)
        for ra, rb in zip(a, b, strict=True):
            assert (ra.cycle, ra.states, ra.changed, ra.events) == (
                rb.cycle,
                rb.states,
                rb.changed,
                rb.events,
            )
            for x, y in ((ra.residual, rb.residual), (ra.z, rb.z), (ra.positions, rb.positions)):
                assert np.array_equal(x, y, equal_nan=True), (gateway, ra.cycle)
        # ... and leaves the same state behind (what later gaps are judged with).
        rf, rg = fast.recovery, general.recovery
        names = ("x_max", "nu_max", "nu_basis_max", "dx_max", "nu_join", "nu_basis_join", "dx_join")
        for name in (*names, "age", "join_age"):
            assert np.array_equal(getattr(rf, name), getattr(rg, name)), (gateway, name)
        assert all(np.array_equal(e, f) for e, f in zip(rf.error, rg.error, strict=True))
        for (c, v), (c2, v2) in zip(rf.missed, rg.missed, strict=True):
            assert np.array_equal(c, c2) and np.array_equal(v, v2), gateway
        assert np.array_equal(fast.filter.x, general.filter.x), gateway


def test_a_lost_sync_grows_the_bound_only_when_the_ecus_answered_it(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    """Every frame of one cycle lost at this gateway. Did the plants step on that SYNC? The
    ECUs' alive counters tell: advanced by 2 over the two cycles, they answered it (the SYNC
    was lost at this gateway only), and the filter is a step behind; advanced by 1, they did
    not (the SYNC was lost for every node, the plants are where the filter is)."""
    k = START
    column = {j: c for c, j in enumerate(run.agent_ids)}
    for gateway, warm in started.items():
        answered = copy.deepcopy(warm)
        reports = feed(answered, run, range(k, k + 300), {0: range(k, k + 1)})
        assert [j for j in answered.members if answered.health[j].skipped != (k, k, 0)] == []
        assert any(AgentState.NOT_READY in r.states for r in reports), gateway
        # Not answered: the ECUs skip cycle k, so from k + 1 on they are one step behind the
        # FCC's counter (alive) and their plant (positions): the simulated run shifted by one.
        unanswered = copy.deepcopy(warm)
        reports = []
        for c in range(k + 1, k + 300):
            counter = COUNTERS.cycle.wrap(c)
            commands = {j: float(run.u[c - 1, column[j]]) for j in column}
            reports += unanswered.on_command(counter, COUNTERS.alive.wrap(c), commands, c * 1e-3)
            for j in unanswered.members:
                y, alive = float(run.y[c - 1, column[j]]), COUNTERS.alive.wrap(c - 1)
                reports += unanswered.on_position(j, counter, alive, y, c * 1e-3)
        assert [j for j in unanswered.members if unanswered.health[j].skipped != (k, k, 1)] == []
        not_ok = [r.cycle for r in reports if any(s is not AgentState.OK for s in r.states)]
        assert not_ok == [k], gateway


@pytest.mark.parametrize("gap", [5, 50, 1_000])
def test_a_fault_during_the_wait_after_coasted_cycles_is_judged_on_widened_thresholds(
    started: dict[int, GatewayMonitor], run: Run, gap: int
) -> None:
    """Agent 3's position frames lost for ``gap`` cycles while the SYNCs come (its blocks
    coast), then a sensor bias of 50 µm on it from the first frame back. The EHA block waits
    NOT_READY for its bound (48 to ~400 cycles), but it is judged meanwhile against the
    thresholds widened by what the bound exceeds the headroom by: FAULT after the 3 cycles of
    the 3-of-5 persistence, not at the end of the wait (as before 2026-12-22). Without the
    bias there is no FAULT (here, and in the gap tests above, which run the same path)."""
    back = START + gap
    y = run.y.copy()
    y[back:, run.agent_ids.index(3)] += 50e-6
    biased = Run(run.u, y, run.agent_ids)
    for gateway, warm in started.items():
        m = copy.deepcopy(warm)
        reports = feed(m, biased, range(START, back + 600), {3: range(START, back)})
        waits = [int(e.split("NOT_READY for ")[1].split()[0]) for e in reports[gap].events]
        assert max(waits) >= 13, (gateway, reports[gap].events)
        q = m.members.index(3)
        first = next(r.cycle for r in reports if r.states[q] is AgentState.FAULT)
        assert first - back == 2, gateway
        # The same run without the bias: NOT_READY while the wait lasts, never FAULT.
        clean = copy.deepcopy(warm)
        reports = feed(clean, run, range(START, back + 600), {3: range(START, back)})
        assert faults(reports, clean.members) == [], gateway
        assert any(r.states[q] is AgentState.NOT_READY for r in reports[gap + 3 :]), gateway


def test_after_a_gap_without_syncs_the_wait_is_not_judged(
    started: dict[int, GatewayMonitor], run: Run
) -> None:
    """Every frame lost for 1,000 cycles: the filter did not step while the plants moved on,
    and the bound of that error is a guess (the largest step seen per cycle): 40 against its
    22 at the first cycles back. The wait is not judged on widened thresholds there (it would
    report FAULT on healthy agent 3 from cycle 4 on); the end of the wait is robust to it."""
    for gateway, warm in started.items():
        m = copy.deepcopy(warm)
        q = m.members.index(3)
        lost = {0: range(START, START + 1_000)}
        reports = feed(m, run, range(START, START + 1_005), lost)
        assert reports[-1].states[q] is AgentState.NOT_READY, gateway
        assert m.recovery.widening(q) == float("inf"), gateway
        reports += feed(m, run, range(START + 1_005, START + 2_000), lost)
        assert faults(reports, m.members) == [], gateway
        assert m.recovery.coasted_only[q], gateway  # the wait has ended: judged again
