"""A bus watcher's timing: SYNC-to-position latency per ECU and the SYNC period, as seen by a
node that only listens (the demo's own process), with the frames' receive timestamps."""

from __future__ import annotations

import can

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import CommandFrame, PositionFrame
from gateway.errors import FrameError
from gateway.fdi.telemetry import SyncSummary, SyncTiming


class TimingWatcher:
    """Feeds every SYNC and ECU position frame on the bus to a :class:`SyncTiming`.

    Only the command and position ids are decoded; a frame that fails decoding is counted in
    ``bad`` and left out (its counter cannot be trusted). A listener of
    :func:`gateway.runtime.node.run_embedded` too (it never answers).
    """

    def __init__(self, codec: FrameCodec, period: float) -> None:
        self.codec = codec
        self.timing = SyncTiming(codec.agents, period, codec.counters.cycle.modulo)
        self.bad = 0
        self._ids = frozenset(
            [codec.frame_id("command"), *(codec.frame_id("position", j) for j in codec.agents)]
        )
        self.frame_ids: frozenset[int] | None = self._ids  # the embedded bus's receive filter

    def on_message(self, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id not in self._ids:
            return []
        try:
            frame = self.codec.decode(msg)
        except FrameError:
            self.bad += 1
            return []
        if isinstance(frame, CommandFrame):
            self.timing.on_sync(frame.cycle, msg.timestamp)
        elif isinstance(frame, PositionFrame):
            self.timing.on_position(frame.agent, frame.cycle, msg.timestamp)
        return []

    def summary(self) -> SyncSummary:
        return self.timing.summary()
