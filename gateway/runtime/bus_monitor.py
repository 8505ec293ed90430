"""What ``hil-fdi monitor`` shows, from the frames on the bus alone: it only listens.

:class:`BusMonitor` takes every frame (live or from a log: its clock is the frames'
timestamps) and keeps, per gateway and agent, the verdict of the newest ``GW_Status`` frame
and when it last changed; per source (the FCC's SYNC, each ECU, each gateway) the frames seen,
the alive-counter jumps (frames missing), the position frames that answered an older SYNC
(late), the frames that failed their CRC and those malformed otherwise; the SYNC's cycle and
age; the bus load of what it saw; and the newest verdict changes as events.
:meth:`BusMonitor.snapshot` gives all of it as frozen values for a view to draw.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import can

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import BadFrameError, CommandFrame, PositionFrame, StatusFrame
from gateway.bus.load import bus_load
from gateway.bus.protocol import AgentState
from gateway.errors import FrameError

EVENTS = 12  # verdict changes kept for the view
RATE_WINDOW = 0.2  # s of bus time, at least, that a frame rate is measured over


@dataclass(frozen=True, slots=True)
class SourceHealth:
    """One source's frames: ``rate`` per second since the snapshot before."""

    name: str
    frames: int
    rate: float
    missing: int
    late: int
    crc: int
    malformed: int


@dataclass(frozen=True, slots=True)
class Verdict:
    """A gateway's newest verdict about an agent, and how long it has held (s)."""

    state: AgentState
    held: float


@dataclass(frozen=True, slots=True)
class MonitorSnapshot:
    """Everything the monitor shows at bus time ``now``."""

    now: float
    sync_cycle: int | None  # the SYNC's cycle, unwrapped (None: no SYNC yet)
    sync_age: float | None  # s since the newest SYNC
    frames_per_second: float
    load: tuple[float, float]  # of the bitrate: without stuff bits, worst case
    verdicts: dict[tuple[int, int], Verdict]  # (gateway, agent)
    sources: tuple[SourceHealth, ...]
    foreign: int  # frames of ids not ours
    events: tuple[str, ...]


class VerdictTracker:
    """The newest verdict of each gateway about each agent, from its status frames, and when
    it last changed (``NOT_MONITORED`` slots are not verdicts)."""

    def __init__(self) -> None:
        self.latest: dict[tuple[int, int], tuple[AgentState, float]] = {}

    def update(
        self, frame: StatusFrame, t: float
    ) -> list[tuple[int, AgentState | None, AgentState]]:
        """Take ``frame`` (received at ``t``); ``(agent, before, now)`` of each verdict it
        changes (``before`` None: the gateway's first about that agent)."""
        changes: list[tuple[int, AgentState | None, AgentState]] = []
        for j, state in frame.states.items():
            if state is AgentState.NOT_MONITORED:
                continue
            before = self.latest.get((frame.agent, j))
            if before is not None and before[0] is state:
                continue
            self.latest[(frame.agent, j)] = (state, t)
            changes.append((j, None if before is None else before[0], state))
        return changes


@dataclass(slots=True)
class _Count:
    frames: int = 0
    missing: int = 0
    late: int = 0
    crc: int = 0
    malformed: int = 0
    alive: int | None = None
    at_snapshot: int = 0


