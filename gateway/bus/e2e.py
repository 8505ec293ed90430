"""E2E protection of the HIL bus frames: the CRC-8 SAE J1850 in byte 0.

CRC: CRC-8 SAE J1850 (polynomial 0x1D, start 0xFF, final XOR 0xFF) over the Data ID (the
11-bit frame id as 2 bytes, little-endian) followed by data bytes 1..7; the CRC is byte 0.
This follows AUTOSAR E2E Profile 1 (Data ID mode "both bytes"); the alive counter is the E2E
counter. Its check on the receive side belongs to the receiver's state, not to the stateless
codec: :class:`SequenceReceiver` is that check for the SYNC (the gateways and the simulated
ECUs take a command only when its cycle and alive counter agree with the ones before it).

The codec (:class:`gateway.bus.codec.FrameCodec`) runs the Data ID through the register once
per frame id when it compiles the DBC (:func:`data_id_register`) and finishes the CRC per frame
from there (:func:`e2e_crc_from`): 7 table lookups per frame.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum
from typing import Final

from gateway.bus.protocol import Counters
from gateway.errors import ConfigError

_CRC8_POLY: Final = 0x1D
_CRC8_INIT: Final = 0xFF
_CRC8_XOROUT: Final = 0xFF


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


_CRC8_TABLE: Final = _crc8_table(_CRC8_POLY)


def _crc8_update(register: int, data: Iterable[int]) -> int:
    """Run the CRC-8 register (polynomial 0x1D, MSB first, no reflection) over ``data``."""
    table = _CRC8_TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850 of ``data``.

    Polynomial 0x1D, initial value 0xFF, no reflection, final XOR 0xFF (the CRC-8 of the
    AUTOSAR CRC library, ``Crc_CalculateCRC8``). Check value: ``crc8_j1850(b"123456789")``
    is 0x4B.

    Parameters
    ----------
    data
        The bytes to protect.

    Returns
    -------
    int
        The CRC, 0..255.
    """
    return _crc8_update(_CRC8_INIT, data) ^ _CRC8_XOROUT


def data_id_register(frame_id: int) -> int:
    """CRC register after the Data ID of a frame: where :func:`e2e_crc_from` starts.

    Parameters
    ----------
    frame_id
        The 11-bit frame id, used as the 16-bit Data ID (little-endian).

    Returns
    -------
    int
        The register (not yet XORed), 0..255.
    """
    return _crc8_update(_CRC8_INIT, frame_id.to_bytes(2, "little"))


def e2e_crc_from(register: int, data: bytes | bytearray) -> int:
    """E2E CRC of a frame, from the register after its Data ID (:func:`data_id_register`).

    Parameters
    ----------
    register
        ``data_id_register(frame_id)`` of the frame.
    data
        The 8 data bytes; byte 0 (the CRC itself) is not covered.

    Returns
    -------
    int
        The value byte 0 must hold.
    """
    # The per-frame path (every encode and decode): the loop of _crc8_update inlined, so that
    # it stays one call per frame.
    table = _CRC8_TABLE
    for byte in data[1:]:
        register = table[register ^ byte]
    return register ^ _CRC8_XOROUT


