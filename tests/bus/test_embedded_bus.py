"""The zero-copy in-process bus (``gateway.bus.embedded``) as a python-can interface."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator

import can
import pytest

from gateway.bus.embedded import INTERFACE, EmbeddedBus, open_channels

_names = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"test-embedded-{next(_names)}"


@pytest.fixture
def buses(channel: str) -> Iterator[list[EmbeddedBus]]:
    opened = [EmbeddedBus(channel) for _ in range(4)]
    yield opened
    for bus in opened:
        bus.shutdown()


def _frame(frame_id: int, *data: int, extended: bool = False) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=extended)


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0)) is not None:
        out.append(msg)
    return out


def test_every_other_receiver_gets_the_same_object_in_send_order(
    buses: list[EmbeddedBus],
) -> None:
    sent = [_frame(0x100 + n, n) for n in range(5)]
    for msg in sent:
        buses[0].send(msg)
    assert _drain(buses[0]) == []  # receive_own_messages is off by default
    for bus in buses[1:]:
        got = _drain(bus)
        assert [id(m) for m in got] == [id(m) for m in sent]  # no copy, same order
    for msg in sent:
        assert msg.timestamp > 0  # stamped by the bus (preserve_timestamps off)


def test_preserve_timestamps_keeps_the_senders_stamp(channel: str) -> None:
    with EmbeddedBus(channel, preserve_timestamps=True) as tx, EmbeddedBus(channel) as rx:
        tx.send(can.Message(arbitration_id=1, timestamp=12.5))
        got = rx.recv(timeout=0)
        assert got is not None and got.timestamp == 12.5


def test_receive_own_messages(channel: str) -> None:
    with EmbeddedBus(channel, receive_own_messages=True) as own, EmbeddedBus(channel) as other:
        msg = _frame(0x10, 1)
        own.send(msg)
        assert own.recv(timeout=0) is msg
        assert other.recv(timeout=0) is msg
        other.send(_frame(0x11))
        got = own.recv(timeout=0)
        assert got is not None and got.arbitration_id == 0x11
        assert other.recv(timeout=0) is None


def test_filters_by_id_are_applied_when_sent(channel: str) -> None:
    with (
        EmbeddedBus(channel) as tx,
        EmbeddedBus(channel, can_filters=[{"can_id": 0x080, "can_mask": 0x1FFFFFFF}]) as one,
        EmbeddedBus(
            channel,
            can_filters=[
                {"can_id": 0x101, "can_mask": 0x7FF, "extended": False},
                {"can_id": 0x200, "can_mask": 0x700},  # any id 0x2xx
            ],
        ) as masked,
        EmbeddedBus(channel) as everything,
    ):
        ids = [0x080, 0x101, 0x102, 0x2AB, 0x080, 0x101]
        for i in ids:
            tx.send(_frame(i))
        tx.send(_frame(0x101, extended=True))  # extended 0x101: not the standard filter's
        assert [m.arbitration_id for m in _drain(one)] == [0x080, 0x080]
        assert [m.arbitration_id for m in _drain(masked)] == [0x101, 0x2AB, 0x101]
        assert len(_drain(everything)) == len(ids) + 1
        assert one.pending == masked.pending == 0
        # python-can's set_filters replaces them; None accepts every frame again
        one.set_filters(None)
        tx.send(_frame(0x555))
        assert [m.arbitration_id for m in _drain(one)] == [0x555]


def test_recv_waits_for_its_timeout_then_returns_none(channel: str) -> None:
    with EmbeddedBus(channel) as rx:
        start = time.monotonic()
        assert rx.recv(timeout=0.2) is None
        assert time.monotonic() - start >= 0.19


def test_recv_wakes_when_a_frame_is_sent_from_another_thread(channel: str) -> None:
    with EmbeddedBus(channel) as tx, EmbeddedBus(channel) as rx:
        msg = _frame(0x42, 7)
        sender = threading.Timer(0.1, tx.send, (msg,))
        start = time.monotonic()
        sender.start()
        try:
            got = rx.recv(timeout=5.0)
        finally:
            sender.join()
        assert got is msg
        assert time.monotonic() - start < 2.0


def test_many_threads_lose_no_frame(channel: str) -> None:
    with EmbeddedBus(channel) as rx:
        senders = [EmbeddedBus(channel) for _ in range(4)]
        try:
            threads = [
                threading.Thread(
                    target=lambda b=b, n=n: [b.send(_frame(n, k % 256)) for k in range(2000)]
                )
                for n, b in enumerate(senders)
            ]
            got: list[can.Message] = []
            for t in threads:
                t.start()
            while len(got) < 8000:
                msg = rx.recv(timeout=5.0)
                assert msg is not None, f"{len(got)} of 8000 frames"
                got.append(msg)
            for t in threads:
                t.join()
        finally:
            for b in senders:
                b.shutdown()
        for n in range(4):  # each sender's frames in its order
            assert [m.data[0] for m in got if m.arbitration_id == n] == [
                k % 256 for k in range(2000)
            ]


def test_shutdown_detaches_and_refuses(channel: str) -> None:
    tx, rx = EmbeddedBus(channel), EmbeddedBus(channel)
    tx.send(_frame(1))
    rx.shutdown()
    rx.shutdown()  # twice is fine
    tx.send(_frame(2))  # nobody listening: not an error
    with pytest.raises(can.CanOperationError):
        rx.recv(timeout=0)
    with pytest.raises(can.CanOperationError):
        rx.send(_frame(3))
    assert channel in open_channels()
    tx.shutdown()
    assert channel not in open_channels()


def test_shutdown_wakes_a_waiting_recv(channel: str) -> None:
    rx = EmbeddedBus(channel)
    errors: list[BaseException] = []

    def wait() -> None:
        try:
            rx.recv(timeout=10.0)
        except can.CanOperationError as exc:
            errors.append(exc)

    waiter = threading.Thread(target=wait)
    waiter.start()
    time.sleep(0.1)
    rx.shutdown()
    waiter.join(timeout=5.0)
    assert not waiter.is_alive()
    assert len(errors) == 1


def test_can_bus_resolves_the_interface_through_its_entry_point(channel: str) -> None:
    if INTERFACE not in can.interfaces.BACKENDS:
        pytest.fail(
            f"python-can interface {INTERFACE!r} not registered: the package's"
            " can.interface entry point is missing (reinstall: pip install -e .)"
        )
    assert INTERFACE in can.interfaces.VALID_INTERFACES
    with (
        can.Bus(interface=INTERFACE, channel=channel) as tx,
        can.Bus(interface=INTERFACE, channel=channel) as rx,
    ):
        assert isinstance(tx, EmbeddedBus)
        msg = _frame(0x7, 1, 2)
        tx.send(msg)
        assert rx.recv(timeout=1.0) is msg