class BusMonitor:
    """The monitor's state over the frames of ``codec`` (see the module docstring)."""

    def __init__(self, codec: FrameCodec, period: float, bitrate: int = 1_000_000) -> None:
        self.codec = codec
        self.period = period
        self.bitrate = bitrate
        plan = bus_load(
            {fid: 1 / t for fid, t in codec.cycle_times().items()},
            bitrate,
            formats=codec.frame_formats(),
            data_bitrate=codec.data_bitrate,
        )
        self._frame_bits = (plan.bits_per_frame, plan.bits_per_frame_worst)
        self._sources: dict[int, tuple[str, _Count]] = {
            codec.frame_id("command"): ("SYNC", _Count())
        }
        for j in codec.agents:
            self._sources[codec.frame_id("position", j)] = (f"ECU {j}", _Count())
        for g in codec.agents:
            self._sources[codec.frame_id("status", g)] = (f"gateway {g}", _Count())
        self._others = frozenset(codec.frame_ids) - frozenset(self._sources)
        self.foreign = 0
        self._cycle: int | None = None
        self._sync_at: float | None = None
        self._now: float | None = None
        self._start: float | None = None
        self._total = 0
        self._snapshot_at: float | None = None
        self._total_at_snapshot = 0
        self._verdicts = VerdictTracker()
        self._events: deque[str] = deque(maxlen=EVENTS)
        self.verdict_changes = 0  # verdict changes taken so far (a view is stale when it grew)
        self._rates: tuple[dict[str, float], float] = ({}, 0.0)  # per source, and in all

    def on_message(self, msg: can.Message) -> list[can.Message]:
        t = float(msg.timestamp)
        if self._start is None:
            self._start = t
        self._now = t if self._now is None else max(self._now, t)
        self._total += 1
        source = self._sources.get(msg.arbitration_id)
        if source is None:
            if msg.arbitration_id not in self._others:
                self.foreign += 1
            return []
        _, count = source
        count.frames += 1
        try:
            frame = self.codec.decode(msg)
        except BadFrameError as exc:
            if exc.kind == "crc":
                count.crc += 1
            else:
                count.malformed += 1
            return []
        except FrameError:
            count.malformed += 1
            return []
        if not isinstance(frame, (CommandFrame, PositionFrame, StatusFrame)):
            return []
        alive = self.codec.counters.alive
        if count.alive is not None:
            count.missing += (frame.alive - count.alive - 1) % alive.modulo
        count.alive = frame.alive
        cycles = self.codec.counters.cycle
        if isinstance(frame, CommandFrame):
            self._cycle = cycles.unwrap(frame.cycle, self._cycle)
            self._sync_at = t
        elif isinstance(frame, PositionFrame):
            if self._cycle is not None and cycles.unwrap(frame.cycle, self._cycle) < self._cycle:
                count.late += 1  # it answers a SYNC older than the newest
        elif isinstance(frame, StatusFrame):
            self._status(frame, t)
        return []

    def _status(self, frame: StatusFrame, t: float) -> None:
        changes = self._verdicts.update(frame, t)
        self.verdict_changes += len(changes)
        for j, before, state in changes:
            if before is not None:
                cycle = "" if self._cycle is None else f"cycle {self._cycle:,}: "
                self._events.append(
                    f"{cycle}gateway {frame.agent}: agent {j} {before.name} -> {state.name}"
                )

    def snapshot(self) -> MonitorSnapshot:
        """The state now (the newest frame's timestamp). Rates are over the time since the
        snapshot they were last measured at (the first: since the first frame), once that is
        at least ``RATE_WINDOW`` of bus time; a snapshot sooner (a redraw for a verdict
        change) keeps the rates measured before."""
        now = self._now if self._now is not None else 0.0
        since = self._snapshot_at if self._snapshot_at is not None else self._start
        span = now - since if since is not None else 0.0
        rates, fps = self._rates
        if span >= RATE_WINDOW or not rates:
            rates = {}
            for name, count in self._sources.values():
                rates[name] = (count.frames - count.at_snapshot) / span if span > 0 else 0.0
                count.at_snapshot = count.frames
            fps = (self._total - self._total_at_snapshot) / span if span > 0 else 0.0
            self._total_at_snapshot = self._total
            self._snapshot_at = now
            self._rates = (rates, fps)
        sources = [
            SourceHealth(
                name,
                count.frames,
                rates[name],
                count.missing,
                count.late,
                count.crc,
                count.malformed,
            )
            for name, count in self._sources.values()
        ]
        # the mean frame of the bus definition's plan (111 and 135 bits on classic CAN)
        nominal, worst = self._frame_bits
        return MonitorSnapshot(
            now=now,
            sync_cycle=self._cycle,
            sync_age=None if self._sync_at is None else now - self._sync_at,
            frames_per_second=fps,
            load=(fps * nominal / self.bitrate, fps * worst / self.bitrate),
            verdicts={
                k: Verdict(s, now - at) for k, (s, at) in sorted(self._verdicts.latest.items())
            },
            sources=tuple(sources),
            foreign=self.foreign,
            events=tuple(self._events),
        )