def e2e_crc(frame_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of a frame: CRC-8 SAE J1850 over the Data ID then data bytes 1..7.

    Parameters
    ----------
    frame_id
        The 11-bit frame id, used as the 16-bit Data ID (little-endian).
    data
        The 8 data bytes; byte 0 (the CRC itself) is not covered.

    Returns
    -------
    int
        The value byte 0 must hold.
    """
    return e2e_crc_from(data_id_register(frame_id), data)


# --- the receiver's sequence check of the SYNC ------------------------------------------------


class E2EStatus(Enum):
    """What the sequence check says of one frame (after its CRC passed).

    After AUTOSAR's E2E profile 1 check status; ``BEHIND`` is ours: a frame up to the window
    behind the newest accepted one, which a loaded receive path can deliver out of order.
    """

    OK = "ok"  # the next frame
    OK_SOME_LOST = "ok, some lost"  # within the window ahead, the alive counter agreeing
    REPEATED = "repeated"  # the same cycle again
    BEHIND = "behind"  # older than the newest accepted frame, within the window
    WRONG_SEQUENCE = "wrong sequence"  # refused: outside the window, or the counters disagree
    RESYNC = "resync"  # refused frames ran in sequence: the receiver follows them now


class E2EState(Enum):
    """State of the receiver (AUTOSAR E2E state machine)."""

    NODATA = "no data"  # nothing accepted yet
    INIT = "init"  # the first frame accepted, none checked against it yet
    VALID = "valid"  # the latest frame was in sequence
    INVALID = "invalid"  # the latest frame was refused


@dataclass(frozen=True, slots=True)
class SequenceWindow:
    """How far a cyclic sender's frames may stray from the sequence and still be accepted.

    Attributes
    ----------
    max_delta
        Cycles a frame may be ahead of the newest accepted one (the frames between were lost)
        or behind it (overtaken). Its alive counter must then have advanced by at least 1 and
        at most that many cycles. At most ``alive modulo - 1``: beyond that the alive counter
        cannot tell a forged frame from a gap.
    resync_frames
        Refused frames in sequence with each other (cycle and alive counter both +1) after
        which the receiver follows them: the sender restarted, or the receiver missed more
        than ``max_delta`` cycles. One refused frame never moves the receiver.
    """

    max_delta: int = 15
    resync_frames: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.max_delta, int) and self.max_delta >= 1):
            raise ConfigError(f"max_delta: expected an integer >= 1, got {self.max_delta!r}")
        if not (isinstance(self.resync_frames, int) and self.resync_frames >= 2):
            raise ConfigError(
                f"resync_frames: expected an integer >= 2, got {self.resync_frames!r}"
            )


class SequenceReceiver:
    """The receive side's sequence check of one cyclic sender whose frames carry the cycle
    counter and the alive counter (the SYNC: ``FCC_Command``).

    A frame is accepted when it is the next one, or up to ``max_delta`` cycles ahead with an
    alive counter that advanced by at least 1 and at most that many cycles. Anything else
    ahead, far behind, or with counters that disagree is refused (``WRONG_SEQUENCE``) and does
    not move the receiver: one CRC-valid frame with a wild cycle counter (an 8-bit CRC passes
    one random frame in 256) must not move the loop. When ``resync_frames`` refused frames
    in a row run in sequence with each other, the receiver follows them (``RESYNC``): a real
    restart or a long gap costs ``resync_frames - 1`` frames.

    The caller unwraps the cycle counter (it may know more, e.g. the receive clock); refused
    frames are compared with each other by their counters on the bus.
    """

    def __init__(self, counters: Counters, window: SequenceWindow | None = None) -> None:
        self.window = window or SequenceWindow()
        if self.window.max_delta >= counters.alive.modulo:
            raise ConfigError(
                f"max_delta: expected at most {counters.alive.modulo - 1} (the alive counter"
                f" has {counters.alive.modulo} values), got {self.window.max_delta}"
            )
        self.counters = counters
        self.state = E2EState.NODATA
        self.cycle: int | None = None  # of the newest accepted frame (unwrapped)
        self.alive: int | None = None
        self.refused = 0  # WRONG_SEQUENCE frames
        self.resyncs = 0
        self._candidate: tuple[int, int] | None = None  # the latest refused (cycle, alive)
        self._run = 0  # refused frames in sequence, ending with the candidate

    def check(self, cycle: int, alive: int) -> E2EStatus:
        """Check the frame of unwrapped ``cycle`` with ``alive``; accept it or refuse it."""
        if self.cycle is None or self.alive is None:
            self._accept(cycle, alive, E2EState.INIT)
            return E2EStatus.OK
        delta = cycle - self.cycle
        max_delta = self.window.max_delta
        if delta == 0:
            return E2EStatus.REPEATED
        if -max_delta <= delta < 0:
            return E2EStatus.BEHIND
        if delta <= max_delta and 1 <= self.counters.alive.wrap(alive - self.alive) <= delta:
            self._accept(cycle, alive, E2EState.VALID)
            return E2EStatus.OK if delta == 1 else E2EStatus.OK_SOME_LOST
        return self._refuse(cycle, alive)

    def renumber(self, cycle: int) -> None:
        """The newest accepted frame is numbered ``cycle`` from now on (same counter on the
        bus: the caller moved it by whole wraps)."""
        assert self.cycle is not None
        if self.counters.cycle.wrap(cycle - self.cycle) != 0:
            raise ValueError(
                f"renumber: expected a cycle whole wraps from {self.cycle}, got {cycle}"
            )
        self.cycle = cycle

    def _accept(self, cycle: int, alive: int, state: E2EState) -> None:
        self.cycle, self.alive, self.state = cycle, alive, state
        self._candidate, self._run = None, 0

    def _refuse(self, cycle: int, alive: int) -> E2EStatus:
        previous = self._candidate
        if (
            previous is not None
            and self.counters.cycle.wrap(cycle - previous[0]) == 1
            and self.counters.alive.wrap(alive - previous[1]) == 1
        ):
            self._run += 1
            cycle = previous[0] + 1  # in the refused run's own numbering
        else:
            self._run = 1
        if self._run >= self.window.resync_frames:
            self._accept(cycle, alive, E2EState.VALID)
            self.resyncs += 1
            return E2EStatus.RESYNC
        self._candidate = (cycle, alive)
        self.refused += 1
        self.state = E2EState.INVALID
        return E2EStatus.WRONG_SEQUENCE
