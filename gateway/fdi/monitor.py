"""The gateway's decision core, sans I/O: frames in (already decoded), verdicts out.

``GatewayMonitor`` aligns the frames of one cycle by their cycle counter, forms ``z_i``, steps
the residual filter, evaluates the thresholds with persistence (or, when the thresholds carry
one, the sequential test of :mod:`gateway.fdi.sequential`: its statistic against its limit,
with the same persistence) and decides, per monitored agent, one of ``OK``, ``FAULT``,
``COMM_LOST``, ``NOT_READY`` or ``DATA_INVALID``. ``FAULT`` is the confirmed state
(:class:`gateway.fdi.decision.FaultConfirmation`: held until the fault has healed); the
per-cycle decision is the report's ``test_failed``. It never imports ``can``, ``cantools`` or
``rerun``: the same object runs live, in replay and in tests.

Timing is by the loop's SYNC (the FCC command): the position frame of cycle ``k`` must arrive
before the command of cycle ``k + deadline_cycles`` and, when ``deadline_seconds`` is set,
within that long of the SYNC's timestamp (judged on the timestamps of the frames that come,
so replay decides as live did). A cycle is processed as soon as all its frames are in, or when
its deadline passes with some missing. A missing frame is not data: the blocks that needed it
coast on the model (:class:`gateway.fdi.filter.ResidualFilter`) and their agents are
``COMM_LOST`` (``DATA_INVALID`` for a bad frame), never ``FAULT``. When a source is back, its
blocks are ``NOT_READY`` for as many cycles as the bound of their coasted error needs
(:mod:`gateway.fdi.recovery`): none after one lost cycle, a few hundred after a long gap or a
join mid-run. While a block waits after coasted cycles (its frames lost or bad while the SYNCs
came) it is judged on its thresholds widened by what the bound exceeds the headroom by
(:meth:`gateway.fdi.recovery.Recovery.widening`): beyond them, with the persistence, it is
``FAULT``; within them it stays ``NOT_READY`` (the sequential test judges no block that is
``NOT_READY``: its statistic starts from 0 once the block is ready). A source is needed by a
block when it is the block's agent, the gateway's own agent (every ``z_ij = y_i - y_j`` needs
``y_i``) or the command (which is the cycle itself).

The cycle counter on the bus has 12 bits: a gateway that receives nothing for 4,096 cycles or
more (its receive buffer overflowed, it was stopped) cannot tell from the counter how often it
wrapped meanwhile. The SYNC's receive timestamp can: a SYNC that comes whole wraps of frame
periods later than its counter says is placed that many wraps on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gateway.bus.e2e import E2EState, E2EStatus, SequenceReceiver, SequenceWindow
from gateway.bus.protocol import AgentState, Counters
from gateway.errors import ConfigError
from gateway.fdi.decision import AlarmLatch, FaultConfirmation, Persistence
from gateway.fdi.filter import ResidualFilter
from gateway.fdi.recovery import Recovery
from gateway.fdi.sequential import SequentialTest
from gateway.fdi.thresholds import GatewayThresholds, design_fingerprint
from gateway.model.agents import FloatArray
from gateway.synthesis.design import FilterDesign

COMMAND = 0  # source id of the FCC command frames (agents are 1..N)


class _Bands:
    """Judges each component's residual against its band; a ``NOT_READY`` component whose
    recovery bound is finite is judged against the band widened by that bound."""

    statistic: FloatArray | None = None

    def __init__(self, upper: FloatArray, lower: FloatArray) -> None:
        self._upper = upper
        self._lower = lower
        self._upper_list = upper.tolist()  # Python floats: cheaper for 3 comparisons
        self._lower_list = lower.tolist()

    def steady(self, r: FloatArray) -> list[bool]:
        """Exceedances of a cycle on which every component is judged (the quiet path)."""
        bands = zip(r.tolist(), self._upper_list, self._lower_list, strict=True)
        return [v > up or v < lo for v, up, lo in bands]

    def judge(
        self, r: FloatArray, evaluated: NDArray[np.bool_], widening: FloatArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """``(exceed, widened)``: ``widening`` is 0 for an evaluated component, the recovery
        bound of a ``NOT_READY`` one, inf for one not judged at all (or lost)."""
        widened = ~evaluated & (widening < math.inf)
        judged = evaluated | widened
        w = np.where(widened, widening, 0.0)
        with np.errstate(invalid="ignore"):  # a lost component's residual is NaN
            out = (r > self._upper + w) | (r < self._lower - w)
        return judged & out, widened


class _Sequential:
    """Judges the sequential test's statistic against its limit, on evaluated components
    only (a ``NOT_READY`` one is not judged: its statistic starts from 0 once ready)."""

    def __init__(self, test: SequentialTest, limit: FloatArray) -> None:
        self.test = test
        self._limit = limit
        self._limit_list = limit.tolist()
        self.statistic: FloatArray | None = None  # this cycle's, for its report

    def steady(self, r: FloatArray) -> list[bool]:
        g = self.test.step(r)
        self.statistic = g
        return [v > h for v, h in zip(g.tolist(), self._limit_list, strict=True)]

    def judge(
        self, r: FloatArray, evaluated: NDArray[np.bool_], widening: FloatArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        g = self.test.step(r, evaluated)
        self.statistic = g
        return evaluated & (g > self._limit), np.zeros(evaluated.shape, dtype=bool)


@dataclass(frozen=True, slots=True)
class MonitorConfig:
    """Deadlines and re-synchronisation of one gateway.

    ``warmup_cycles`` is the least time ``NOT_READY`` after the gateway starts (the recovery
    bound may ask for more when it starts mid-run); after a gap the bound alone decides.
    ``deadline_seconds`` (None: by cycles only) closes a cycle that long after its SYNC.
    ``heal_seconds``: a confirmed fault stays ``FAULT`` until its per-cycle decision has passed
    for this long on evaluated cycles (:class:`gateway.fdi.decision.FaultConfirmation`; 0: the
    per-cycle decision itself).
    """

    deadline_cycles: int = 2
    warmup_cycles: int = 200
    deadline_seconds: float | None = None
    heal_seconds: float = 1.0

    def __post_init__(self) -> None:
        d = self.deadline_seconds
        if d is not None and not (isinstance(d, (int, float)) and 0 < d < float("inf")):
            raise ConfigError(f"deadline_seconds: expected a number > 0 or None, got {d!r}")
        if not (isinstance(self.deadline_cycles, int) and self.deadline_cycles >= 1):
            raise ConfigError(
                f"deadline_cycles: expected an integer >= 1, got {self.deadline_cycles!r}"
            )
        if not (isinstance(self.warmup_cycles, int) and self.warmup_cycles >= 0):
            raise ConfigError(
                f"warmup_cycles: expected an integer >= 0, got {self.warmup_cycles!r}"
            )
        h = self.heal_seconds
        if not (isinstance(h, (int, float)) and 0 <= h < float("inf")):
            raise ConfigError(f"heal_seconds: expected a time >= 0 in s, got {h!r}")

    def heal_cycles(self, period: float) -> int:
        """``heal_seconds`` in whole cycles of ``period`` (rounded up)."""
        return math.ceil(self.heal_seconds / period - 1e-9)


@dataclass(frozen=True, slots=True)
class CycleReport:
    """What the gateway decided for one cycle (``z``/``r`` are NaN where not available)."""

    cycle: int  # unwrapped cycle number (counted on from the first SYNC's counter)
    counter: int  # the cycle counter as on the bus (wrapped)
    timestamp: float  # bus timestamp of the cycle's SYNC
    positions: FloatArray
    z: FloatArray
    residual: FloatArray
    states: tuple[AgentState, ...]  # FAULT: the confirmed state
    changed: bool
    events: tuple[str, ...]
    test_failed: int = 0  # bit q: the per-cycle decision about member q failed this cycle
    commands: FloatArray | None = None  # (m,) the SYNC's commands to the members; None: none
    statistic: FloatArray | None = None  # (m,) the sequential test's (0: not judged); None: bands

    @property
    def fault_mask(self) -> int:
        return sum(1 << q for q, s in enumerate(self.states) if s is AgentState.FAULT)


@dataclass
class SourceHealth:
    """Counters of one source (the command or an agent's position frames)."""

    received: int = 0
    missing: int = 0
    late: int = 0
    invalid: int = 0
    counter_jumps: int = 0
    reordered: int = 0  # frames that came after a newer frame of the same source
    last_alive: int | None = None  # of the newest frame (the highest cycle) seen
    last_cycle: int | None = None
    # The cycles between its newest two frames, when there were any: (first, last, how many
    # of them it did not answer), from their alive counters; None when they cannot tell.
    skipped: tuple[int, int, int] | None = None


@dataclass(slots=True)
class _Pending:
    timestamp: float
    command: dict[int, float] | None = None
    positions: dict[int, float] = field(default_factory=dict)
    invalid: set[int] = field(default_factory=set)


def _bits(flags: NDArray[np.bool_]) -> int:
    """Bit ``q`` set where ``flags[q]``."""
    return sum(1 << q for q, f in enumerate(flags.tolist()) if f)


LATE_HISTORY = 8  # cycles back a late position frame still corrects the filter


@dataclass(slots=True)
class _Step:
    """What one decided cycle fed the filter, kept for late frames (out-of-sequence data)."""

    x: FloatArray  # the filter's state before the cycle
    positions: FloatArray  # (m,) NaN where missing or invalid
    u: FloatArray | None  # (1, m) the commands; None: not stepped
    invalid: frozenset[int]
    available: NDArray[np.bool_]  # per component: stepped with its data


class GatewayMonitor:
    """Decision core of gateway ``design.agent_id``."""

    def __init__(
        self,
        design: FilterDesign,
        thresholds: GatewayThresholds,
        persistence: Persistence,
        config: MonitorConfig | None = None,
        *,
        counters: Counters,
        sync_window: SequenceWindow | None = None,
    ) -> None:
        if thresholds.design_fingerprint != design_fingerprint(design):
            raise ConfigError(
                f"agent {design.agent_id}: the thresholds were calibrated for another design"
            )
        if thresholds.members != design.members:
            raise ConfigError(
                f"agent {design.agent_id}: thresholds for agents {list(thresholds.members)},"
                f" design for {list(design.members)}"
            )
        self.agent_id = design.agent_id
        self.members = design.members
        self.config = config or MonitorConfig()
        self.counters = counters
        self.filter = ResidualFilter(design, runs=1)
        self.upper = thresholds.upper
        self.lower = thresholds.lower
        self.latch = AlarmLatch(len(self.members), persistence)
        # The sequential test, when the thresholds carry one: it judges instead of the bands.
        cusum = thresholds.cusum
        self.decision: _Bands | _Sequential = (
            _Bands(thresholds.upper, thresholds.lower)
            if cusum is None
            else _Sequential(cusum.test(), cusum.limit)
        )
        m = len(self.members)
        self._z_map = np.zeros((m, m))
        self._z_map[:, 0] = 1.0
        self._z_map[1:, 1:] = -np.eye(m - 1)
        self._z_map_t = np.ascontiguousarray(self._z_map.T)
        self._all_ok = tuple(AgentState.OK for _ in self.members)
        self.health: dict[int, SourceHealth] = {s: SourceHealth() for s in (COMMAND, *self.members)}
        self._pending: dict[int, _Pending] = {}
        self._next = 0  # next cycle to process
        self._sync: int | None = None  # latest SYNC cycle (unwrapped)
        self._sync_time = math.nan  # its receive timestamp
        self.sync_check = SequenceReceiver(counters, sync_window)
        self._notes: list[str] = []  # events between cycles, told with the next cycle's
        assert design.dt is not None  # the filter takes discrete designs only
        self._period = design.dt
        self.confirmation = FaultConfirmation(m, self.config.heal_cycles(design.dt))
        self._latest = -np.inf  # the latest timestamp of a frame (the seconds deadline's clock)
        self.recovery = Recovery(design, thresholds, self.config.warmup_cycles)
        self._was_available = np.zeros(m, dtype=bool)
        self._all_available = np.ones(m, dtype=bool)
        self._all_available.flags.writeable = False  # shared by the steady cycles' history
        self._history: dict[int, _Step] = {}
        self._gap = np.full((m, 2), -1, dtype=np.int64)  # per component: its last gap's cycles
        self.late_used = 0  # late position frames that corrected the filter afterwards
        self._states: tuple[AgentState, ...] = tuple(AgentState.NOT_READY for _ in self.members)
        self.processed = 0

    # --- cycle numbers ---------------------------------------------------------------------

    def _unwrap(self, counter: int) -> int:
        """The unwrapped cycle nearest the latest SYNC with this counter."""
        return self.counters.cycle.unwrap(counter, self._sync)

    def _unwrap_sync(self, counter: int, timestamp: float) -> int:
        """The unwrapped cycle of a SYNC: nearest the latest SYNC, and as many whole wraps of
        the counter later as the receive clock says passed beyond that (none when the clock
        runs faster than the loop, as on the embedded bus, or is not a number)."""
        cycle = self._unwrap(counter)
        if self._sync is None or cycle <= self._sync:
            return cycle
        elapsed = (timestamp - self._sync_time) / self._period
        if not math.isfinite(elapsed):
            return cycle
        modulo = self.counters.cycle.modulo
        wraps = math.floor((elapsed - (cycle - self._sync)) / modulo + 0.5)
        return cycle + max(wraps, 0) * modulo

    # --- inputs ----------------------------------------------------------------------------

    def on_command(
        self, counter: int, alive: int, commands: dict[int, float], timestamp: float
    ) -> list[CycleReport]:
        """The SYNC of cycle ``counter``: opens it and closes overdue cycles.

        A SYNC out of sequence (:class:`gateway.bus.e2e.SequenceReceiver`: its cycle too far
        from the latest SYNC's, or its alive counter disagreeing) is refused: it opens nothing
        and moves nothing, and counts as a counter jump of the command.
        """
        if self._sync is None:
            self._sync = counter
            self._next = counter
        cycle = self._unwrap_sync(counter, timestamp)
        was = self.sync_check.state
        status = self.sync_check.check(cycle, alive)
        if status is E2EStatus.WRONG_SEQUENCE:
            self.health[COMMAND].counter_jumps += 1
            if was is not E2EState.INVALID:
                self._notes.append(
                    f"SYNC refused: counter {counter}, alive {alive} out of sequence after"
                    f" counter {self.counters.cycle.wrap(self._sync)} (cycle {self._next})"
                )
            if self._next <= cycle <= self._sync + self.sync_check.window.max_delta:
                # a cycle within reach, with a bad alive counter: that cycle's SYNC is invalid
                pending = self._pending.setdefault(cycle, _Pending(timestamp))
                pending.invalid.add(COMMAND)
                return self._drain()
            return []
        if status is E2EStatus.RESYNC:
            cycle = self._resync(counter)
        elif was is E2EState.INVALID and status in (E2EStatus.OK, E2EStatus.OK_SOME_LOST):
            self._notes.append(f"SYNC back in sequence at counter {counter} (cycle {cycle})")
        if cycle < self._next or (cycle in self._pending and self._pending[cycle].command):
            self.health[COMMAND].late += 1  # a repeated or old SYNC: not a new cycle
            return []
        self.health[COMMAND].received += 1
        self._latest = max(self._latest, timestamp)
        if cycle >= self._sync:
            self._sync, self._sync_time = cycle, timestamp
        pending = self._pending.setdefault(cycle, _Pending(timestamp))
        pending.timestamp = timestamp
        if self._alive_ok(COMMAND, cycle, alive):
            pending.command = {j: commands[j] for j in self.members}
        else:
            pending.invalid.add(COMMAND)
        return self._drain()

    def _resync(self, counter: int) -> int:
        """The SYNCs refused in a row ran in sequence: follow them from ``counter`` on (the FCC
        restarted, or this gateway missed more SYNCs than the window). Numbered after every
        cycle already opened; the cycles between are closed as lost."""
        cycle = self.sync_check.cycle
        assert cycle is not None
        modulo = self.counters.cycle.modulo
        if cycle < self._next:
            cycle += -(-(self._next - cycle) // modulo) * modulo
            self.sync_check.renumber(cycle)
        health = self.health[COMMAND]
        health.last_alive = health.last_cycle = None  # the alive check starts again here
        self._notes.append(
            f"SYNC re-synchronised: following counter {counter} after"
            f" {self.sync_check.window.resync_frames - 1} refused in sequence (cycle {cycle})"
        )
        return cycle

    def on_position(
        self, agent: int, counter: int, alive: int, position: float, timestamp: float
    ) -> list[CycleReport]:
        """The position frame of ``agent`` for cycle ``counter``."""
        if agent not in self.members or self._sync is None:
            return []  # another gateway's business, or nothing aligned before the first SYNC
        cycle = self._unwrap(counter)
        if cycle < self._next:
            self.health[agent].late += 1  # its cycle is closed: its verdict stands
            self._late_position(agent, cycle, position)
            return []
        self.health[agent].received += 1
        if timestamp > self._latest:  # noqa: PLR1730 (cheaper than the builtin, per frame)
            self._latest = timestamp
        pending = self._pending.get(cycle)
        if pending is None:
            pending = self._pending[cycle] = _Pending(timestamp)
        if agent in pending.positions or not self._alive_ok(agent, cycle, alive):
            pending.positions.pop(agent, None)
            pending.invalid.add(agent)
        elif agent not in pending.invalid:
            pending.positions[agent] = position
        return self._drain()

    def on_bad_frame(self, source: int, counter: int | None = None) -> list[CycleReport]:
        """A frame of ``source`` (``COMMAND`` or an agent) failed its CRC/length/range checks.

        ``counter`` is its cycle counter when it could be read, else the next open cycle is
        blamed (the frame was for the present cycle or a later one).
        """
        if source not in self.health:
            return []
        self.health[source].invalid += 1
        if self._sync is None:
            return []
        cycle = self._unwrap(counter) if counter is not None else self._sync
        cycle = max(cycle, self._next)
        pending = self._pending.setdefault(cycle, _Pending(float("nan")))
        pending.invalid.add(source)
        pending.positions.pop(source, None)
        return self._drain()

    def _late_position(self, agent: int, cycle: int, position: float) -> None:
        """A position frame after its cycle was decided: the verdicts stand (it was COMM_LOST),
        but the filter is stepped again from that cycle with it, so its state is what it would
        have been with the frame on time, and a gap it fills completely costs nothing more."""
        step = self._history.get(cycle)
        q = self.members.index(agent)
        if step is None or agent in step.invalid or not np.isnan(step.positions[q]):
            return  # too old, its cycle had a bad frame of this source, or a duplicate
        step.positions[q] = position
        self.late_used += 1
        x = step.x.copy()
        for k in range(cycle, self._next):
            s = self._history[k]
            s.x = x.copy()
            if s.u is not None:
                self.filter.x[0] = x
                z, s.available = self._z(s.positions)
                self.filter.step(np.where(np.isnan(z), 0.0, z)[None, :], s.u, s.available)
                x = self.filter.x[0].copy()
        self.filter.x[0] = x
        for q2 in range(len(self.members)):
            start, end = self._gap[q2]
            if 0 <= start < end and all(
                k in self._history and self._history[k].available[q2] for k in range(start, end)
            ):
                self.recovery.repair(q2, self._next - start)
                self._gap[q2] = -1

    def _z(self, positions: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """``z_i`` from the positions that exist (NaN where a component lacks its own position
        or the neighbour's), and which components have both."""
        missing = np.isnan(positions)
        z = np.where(missing, 0.0, positions) @ self._z_map_t
        z[missing[0] | missing] = np.nan
        z[0] = positions[0]
        return z, ~(missing[0] | missing)

    def _alive_ok(self, source: int, cycle: int, alive: int) -> bool:
        """E2E alive check: the counter advances by at least 1 and at most the cycles since the
        source's newest frame (a sender advances it per frame it sends, so a cycle it did not
        answer, or a frame lost on the way, leaves a smaller step).

        A frame older than the newest one of its source (overtaken on the way: a loaded host's
        receive path can reorder one sender's frames) is checked backwards against that newest
        frame, which stays the reference. A repeated counter, a step that the cycles do not
        explain, or a restarted sender is a counter jump. After as many cycles as the counter
        has values, any step is possible.
        """
        h = self.health[source]
        if h.last_alive is None or h.last_cycle is None:
            h.last_alive, h.last_cycle = alive, cycle
            return True
        modulo = self.counters.alive.modulo
        if cycle < h.last_cycle:
            h.reordered += 1
            cycles, step = h.last_cycle - cycle, self.counters.alive.wrap(h.last_alive - alive)
        else:
            cycles, step = cycle - h.last_cycle, self.counters.alive.wrap(alive - h.last_alive)
            if cycles > 1:
                told = cycles < modulo and 1 <= step <= cycles
                h.skipped = (h.last_cycle + 1, cycle - 1, cycles - step) if told else None
            h.last_alive, h.last_cycle = alive, cycle
        ok = cycles > 0 and (cycles >= modulo or 1 <= step <= cycles)
        if not ok:
            h.counter_jumps += 1
        return ok

    def _ecu_stepped(self, agent: int, cycle: int, p: _Pending) -> bool:
        """Did ``agent``'s ECU step on ``cycle``, whose SYNC this gateway lost? An ECU steps
        on the SYNC and answers it, and advances its alive counter per answer: a frame of that
        cycle says yes; the alive counters of its frames around the cycle say whether it
        answered the cycles between them. When they cannot tell (a longer gap that it answered
        in part, or no frame since), it is taken to have stepped: the safe side of the bound."""
        if agent in p.positions or agent in p.invalid:
            return True
        skipped = self.health[agent].skipped
        if skipped is None or not skipped[0] <= cycle <= skipped[1]:
            return True
        first, last, unanswered = skipped
        return unanswered != last - first + 1

    # --- processing ------------------------------------------------------------------------

    def _complete(self, p: _Pending) -> bool:
        """Every frame of the cycle is in, valid or not. (Only members and the command are
        entered, and an agent is never both in ``positions`` and ``invalid``.)"""
        invalid = len(p.invalid)
        if COMMAND in p.invalid:
            invalid -= 1
        elif p.command is None:
            return False
        return len(p.positions) + invalid == len(self.members)

    def _drain(self) -> list[CycleReport]:
        reports: list[CycleReport] = []
        assert self._sync is not None
        while self._next <= self._sync:
            p = self._pending.get(self._next)
            overdue = self._sync >= self._next + self.config.deadline_cycles
            seconds = self.config.deadline_seconds
            if not overdue and seconds is not None and p is not None and p.command is not None:
                overdue = self._latest > p.timestamp + seconds
            if p is None:
                if not overdue:
                    break
                p = _Pending(float("nan"))
            elif not (self._complete(p) or overdue):
                break
            self._pending.pop(self._next, None)
            reports.append(self._process(self._next, p))
            self._next += 1
        return reports

    def _steady(self, p: _Pending) -> bool:
        """The common cycle: every frame in and valid, and every block evaluated as before."""
        return (
            p.command is not None
            and not p.invalid
            and len(p.positions) == len(self.members)
            and self.processed > 0
            and bool(self._was_available.all())
            and self.recovery.evaluating()
        )

    def _process_steady(self, cycle: int, p: _Pending) -> CycleReport:
        """:meth:`_process` for a :meth:`_steady` cycle, with the same result and less work:
        when nothing exceeds and no alarm is raised (the common cycle of a healthy run), the
        latch, the recovery and the confirmation take their quiet paths."""
        assert p.command is not None
        members = self.members
        positions = np.array([p.positions[j] for j in members])
        z = positions @ self._z_map_t
        x = self.filter.x[0].copy()
        u = np.array([[p.command[j] for j in members]])
        r = self.filter.step(z[None, :], u)[0]
        self._history[cycle] = _Step(x, positions, u, frozenset(), self._all_available)
        self._history.pop(cycle - LATE_HISTORY, None)
        exceeded = self.decision.steady(r)
        if any(exceeded) or self.latch.raised:
            exceed = np.array(exceeded)
            alarm = self.latch.step(exceed)
            self.recovery.observe(x, self.filter.x[0], u[0], ~exceed & ~alarm, self._all_available)
            confirmed = self.confirmation.step(alarm, self._all_available)
        else:
            alarm = self.latch.step_passed()
            self.recovery.observe_all(x, self.filter.x[0], u[0])
            confirmed = self.confirmation.step_passed()
        self.recovery.evaluated()
        if self.confirmation.any_confirmed:
            states = tuple(AgentState.FAULT if a else AgentState.OK for a in confirmed.tolist())
        else:
            states = self._all_ok
        failed = _bits(alarm) if self.latch.raised else 0
        return self._report(cycle, p.timestamp, positions, z, r, states, [], failed, u)

    def _process(self, cycle: int, p: _Pending) -> CycleReport:
        if self._steady(p):
            return self._process_steady(cycle, p)
        m = len(self.members)
        events: list[str] = []
        command_ok = p.command is not None and COMMAND not in p.invalid
        if not command_ok:
            self.health[COMMAND].missing += p.command is None and COMMAND not in p.invalid
        source_state: dict[int, AgentState] = {}
        for j in self.members:
            if j in p.invalid:
                source_state[j] = AgentState.DATA_INVALID
            elif j not in p.positions:
                source_state[j] = AgentState.COMM_LOST
                self.health[j].missing += 1
        positions = np.array([p.positions.get(j, np.nan) for j in self.members])
        z, _ = self._z(positions)
        own = self.members[0]
        available = np.zeros(m, dtype=bool)
        reason: list[AgentState] = []
        for q, j in enumerate(self.members):
            lost = [s for s in (source_state.get(j), source_state.get(own)) if s is not None]
            if not command_ok:
                lost.append(
                    AgentState.DATA_INVALID if COMMAND in p.invalid else AgentState.COMM_LOST
                )
            available[q] = not lost
            reason.append(
                AgentState.DATA_INVALID if AgentState.DATA_INVALID in lost else AgentState.COMM_LOST
            )
        if self.processed == 0 and command_ok and np.all(positions == 0.0):
            self.recovery.start_at_rest()
        x = self.filter.x[0].copy()
        u = None
        if command_ok:
            assert p.command is not None
            u = np.array([[p.command[j] for j in self.members]])
            r = self.filter.step(np.where(np.isnan(z), 0.0, z)[None, :], u, available)[0]
        else:
            r = np.full(m, np.nan)  # no SYNC: the actuators did not step either
        x_next = self.filter.x[0]
        stepped = available if u is not None else np.zeros(m, dtype=bool)
        self._history[cycle] = _Step(x, positions.copy(), u, frozenset(p.invalid), stepped)
        self._history.pop(cycle - LATE_HISTORY, None)
        states: list[AgentState] = []
        widening = np.full(m, math.inf)  # 0: evaluated; a NOT_READY one's recovery bound
        for q, j in enumerate(self.members):
            if not available[q]:
                if self._was_available[q]:
                    events.append(f"agent {j}: {reason[q].name} (cycle {cycle})")
                if self._was_available[q] or self._gap[q, 0] < 0:
                    self._gap[q] = (cycle, -1)
                self._was_available[q] = False
                self.recovery.lost(
                    q,
                    x_next,
                    stepped=command_ok,
                    ecu_stepped=command_ok or self._ecu_stepped(j, cycle, p),
                )
                self.latch.reset(q)
                states.append(reason[q])
                continue
            if not self._was_available[q]:
                self._gap[q, 1] = cycle
                gap, wait = self.recovery.resume(q)
                if gap and not self.recovery.joining[q]:
                    events.append(
                        f"agent {j}: frames back after {gap} cycles, NOT_READY for {wait}"
                        f" (recovery bound) (cycle {cycle})"
                    )
                elif gap:
                    events.append(f"agent {j}: frames back while joining (cycle {cycle})")
            self._was_available[q] = True
            if not self.recovery.ready(q):
                states.append(AgentState.NOT_READY)
                widening[q] = self.recovery.widening(q)
                continue
            widening[q] = 0.0
            states.append(AgentState.OK)
        evaluated = np.array([s is AgentState.OK for s in states])
        exceed, widened = self.decision.judge(r, evaluated, widening)
        judged = evaluated | widened
        alarm = self.latch.step(exceed & judged)
        if u is not None:
            self.recovery.observe(x, x_next, u[0], evaluated & ~exceed & ~alarm, available)
        alarm &= judged
        confirmed = self.confirmation.step(alarm, evaluated, widened)
        states = [
            AgentState.FAULT if (judged[q] and confirmed[q]) else s for q, s in enumerate(states)
        ]
        failed = _bits(alarm) if alarm.any() else 0
        return self._report(cycle, p.timestamp, positions, z, r, tuple(states), events, failed, u)

    def _report(
        self,
        cycle: int,
        timestamp: float,
        positions: FloatArray,
        z: FloatArray,
        r: FloatArray,
        new_states: tuple[AgentState, ...],
        events: list[str],
        failed: int,
        u: FloatArray | None,
    ) -> CycleReport:
        """The cycle's verdicts become the monitor's; a change to or from FAULT is an event.
        ``failed``: the per-cycle decision (``test_failed``, bit per member); ``u``: the
        ``(1, m)`` commands (None: no valid SYNC)."""
        if self._notes:
            events = [*self._notes, *events]
            self._notes.clear()
        changed = new_states != self._states
        if changed:
            for q, (old, new) in enumerate(zip(self._states, new_states, strict=True)):
                if old != new and (new is AgentState.FAULT or old is AgentState.FAULT):
                    events.append(
                        f"agent {self.members[q]}: {old.name} -> {new.name} (cycle {cycle})"
                    )
        self._states = new_states
        self.processed += 1
        return CycleReport(
            cycle=cycle,
            counter=self.counters.cycle.wrap(cycle),
            timestamp=timestamp,
            positions=positions,
            z=z,
            residual=r,
            states=new_states,
            changed=changed,
            events=tuple(events),
            test_failed=failed,
            commands=None if u is None else u[0],
            statistic=self.decision.statistic,
        )

    @property
    def states(self) -> tuple[AgentState, ...]:
        return self._states

    @property
    def last_counter(self) -> int:
        """Cycle counter (as on the bus) of the latest SYNC, 0 before any."""
        return 0 if self._sync is None else self.counters.cycle.wrap(self._sync)
