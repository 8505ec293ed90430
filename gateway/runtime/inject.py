"""The fault injector on a real bus (``hil-fdi inject``): bus faults applied to what it forwards.

A node on a bus cannot take another node's frame off it or hold it back: the frame is on the
wire once sent. So, like can-utils' ``cangw``, :class:`InjectRouter` sits between two buses
and forwards every frame from the ``source`` to the ``target`` through a
:class:`~gateway.sim.bus_faults.FaultInjector`: it may drop, delay, duplicate or change a
frame and add floods. With ``back``, the target's frames are forwarded to the source as they
are (a rig split in two segments, the SYNC on one side, the ECU under test on the other).
Without a target it listens on one bus and can only add frames there (copies, forged copies,
floods); the injector refuses the rules that drop or delay (``removes=False``).

Its cycle is the number of SYNCs (``FCC_Command``) it has seen, on either bus, less one (the
first SYNC is cycle 0, and so are the frames before it); its time is the seconds since it
started, from the clock it is given. The rules' windows count from there.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from gateway.runtime.node import Clock, message_of
from gateway.sim.bus_faults import FaultInjector, RawFrame, RuleCounts

NAP = 0.0002
"""s the router sleeps when no frame is queued on either bus (``back``: two buses to watch)."""


@dataclass(frozen=True, slots=True)
class RouteCounts:
    """What the router did besides the rules.

    Attributes
    ----------
    received
        Frames taken from the source bus.
    sent
        Frames put on the target (or, on a single bus, added to it).
    back
        Frames forwarded from the target back to the source unchanged.
    send_errors
        Frames the bus refused (TX queue full): not sent, the router went on.
    cycles
        SYNCs seen.
    """

    received: int
    sent: int
    back: int
    send_errors: int
    cycles: int


class InjectRouter:
    """Forwards frames from ``source`` to ``target`` through ``injector`` (see the module).

    Parameters
    ----------
    source
        The bus it listens on.
    target
        The bus it forwards to; ``None``: a single bus (``injector.removes`` must be False),
        the added frames go onto ``source``.
    injector
        The rules, tagged with the message each frame came in as.
    sync_id
        Id of the SYNC, which counts the cycles.
    back
        Also forward the target's frames to the source, unchanged.
    """

    def __init__(
        self,
        source: can.BusABC,
        target: can.BusABC | None,
        injector: FaultInjector[can.Message],
        sync_id: int,
        *,
        back: bool = False,
    ) -> None:
        if (target is None) == injector.removes:
            raise ValueError(
                "InjectRouter: expected a target bus exactly when the injector may remove frames"
            )
        if back and target is None:
            raise ValueError("InjectRouter: back needs a target bus")
        self.source = source
        self.target = target
        self.injector = injector
        self.sync_id = sync_id
        self.back = back
        self._out = source if target is None else target
        self._syncs = 0
        self._received = self._sent = self._back = self._errors = 0

    @property
    def cycle(self) -> int:
        return max(self._syncs - 1, 0)

    def _send(self, bus: can.BusABC, msg: can.Message) -> bool:
        try:
            bus.send(msg)
        except can.CanError:
            self._errors += 1
            return False
        return True

    def _emit(self, frames: list[tuple[RawFrame, can.Message | None]]) -> None:
        for frame, like in frames:
            self._sent += self._send(self._out, message_of(frame, like))

    def on_message(self, msg: can.Message, t: float) -> None:
        """A frame from the source at ``t`` s: what the rules make of it goes to the target."""
        self._received += 1
        if msg.arbitration_id == self.sync_id and not msg.is_extended_id:
            self._syncs += 1
        if not self.injector.watches(msg.arbitration_id) or msg.is_extended_id:
            if self.target is not None:
                self._sent += self._send(self.target, msg)
            return
        frame = RawFrame(msg.arbitration_id, bytes(msg.data))
        self._emit(self.injector.offer(frame, msg, self.cycle, t))
        self._emit(self.injector.due(self.cycle, t))

    def on_back(self, msg: can.Message) -> None:
        """A frame from the target: to the source as it is."""
        if msg.arbitration_id == self.sync_id and not msg.is_extended_id:
            self._syncs += 1
        self._back += self._send(self.source, msg)

    def step(self, t: float) -> int:
        """Handle every frame queued now (at ``t`` s) and whatever falls due; the frames taken."""
        taken = 0
        msg = self.source.recv(timeout=0)
        while msg is not None:
            taken += 1
            self.on_message(msg, t)
            msg = self.source.recv(timeout=0)
        if self.back and self.target is not None:
            msg = self.target.recv(timeout=0)
            while msg is not None:
                taken += 1
                self.on_back(msg)
                msg = self.target.recv(timeout=0)
        self._emit(self.injector.due(self.cycle, t))
        return taken

    def run(
        self,
        stop: threading.Event,
        *,
        clock: Clock = time.monotonic,
        duration: float | None = None,
        poll: float = 0.05,
        progress: Callable[[float], None] | None = None,
    ) -> None:
        """Route until ``stop`` is set or ``duration`` s have passed (on ``clock``).

        Without ``back`` it waits on the source for the next frame, or until the next held or
        flood frame is due; with ``back`` it naps :data:`NAP` when both buses are quiet.
        """
        start = clock()
        last_progress = 0.0
        while not stop.is_set():
            t = clock() - start
            if duration is not None and t >= duration:
                break
            if self.step(t):
                continue
            wait = poll
            due = self.injector.next_due()
            if due is not None:
                wait = min(wait, max(due - t, 0.0))
            if duration is not None:
                wait = min(wait, max(duration - t, 0.0))
            if self.back:
                time.sleep(min(wait, NAP))
            elif wait > 0:
                msg = self.source.recv(timeout=wait)
                if msg is not None:
                    self.on_message(msg, clock() - start)
            if progress is not None and t - last_progress >= 1.0:
                last_progress = t
                progress(t)
        self.step(clock() - start)

    @property
    def counts(self) -> RouteCounts:
        return RouteCounts(self._received, self._sent, self._back, self._errors, self._syncs)

    @property
    def rule_counts(self) -> tuple[RuleCounts, ...]:
        return self.injector.counts


__all__ = ["NAP", "InjectRouter", "RouteCounts"]
