"""An in-process python-can bus that hands every frame to its receivers without copying it.

python-can's ``virtual`` bus deep-copies each frame for every other bus object on its channel
(with the embedded rig's seven bus objects, ~40 µs a frame against ~7 µs with one receiver).
:class:`EmbeddedBus` appends the sent :class:`can.Message` object itself to each receiver's
queue, and only to the receivers whose ``can_filters`` accept its id: a filtered receiver
costs nothing for the frames it does not want.

It is a python-can interface plugin (entry point ``can.interface`` in ``pyproject.toml``), so
``can.Bus(interface="hil-embedded", channel="rig")`` and ``--interface hil-embedded`` name it
once the package is installed.

.. warning::
    Every receiver gets the **same** message object as the sender and the other receivers.
    A :class:`can.Message` is mutable: a receiver must not change a frame it received, and a
    sender must not change a frame after sending it (send a new one, or a copy). The bus sets
    nothing on the message but its ``timestamp`` (unless ``preserve_timestamps``); unlike
    ``virtual`` it leaves ``channel`` and ``is_rx`` as the sender set them.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, ClassVar

import can
from can.typechecking import AutoDetectedConfig, CanFilters

INTERFACE = "hil-embedded"  # the python-can interface name (pyproject's entry point)

_STANDARD_MASK = 0x7FF
_EXTENDED_MASK = 0x1FFFFFFF


class _Channel:
    """The bus objects attached to one channel. ``receivers`` is replaced, never changed in
    place, so a sender iterates it without a lock while others attach or detach."""

    __slots__ = ("receivers",)

    def __init__(self) -> None:
        self.receivers: tuple[EmbeddedBus, ...] = ()


class EmbeddedBus(can.BusABC):
    """An in-process CAN bus: every bus object on a ``channel`` hears every other one.

    Parameters
    ----------
    channel
        Any hashable name; bus objects with the same channel in one process share the bus.
    can_filters
        python-can receive filters (``can_id``, ``can_mask``, optional ``extended``), applied
        when a frame is sent: a frame that no filter accepts is never queued here. Filters that
        match whole ids are looked up in a set; others are checked as python-can does.
    receive_own_messages
        Also queue the frames this bus object sends (python-can's meaning).
    preserve_timestamps
        Keep the timestamp the sender set on the message; otherwise the bus stamps it with
        ``time.time()`` when it is sent (on the one message object every receiver gets).

    Frames are delivered in send order; a receive queue has no limit. ``send`` never blocks.
    Sending and receiving from several threads is safe: a ``recv(timeout)`` waits on a
    condition variable that a send to this bus object notifies.
    """

    _channels: ClassVar[dict[Any, _Channel]] = {}
    _channels_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(
        self,
        channel: Any = "hil-fdi",
        can_filters: CanFilters | None = None,
        receive_own_messages: bool = False,
        preserve_timestamps: bool = False,
        **kwargs: Any,
    ) -> None:
        self._queue: deque[can.Message] = deque()
        self._ready = threading.Condition(threading.Lock())
        self._waiting = 0
        self._open = False
        self._ids: frozenset[tuple[int, bool | None]] = frozenset()
        self._masked: list[dict[str, Any]] = []
        self._accept_all = True
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_id = channel
        self.channel_info = f"embedded bus channel {channel!r} (zero-copy)"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        with self._channels_lock:
            self._channel = self._channels.setdefault(channel, _Channel())
            self._channel.receivers = (*self._channel.receivers, self)
            self._open = True

    # --- filters ---------------------------------------------------------------------------

    def _apply_filters(self, filters: CanFilters | None) -> None:
        """Compile the filters: whole-id filters into a set, the others kept for the mask test.

        A filter matches a whole id when its mask covers every bit of the id's format: all 29
        bits, or the 11 standard bits for a filter with ``extended: False``.
        """
        ids: set[tuple[int, bool | None]] = set()
        masked: list[dict[str, Any]] = []
        for f in filters or ():
            can_id, mask = int(f["can_id"]), int(f["can_mask"])
            extended = f.get("extended")
            if mask & _EXTENDED_MASK == _EXTENDED_MASK:
                ids.add((can_id & _EXTENDED_MASK, None if extended is None else bool(extended)))
            elif extended is False and mask & _STANDARD_MASK == _STANDARD_MASK:
                if can_id & mask <= _STANDARD_MASK:  # else no standard id can match
                    ids.add((can_id & _STANDARD_MASK, False))
            else:
                masked.append(dict(f))
        self._ids = frozenset(ids)
        self._masked = masked
        self._accept_all = not filters

    def _accepts(self, msg: can.Message) -> bool:
        if self._accept_all:
            return True
        arbitration_id = msg.arbitration_id
        if (arbitration_id, None) in self._ids or (
            arbitration_id,
            msg.is_extended_id,
        ) in self._ids:
            return True
        for f in self._masked:
            if "extended" in f and f["extended"] != msg.is_extended_id:
                continue
            if (f["can_id"] ^ arbitration_id) & f["can_mask"] == 0:
                return True
        return False

    # --- sending and receiving -------------------------------------------------------------

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: the bus is shut down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue ``msg`` itself (no copy) on every other bus object of the channel whose
        filters accept it (and on this one with ``receive_own_messages``)."""
        self._check_open()
        if not self.preserve_timestamps:
            msg.timestamp = time.time()
        for receiver in self._channel.receivers:
            if receiver is self and not self.receive_own_messages:
                continue
            if receiver._accept_all or receiver._accepts(msg):
                receiver._queue.append(msg)
                if receiver._waiting:
                    with receiver._ready:
                        receiver._ready.notify()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        try:
            return self._queue.popleft(), True
        except IndexError:
            pass
        if timeout is not None and timeout <= 0:
            return None, True
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._ready:
            self._waiting += 1
            try:
                while not self._queue:
                    if not self._open:
                        raise can.CanOperationError(f"{self.channel_info}: the bus is shut down")
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        return None, True
                    self._ready.wait(left)
            finally:
                self._waiting -= 1
        return self._queue.popleft(), True

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or None after ``timeout`` s (0: do not wait; None: wait for one).

        The filters were applied when the frame was sent, so this is the queue's next frame.
        """
        msg, _ = self._recv_internal(timeout)
        return msg

    @property
    def pending(self) -> int:
        """Frames queued on this bus object and not received yet."""
        return len(self._queue)

    def shutdown(self) -> None:
        """Detach from the channel (later frames are not queued here), drop the queued frames
        and wake any ``recv`` waiting. Safe to call more than once."""
        super().shutdown()
        with self._channels_lock:
            if not self._open:
                return
            self._open = False
            rest = tuple(r for r in self._channel.receivers if r is not self)
            self._channel.receivers = rest
            if not rest and self._channels.get(self.channel_id) is self._channel:
                del self._channels[self.channel_id]
        self._queue.clear()
        with self._ready:
            self._ready.notify_all()

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        """The channels in use in this process."""
        with EmbeddedBus._channels_lock:
            channels = list(EmbeddedBus._channels)
        return [{"interface": INTERFACE, "channel": c} for c in channels]


def open_channels() -> list[Any]:
    """The channels with a bus object attached (a test's leak check)."""
    with EmbeddedBus._channels_lock:
        return list(EmbeddedBus._channels)


__all__ = ["INTERFACE", "EmbeddedBus", "open_channels"]
