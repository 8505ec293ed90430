"""The thin runtime: buses, the DBC codec, the clock and the recorder, wired to the cores.

The bus is always passed in (a ``can.BusABC``); only the CLI creates buses. Two ways to run:

* :func:`run_embedded`: every node in one thread on the in-process zero-copy bus
  (:class:`gateway.bus.embedded.EmbeddedBus`, python-can interface ``hil-embedded``), each
  with its own bus object that receives only the ids the node needs, stepped cycle by cycle
  (the FCC's SYNC is the clock; nodes only talk through the bus). Runs as fast as the CPU
  allows.
* :func:`run_fcc`, :func:`run_node`: one node per process on any python-can bus, in real
  time (the FCC sends a SYNC every period).

Both take an optional ``log`` callback that is given every frame the node receives or sends
(``gateway.logs.buslog.BusLogWriter`` writes them to a file), and :mod:`gateway.logs.replay` feeds a
recorded log to the same :class:`GatewayNode` with the log's timestamps as its clock.
"""

from __future__ import annotations

import copy
import signal
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Protocol

import can
import numpy as np
from can.typechecking import CanFilter

from gateway.bus.codec import FrameCodec
from gateway.bus.embedded import INTERFACE as EMBEDDED_INTERFACE
from gateway.bus.embedded import EmbeddedBus
from gateway.bus.frames import BadFrameError, CommandFrame, Frame, PositionFrame, StatusFrame
from gateway.bus.health import FrameCounters
from gateway.bus.protocol import AgentState
from gateway.errors import ConfigError, FrameError
from gateway.fdi.monitor import COMMAND, CycleReport, GatewayMonitor
from gateway.fdi.telemetry import GatewayTelemetry, TimingSummary
from gateway.sim.bus_faults import (
    BusFaultRule,
    BusJitter,
    FaultInjector,
    JitterCounts,
    RawFrame,
    RuleCounts,
)
from sim_ecus.nodes import EcuNode, FccNode

Progress = Callable[[int, int], None]
Clock = Callable[[], float]
FrameLog = Callable[[can.Message], None]


@dataclass(frozen=True, slots=True)
class WatchdogTiming:
    """The gateway's SYNC watchdog, from the frame period.

    Attributes
    ----------
    sync_timeout
        No SYNC for this long (20 periods, at least 50 ms) and the FCC is lost.
    status_interval
        While it is lost, every agent is reported COMM_LOST this often (10 periods).
    poll
        The receive loop's timeout: with no frame, the watchdog runs this often.
    """

    sync_timeout: float
    status_interval: float
    poll: float

    @classmethod
    def for_period(cls, period: float) -> WatchdogTiming:
        sync_timeout = max(20 * period, 0.05)
        return cls(sync_timeout, 10 * period, min(0.05, sync_timeout / 2))


# --- gateway node ------------------------------------------------------------------------------


def decoded(codec: FrameCodec, msg: can.Message) -> tuple[Frame | None, FrameError | None]:
    """``msg`` decoded, or the error decoding raised (a gateway counts it, never raises it)."""
    try:
        return codec.decode(msg), None
    except FrameError as exc:
        return None, exc


class EventLog:
    """A gateway's events, bounded: the first ``head`` and the latest ``tail`` are kept, the
    ones between only counted (what explains a verdict is where a trouble began and how it
    ended; a run of hours at 1 % bad frames would otherwise keep every one, ~100 B each).
    """

    def __init__(self, head: int = 200, tail: int = 2000) -> None:
        self._head_size = head
        self.head: list[str] = []
        self.tail: deque[str] = deque(maxlen=tail)
        self.total = 0

    def append(self, event: str) -> None:
        self.total += 1
        if len(self.head) < self._head_size:
            self.head.append(event)
        else:
            self.tail.append(event)

    def extend(self, events: Iterable[str]) -> None:
        for event in events:
            self.append(event)

    @property
    def dropped(self) -> int:
        """Events counted but not kept."""
        return self.total - len(self.head) - len(self.tail)

    def __iter__(self) -> Iterator[str]:
        yield from self.head
        yield from self.tail

    def __len__(self) -> int:
        return len(self.head) + len(self.tail)

    def lines(self) -> list[str]:
        """Every kept event, with a line where some were not kept."""
        gap = [f"... {self.dropped} events not kept ..."] if self.dropped else []
        return [*self.head, *gap, *self.tail]


