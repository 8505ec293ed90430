"""Replay of recorded bus logs: the live gateways' code, fed from a file.

:func:`replay` gives every frame of a log, in file order, to each :class:`GatewayNode` (built
by :func:`gateway.runtime.rig.make_gateway_node`, exactly as live) and collects what the nodes send:
those status and residual frames are the replayed verdicts. A node's decisions depend only on
the order of the frames it receives and on their cycle counters, so a gateway that sees the
frames of a live run in the order it saw them live decides the same, cycle for cycle.

The one clock in a gateway is its SYNC watchdog (:meth:`GatewayNode.on_idle`). In replay its
clock is the log's timestamps (:class:`LogClock`): before each frame the watchdog runs at that
frame's timestamp, and across a silence in the log it runs every
:attr:`WatchdogTiming.poll` seconds, as the live receive loop does when ``recv`` times out.
The gateways' own status frames from the live run are in the log as well: they are inputs
that the nodes ignore, like any other gateway's.

:func:`play_to_bus` sends a log's frames onto a bus at their recorded timing instead
(``canplayer``), to drive a gateway under test. :class:`Pacer` keeps the recorded spacing for
both (``--realtime``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import can

from gateway.bus.codec import FrameCodec
from gateway.runtime.node import (
    FrameLog,
    GatewayGroup,
    GatewayNode,
    StatusObserver,
    WatchdogTiming,
)

MAX_IDLE_TICKS = 2400
"""Watchdog runs simulated across one silence of the log, at most (60 s at the 25 ms poll of a
1 ms frame period): a timestamp that jumps by hours must not make millions of status frames."""

MAX_GAP = 60.0
"""Pacing skips silences longer than this many seconds (python-can's player does the same)."""


class LogClock:
    """The time of the frame (or silence) being replayed: what a replayed node reads."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Pacer:
    """Waits so that frames go out at their recorded spacing (absolute schedule, no drift).

    Timestamps that go backwards do not wait; silences longer than :data:`MAX_GAP` are
    skipped.
    """

    def __init__(self, stop: threading.Event | None = None) -> None:
        self._stop = stop or threading.Event()
        self._origin: float | None = None  # wall time at which the log's time 0 plays
        self._latest = 0.0

    def wait(self, timestamp: float) -> None:
        if self._origin is None:
            self._origin = time.perf_counter() - timestamp
            self._latest = timestamp
            return
        if timestamp - self._latest > MAX_GAP:
            self._origin -= timestamp - self._latest
        self._latest = max(self._latest, timestamp)
        delay = self._origin + self._latest - time.perf_counter()
        if delay > 0:
            self._stop.wait(delay)


@dataclass
class ReplayOutcome:
    """What a replay produced.

    Attributes
    ----------
    observer
        The replayed status frames, decoded as any node on the bus would.
    frames
        Frames of the log fed to the gateways.
    outputs
        Frames the gateways sent (status and residual).
    cycles
        Cycles processed by the gateway that processed the most.
    elapsed
        Wall time of the replay, in seconds.
    """

    observer: StatusObserver
    frames: int
    outputs: int
    cycles: int
    elapsed: float


def replay(
    frames: Iterable[can.Message],
    gateways: Mapping[int, GatewayNode],
    codec: FrameCodec,
    *,
    period: float,
    out: FrameLog | None = None,
    pacer: Pacer | None = None,
    stop: threading.Event | None = None,
) -> ReplayOutcome:
    """Feed every frame of a log, in file order, to every gateway; collect what they send.

    Parameters
    ----------
    frames
        The log (:func:`gateway.logs.buslog.read_log`).
    gateways
        The nodes to run, sharing ``codec``: as a :class:`GatewayGroup` hosts them live, each
        frame is decoded once and given to every node in turn. Their clock is set to the
        log's (:class:`LogClock`). One at least (none: ValueError).
    codec
        The gateways' codec; it also decodes the replayed status frames for the summary.
    period
        Frame period of the system: the watchdog's timing (:class:`WatchdogTiming`).
    out
        Given every frame a gateway sends, stamped with the log time it was sent at.
    pacer
        Keeps the recorded spacing (``--realtime``); ``None`` replays as fast as it can.
    stop
        Set (SIGINT/SIGTERM) to end the replay after the current frame.
    """
    clock = LogClock()
    for node in gateways.values():
        node.clock = clock
    timing = WatchdogTiming.for_period(period)
    observer = StatusObserver(codec)
    nodes = list(gateways.values())
    if any(node.codec is not codec for node in nodes):
        raise ValueError("replay: expected gateways sharing the codec given, got another codec")
    group = GatewayGroup(nodes)  # none: ValueError
    started = time.perf_counter()
    fed = sent = 0

    def emit(messages: list[can.Message]) -> None:
        nonlocal sent
        for msg in messages:
            msg.timestamp = clock.now
            msg.is_rx = False
            observer.on_message(msg)
            if out is not None:
                out(msg)
            sent += 1

    def watchdog(now: float) -> None:
        clock.now = now
        emit(group.on_idle(now, timing.sync_timeout, timing.status_interval))

    last: float | None = None
    for msg in frames:
        if stop is not None and stop.is_set():
            break
        t = float(msg.timestamp)
        if pacer is not None:
            pacer.wait(t)
        if last is not None:
            # A silence in the log: live, recv would time out every `poll` s and the
            # watchdog run each time.
            ticks = min(int((t - last) / timing.poll), MAX_IDLE_TICKS)
            for n in range(1, ticks + 1):
                tick = last + n * timing.poll
                if tick >= t:
                    break
                watchdog(tick)
        last = t
        watchdog(t)
        emit(group.on_message(msg))
        fed += 1
    cycles = max(node.reports for node in nodes)
    return ReplayOutcome(observer, fed, sent, cycles, time.perf_counter() - started)


def play_to_bus(
    frames: Iterable[can.Message],
    bus: can.BusABC,
    *,
    ids: frozenset[int] | None = None,
    pacer: Pacer | None = None,
    stop: threading.Event | None = None,
) -> tuple[int, int]:
    """Send a log's frames onto ``bus`` at their recorded timing, as ``canplayer`` does.

    ``ids`` selects the 11-bit frames to send (``None``: every frame; error frames never).
    Each frame is sent as a new message without the log's channel, so it goes out on ``bus``
    whatever interface it was recorded on. Returns (frames sent, frames the bus refused).
    """
    pacer = pacer or Pacer(stop)
    sent = refused = 0
    for msg in frames:
        if stop is not None and stop.is_set():
            break
        if msg.is_error_frame:
            continue
        if ids is not None and (msg.is_extended_id or msg.arbitration_id not in ids):
            continue
        pacer.wait(float(msg.timestamp))
        frame = can.Message(
            timestamp=msg.timestamp,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_fd=msg.is_fd,
            bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator,
            dlc=msg.dlc,
            data=msg.data,
        )
        try:
            bus.send(frame)
        except can.CanError:
            refused += 1  # a full TX queue: counted, the player carries on
            continue
        sent += 1
    return sent, refused


def gateway_inputs(codec: FrameCodec) -> frozenset[int]:
    """Ids a gateway under test needs from the log: the FCC's and the ECUs' frames."""
    return frozenset(
        [codec.frame_id("command"), *(codec.frame_id("position", j) for j in codec.agents)]
    )


__all__ = [
    "LogClock",
    "Pacer",
    "ReplayOutcome",
    "gateway_inputs",
    "play_to_bus",
    "replay",
]