class GatewayNode:
    """Decodes frames, feeds the :class:`GatewayMonitor`, encodes its status frames.

    Status frames go out every ``status_period`` cycles and at once when a verdict changes;
    residual frames (monitoring) every ``residual_period`` cycles when all components exist.
    One malformed frame never stops the node: it is counted and blamed on its source.

    ``clock`` gives the time the SYNC watchdog (:meth:`on_idle`) compares with: the monotonic
    clock live, the recorded frame's timestamp in replay (:mod:`gateway.logs.replay`).

    ``telemetry`` measures the timing from the frames' receive timestamps (``msg.timestamp``)
    and, for the status frames that raise a FAULT, the send timestamp their sender sets on
    the returned message (:mod:`gateway.fdi.telemetry`); :meth:`timing` gives the figures,
    the recorder gets them every ``timing_period`` cycles and at :meth:`close`.
    """

    def __init__(
        self,
        codec: FrameCodec,
        monitor: GatewayMonitor,
        *,
        status_period: int = 10,
        residual_period: int = 10,
        recorder: GatewayRecorderLike | None = None,
        clock: Clock = time.monotonic,
        timing_period: int = 1000,
    ) -> None:
        self.codec = codec
        self.clock = clock
        self.monitor = monitor
        self.agent = monitor.agent_id
        self.status_period = status_period
        self.residual_period = residual_period
        self.recorder = recorder
        self.counters = FrameCounters()
        self.alive = 0
        self.reports = 0
        self.events = EventLog()
        self._source_of = {codec.frame_id("command"): COMMAND}
        for j in monitor.members:
            self._source_of[codec.frame_id("position", j)] = j
        self._last_sync: float | None = None
        self._last_lost: float | None = None
        self.last_activity: float | None = None  # clock time of the last SYNC
        # None: every frame. A gateway's counters are the bus's health as it sees it (bad and
        # foreign frames from any sender, the other gateways' frames), so it hears everything.
        self.frame_ids: frozenset[int] | None = None
        self._residual_capacity = codec.residual_capacity(self.agent)
        lacking = sorted(set(monitor.members) - set(codec.status_slots(self.agent)))
        if lacking:
            raise ConfigError(
                f"{codec.path}: GW_Status_{self.agent}: expected a State_A slot for every agent"
                f" gateway {self.agent} monitors {sorted(monitor.members)}, got none for"
                f" {lacking} (a bus definition made for another topology?"
                " hil-fdi dbc makes one for this system)"
            )
        self.telemetry = GatewayTelemetry.for_monitor(monitor)
        self.timing_period = timing_period
        self._last_report: CycleReport | None = None

    def on_message(self, msg: can.Message) -> list[can.Message]:
        return self.on_decoded(msg, *decoded(self.codec, msg))

    def on_decoded(
        self, msg: can.Message, frame: Frame | None, error: FrameError | None = None
    ) -> list[can.Message]:
        """:meth:`on_message` for a frame already decoded by this node's codec (``frame``, or
        the ``error`` that decoding raised): a :class:`GatewayGroup` decodes each frame once."""
        self.counters.received += 1
        self.telemetry.faults.resolve()  # the status frames sent since the last call
        if isinstance(error, BadFrameError):
            self.counters.bad[error.kind] = self.counters.bad.get(error.kind, 0) + 1
            source = self._source_of.get(msg.arbitration_id)
            reports = [] if source is None else self.monitor.on_bad_frame(source)
            return self._emit(reports)
        if error is not None:  # any other decoding problem: counted, never raised
            self.counters.bad["format"] = self.counters.bad.get("format", 0) + 1
            self.events.append(str(error))
            return []
        if isinstance(frame, CommandFrame):
            self._last_sync = self.last_activity = self.clock()
            if self._last_lost is not None:
                self.events.append("SYNC back: re-synchronising")
                self._last_lost = None
            self.telemetry.sync.on_sync(frame.cycle, msg.timestamp)
            reports = self.monitor.on_command(
                frame.cycle, frame.alive, frame.commands, msg.timestamp
            )
        elif isinstance(frame, PositionFrame):
            self.telemetry.sync.on_position(frame.agent, frame.cycle, msg.timestamp)
            reports = self.monitor.on_position(
                frame.agent, frame.cycle, frame.alive, frame.position, msg.timestamp
            )
        else:
            if frame is None:
                self.counters.foreign += 1
            reports = []
        return self._emit(reports)

    def on_idle(self, now: float, sync_timeout: float, status_interval: float) -> list[can.Message]:
        """Real-time watchdog: no SYNC for ``sync_timeout`` s means the FCC is lost.

        Then every monitored agent is COMM_LOST (nothing can be evaluated without commands),
        reported every ``status_interval`` s until the SYNC is back.
        """
        if self._last_sync is None or now - self._last_sync < sync_timeout:
            return []
        if self._last_lost is not None and now - self._last_lost < status_interval:
            return []
        if self._last_lost is None:
            self.events.append(f"no SYNC for {now - self._last_sync:.3f} s: FCC lost")
        self._last_lost = now
        states = {j: AgentState.COMM_LOST for j in self.monitor.members}
        counter = self.monitor.last_counter
        msg = self.codec.encode_status(self.agent, counter, self.alive, states).message
        self.alive = self.codec.counters.alive.advance(self.alive)
        return [msg]

    def _emit(self, reports: Sequence[CycleReport]) -> list[can.Message]:
        out: list[can.Message] = []
        for report in reports:
            self.reports += 1
            self.events.extend(report.events)
            raised = self.telemetry.faults.on_report(report)
            self._last_report = report
            if self.recorder is not None:
                self.recorder.add(report, self.monitor, self.counters)
                if self.reports % self.timing_period == 0:
                    self.recorder.add_timing(report.cycle, report.timestamp, self.timing())
            if report.changed or report.cycle % self.status_period == 0:
                states = {
                    j: AgentState(int(s))
                    for j, s in zip(self.monitor.members, report.states, strict=True)
                }
                status = self.codec.encode_status(
                    self.agent,
                    report.counter,
                    self.alive,
                    states,
                    test_failed=self._test_failed_slots(report),
                )
                out.append(status.message)
                self.alive = self.codec.counters.alive.advance(self.alive)
                if raised:
                    self.telemetry.faults.status_frame(status.message)
            if report.cycle % self.residual_period == 0 and np.all(np.isfinite(report.residual)):
                # Monitoring only: what does not fit the frame is not sent (the status frame
                # carries every verdict).
                shown = report.residual[: self._residual_capacity]
                out.append(
                    self.codec.encode_residual(
                        self.agent, report.counter, [float(v) for v in shown]
                    ).message
                )
        return out

    def _test_failed_slots(self, report: CycleReport) -> int:
        """The report's per-cycle failures (bit per member) as bits per agent (bit ``j - 1``
        for agent ``j``), as :meth:`FrameCodec.encode_status` takes them."""
        bits = report.test_failed
        if not bits:
            return 0
        return sum(1 << (j - 1) for q, j in enumerate(self.monitor.members) if bits >> q & 1)

    def timing(self) -> TimingSummary:
        """The timing figures so far, with the monitor's deadline counts per source."""
        return self.telemetry.summary(self.monitor.health)

    def close(self) -> None:
        if self.recorder is not None:
            last = self._last_report
            if last is not None:
                self.recorder.add_timing(last.cycle, last.timestamp, self.timing())
            note = self.recorder.close()
            if note is not None:
                self.events.append(note)


class GatewayGroup:
    """Several gateways in one process (``hil-fdi gateway --agent 1 2 3``), as a rig computer
    may host them: each frame is received and decoded once and given to every gateway in turn.
    Each keeps its own monitor, recorder, status frames and figures, and decides as it would
    alone; the host saves a receive, a decode and a loop per frame for every gateway beyond the
    first."""

    def __init__(self, nodes: Sequence[GatewayNode]) -> None:
        if not nodes or any(n.codec is not nodes[0].codec for n in nodes):
            raise ValueError("a gateway group needs one or more gateways sharing one codec")
        self.nodes = tuple(nodes)
        self.codec = nodes[0].codec

    def on_message(self, msg: can.Message) -> list[can.Message]:
        frame, error = decoded(self.codec, msg)
        return [out for n in self.nodes for out in n.on_decoded(msg, frame, error)]

    def on_idle(self, now: float, sync_timeout: float, status_interval: float) -> list[can.Message]:
        return [out for n in self.nodes for out in n.on_idle(now, sync_timeout, status_interval)]

    @property
    def last_activity(self) -> float | None:
        times = [n.last_activity for n in self.nodes if n.last_activity is not None]
        return max(times) if times else None

    def close(self) -> None:
        for n in self.nodes:
            n.close()


class GatewayRecorderLike(Protocol):
    """What :class:`GatewayNode` needs of a recorder.

    Implemented by :class:`gateway.store.recording.GatewayRecorder`.
    """

    path: Path | None  # the file written, if any

    def add(
        self, report: CycleReport, monitor: GatewayMonitor, counters: FrameCounters
    ) -> None: ...

    def add_timing(self, cycle: int, timestamp: float, timing: TimingSummary) -> None: ...

    def close(self) -> str | None: ...  # a note on what could not be sent, if any


# --- observing the bus -------------------------------------------------------------------------


class StatusObserver:
    """Collects the status frames on the bus, as any other node could decode them."""

    def __init__(self, codec: FrameCodec) -> None:
        self.codec = codec
        self.frames: list[tuple[float, StatusFrame]] = []
        self.bad = 0
        self._ids = frozenset(codec.frame_id("status", j) for j in codec.agents)
        self.frame_ids: frozenset[int] | None = self._ids  # the only frames it looks at

    def on_message(self, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id not in self._ids:
            return []
        try:
            frame = self.codec.decode(msg)
        except FrameError:
            self.bad += 1
            return []
        if isinstance(frame, StatusFrame):
            self.frames.append((msg.timestamp, frame))
        return []


# --- embedded: all nodes in one thread on the embedded bus --------------------------------------


class Listener(Protocol):
    """Anything that takes frames off a bus and may answer with frames.

    It must not change a frame it is given: on the embedded bus every node gets the same
    message object. A node with a ``frame_ids`` attribute (a set of arbitration ids, or None
    for every frame) gets only those frames on the embedded bus; without one, every frame.
    """

    def on_message(self, msg: can.Message) -> list[can.Message]: ...


def receive_filters(node: object) -> list[CanFilter] | None:
    """python-can ``can_filters`` for the ids ``node`` needs (its ``frame_ids``; None: all).

    Each filter matches one whole arbitration id, standard or extended, as the nodes' own
    ``msg.arbitration_id`` tests do.
    """
    ids: Iterable[int] | None = getattr(node, "frame_ids", None)
    if ids is None:
        return None
    return [CanFilter(can_id=i, can_mask=0x1FFFFFFF) for i in sorted(ids)]


Node = EcuNode | GatewayNode | StatusObserver | Listener


@dataclass(frozen=True, slots=True)
class EmbeddedRun:
    """What :func:`run_embedded` did: cycles run, the jitter's counts if any, and what each
    bus fault did (in the order of the rules; the jitter last)."""

    cycles: int
    jitter: JitterCounts | None = None
    bus_faults: tuple[RuleCounts, ...] = ()


def message_of(frame: RawFrame, like: can.Message | None = None) -> can.Message:
    """A frame the injector returned, as a message to send: ``like`` itself when the frame
    is unchanged (same id and data), else a new data frame of ``like``'s kind (classic or CAN
    FD; classic without ``like``)."""
    if like is not None and frame.frame_id == like.arbitration_id and frame.data == like.data:
        return like
    fd = like is not None and like.is_fd
    return can.Message(
        arbitration_id=frame.frame_id,
        is_extended_id=False if like is None else like.is_extended_id,
        is_fd=fd,
        bitrate_switch=fd and like is not None and like.bitrate_switch,
        dlc=len(frame.data),
        data=frame.data,
    )


def run_embedded(
    fcc: FccNode,
    nodes: Sequence[Node],
    channel: str,
    cycles: int,
    progress: Progress | None = None,
    stop: threading.Event | None = None,
    log: FrameLog | None = None,
    *,
    period: float = 0.001,
    start_time: float | None = None,
    jitter: BusJitter | None = None,
    bus_faults: Sequence[BusFaultRule] = (),
    interface: str = EMBEDDED_INTERFACE,
) -> EmbeddedRun:
    """Run ``cycles`` SYNC cycles with every node on its own bus object of ``interface``.

    The bus is the zero-copy :class:`~gateway.bus.embedded.EmbeddedBus` by default (a test may
    name python-can's ``virtual`` to compare, unfiltered). Each node's embedded bus object has
    the receive filters of its ``frame_ids`` (:func:`receive_filters`): an ECU gets the SYNC
    only, the observer the status frames, a gateway every frame. Every receiver gets the sent
    message object itself, so no node may change a frame it received.

    ``nodes[0]`` shares its bus object with the FCC, so it must be a node that does not need
    the commands (the :class:`StatusObserver`).

    After each SYNC, the nodes' buses are drained round-robin until no frame is in flight, so
    every node sees every frame of the cycle before the next SYNC (as on a real bus within a
    period). ``log`` is given every frame in global send order, which is the order in which
    every node receives them. Returns the number of cycles run (fewer if ``stop`` was set) and,
    with ``jitter``, what the injector did.

    ``bus_faults`` (:class:`~gateway.sim.bus_faults.BusFaultRule`) act on every frame sent,
    the SYNC included, in cycle ``k`` at ``t = k * period`` (the run's time moves in whole
    cycles): dropped, delayed, duplicated, changed, or added as a flood. ``jitter``
    (:class:`~gateway.sim.bus_faults.BusJitter`) then delays or drops ``ECU_Position``
    frames, seeded, frame by frame; the SYNC and the gateways' frames are never jittered.
    Both go through one :class:`~gateway.sim.bus_faults.FaultInjector`. A frame of cycle
    ``k`` delayed by ``d`` cycles (or by ms: at the first SYNC at or after its due time) is
    sent right after the SYNC of ``k + d``, before the nodes answer that SYNC, from its
    sender's bus object; flood frames go out there too, from the first node's bus object,
    as many as are due by the SYNC's time. Delayed frames due after the last cycle are never
    sent (counted as ``undelivered``).

    Frames carry the embedded bus's clock, not the wall clock (the loop runs faster than real
    time): the SYNC of cycle ``k`` is stamped ``start_time + k * period`` and every later frame
    of the cycle one microsecond after the one before, in send order. A log of the run then has
    the rig's timing and strictly increasing timestamps (whole microseconds, as candump writes
    them), also with ``jitter``: a delayed frame is stamped when it is sent. ``start_time``
    defaults to the wall clock when the run starts.
    """

    # The embedded bus is built here, not looked up through its entry point: it works from a
    # source tree whose installed metadata predates the plugin.
    def open_bus(node: Node) -> can.BusABC:
        if interface == EMBEDDED_INTERFACE:
            return EmbeddedBus(channel, receive_filters(node), preserve_timestamps=True)
        # No filters here: python-can filters in recv(), and recv(timeout=0) gives up at the
        # first frame that does not pass (the drain below would stop short).
        return can.Bus(channel, interface, receive_own_messages=False, preserve_timestamps=True)

    buses = [open_bus(node) for node in nodes]
    # The FCC sends on the first node's bus object: that node hears everything else, and no
    # bus object fills up with frames that nobody reads.
    fcc_bus = buses[0]
    pairs = list(zip(nodes, buses, strict=True))
    every = max(cycles // 100, 1)
    start_us = round((time.time() if start_time is None else start_time) * 1e6)
    period_us = max(round(period * 1e6), 1)
    tick = start_us - 1  # bus time of the latest frame, in microseconds
    positions = frozenset(fcc.codec.frame_id("position", j) for j in fcc.codec.agents)
    injector: FaultInjector[tuple[can.BusABC, can.Message]] | None = None
    if jitter is not None or bus_faults:
        injector = FaultInjector(bus_faults, editor=fcc.codec, jitter=jitter, jitter_ids=positions)

    def put(bus: can.BusABC, out: can.Message) -> None:
        nonlocal tick
        tick += 1
        out.timestamp = tick / 1e6
        bus.send(out)
        if log is not None:
            log(out)

    # The frames the injector gave back as they were offered: a duplicate of one of them goes
    # out as a copy, so the receivers of the first keep its timestamp (the bus does not copy).
    offered: weakref.WeakSet[can.Message] = weakref.WeakSet()

    def send(
        injector: FaultInjector[tuple[can.BusABC, can.Message]],
        frames: list[tuple[RawFrame, tuple[can.BusABC, can.Message] | None]],
    ) -> None:
        for frame, tag in frames:
            bus, like = (fcc_bus, None) if tag is None else tag
            out = message_of(frame, like)
            if out is like:
                if out in offered:
                    out = copy.copy(out)
                else:
                    offered.add(out)
            put(bus, out)

    def offer(bus: can.BusABC, out: can.Message, k: int) -> None:
        if injector is None or not injector.watches(out.arbitration_id):
            put(bus, out)
        else:
            raw = RawFrame(out.arbitration_id, bytes(out.data))
            send(injector, injector.offer(raw, (bus, out), k, k * period))

    done = 0
    try:
        for k in range(cycles):
            if stop is not None and stop.is_set():
                break
            # The SYNC is stamped on its grid whatever else happened in the cycle before.
            tick = max(start_us + k * period_us, tick + 1) - 1
            offer(fcc_bus, fcc.command(k), k)
            if injector is not None:
                send(injector, injector.due(k, k * period))
            busy = True
            while busy:
                busy = False
                for node, bus in pairs:
                    msg = bus.recv(timeout=0)
                    while msg is not None:
                        busy = True
                        for out in node.on_message(msg):
                            offer(bus, out, k)
                        msg = bus.recv(timeout=0)
            done = k + 1
            if progress is not None and (k % every == 0 or k == cycles - 1):
                progress(k + 1, cycles)
    finally:
        for bus in buses:
            bus.shutdown()
    if injector is None:
        return EmbeddedRun(done)
    counts = injector.counts
    return EmbeddedRun(done, injector.jitter_counts, counts[:-1] if jitter is not None else counts)


# --- one node per process, real time -------------------------------------------------------------


class Shutdown:
    """SIGINT/SIGTERM set an event instead of killing the process mid-write."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self._previous: dict[int, object] = {}

    def __enter__(self) -> threading.Event:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self.event

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.event.set()

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]


SPIN = 0.0  # s before each SYNC deadline that the FCC polls the clock instead of sleeping


@dataclass
class FccSchedule:
    """How well the FCC kept its schedule: SYNCs sent more than a period after their deadline."""

    sent: int = 0
    late: int = 0  # sent more than one period after the deadline (after a stall)
    worst: float = 0.0  # s, the largest lateness

    def summary(self, period: float) -> str:
        if not self.late:
            return f"every SYNC within one period of its deadline (worst {self.worst * 1e3:.2f} ms)"
        return (
            f"{self.late} SYNCs more than one period late (worst {self.worst * 1e3:.1f} ms),"
            " sent back to back to catch up"
        )


def run_fcc(
    bus: can.BusABC,
    fcc: FccNode,
    period: float,
    cycles: int,
    stop: threading.Event,
    progress: Progress | None = None,
    log: FrameLog | None = None,
    *,
    schedule: FccSchedule | None = None,
    spin: float = SPIN,
) -> int:
    """Send the SYNC of cycle ``k`` at ``start + k period`` (absolute deadlines: no drift).

    It sleeps until ``spin`` before each deadline, then polls the clock (0 by default: at
    ``SCHED_FIFO`` the kernel wakes it within tens of microseconds, and a 0.2 ms spin cost 20 % of
    a core that the gateways of a 2-core host need, ``docs/timing.md``). After a stall it sends the
    missed SYNCs back to back: every ECU steps on every cycle, so the plants stay in step with
    the scenario and no gateway has to guess what a missing SYNC did (``schedule`` counts them).
    """
    schedule = schedule if schedule is not None else FccSchedule()
    start = time.perf_counter()
    every = max(cycles // 100, 1)
    for k in range(cycles):
        if stop.is_set():
            return k
        target = start + k * period
        delay = target - time.perf_counter() - spin
        if delay > 0:
            time.sleep(delay)  # not stop.wait: its condition variable wakes later
        while time.perf_counter() < target:
            pass
        lateness = time.perf_counter() - target
        schedule.worst = max(schedule.worst, lateness)
        schedule.late += lateness > period
        _send(bus, fcc.command(k), log, fail=True)
        schedule.sent += 1
        if progress is not None and k % every == 0:
            progress(k + 1, cycles)
    return cycles


class Served(Protocol):
    """A node :func:`run_node` serves: frames in and out, and when it last heard a frame of
    interest (None: none yet)."""

    @property
    def last_activity(self) -> float | None: ...

    def on_message(self, msg: can.Message) -> list[can.Message]: ...


def run_node(
    bus: can.BusABC,
    node: Served,
    stop: threading.Event,
    idle_timeout: float | None = None,
    period: float = 0.001,
    log: FrameLog | None = None,
    nap: float = 0.0,
) -> None:
    """Answer frames until ``stop`` is set, or ``idle_timeout`` s after the node's last frame of
    interest (the SYNC and positions; other gateways' status frames do not keep it alive, and it
    may wait as long as it likes for the loop to start).

    A gateway also watches the SYNC (:class:`WatchdogTiming`): 20 periods (at least 50 ms)
    without one and it reports every agent COMM_LOST each 10 periods until the FCC is back.
    ``log`` is given every frame received and every frame sent, so the node's own log holds
    its inputs and its outputs.

    ``nap`` > 0: when no frame is queued, sleep that long and then take every frame that came
    meanwhile, instead of waking up for each frame as it arrives. On a small host that saves
    the CPU of thousands of wake-ups a second, at the cost of up to ``nap`` of delay.

    The node works off what is queued before it waits, and the watchdog and the idle timeout
    judge only when nothing is: a node the scheduler held back for longer than the timeout
    finds the SYNCs of that time in its receive buffer, and a silent FCC cannot be told from
    them before they are taken. (Judged on every frame, a gateway 50 ms behind its bus called
    the FCC lost while its SYNCs waited, and resynchronised when it took them.)
    """
    timing = WatchdogTiming.for_period(period)
    watched = node if isinstance(node, (GatewayNode, GatewayGroup)) else None
    drain = watched is not None or nap > 0  # see what is queued before waiting
    while not stop.is_set():
        msg = bus.recv(timeout=0.0 if drain else timing.poll)
        if msg is None:  # caught up with the bus
            now = time.monotonic()
            if watched is not None:
                for out in watched.on_idle(now, timing.sync_timeout, timing.status_interval):
                    _send(bus, out, log)
            last = node.last_activity
            if idle_timeout is not None and last is not None and now - last > idle_timeout:
                return
            if nap > 0:
                time.sleep(nap)
                continue
            if drain:
                msg = bus.recv(timeout=timing.poll)
            if msg is None:
                continue
        if log is not None:
            log(msg)
        for out in node.on_message(msg):
            _send(bus, out, log)


def _send(
    bus: can.BusABC, msg: can.Message, log: FrameLog | None = None, *, fail: bool = False
) -> None:
    """Send a frame (stamped with the wall clock, as a receiver's bus would stamp it) and log it.

    A full TX queue must not stop a node (the next cycle sends again): the frame is then
    dropped, and not logged, unless ``fail``.
    """
    msg.timestamp = time.time()
    msg.is_rx = False
    try:
        bus.send(msg)
    except can.CanError:
        if fail:
            raise
        return
    if log is not None:
        log(msg)
