"""E2E protection of the HIL bus frames: the CRC-8 SAE J1850 in byte 0.

CRC: CRC-8 SAE J1850 (polynomial 0x1D, start 0xFF, final XOR 0xFF) over the Data ID (the
11-bit frame id as 2 bytes, little-endian) followed by data bytes 1..7; the CRC is byte 0.
This follows AUTOSAR E2E Profile 1 (Data ID mode "both bytes"); the alive counter is the E2E
counter. Its check on the receive side (a jump of more than the allowed gap) belongs to the
receiver's state, not to the stateless codec.

The codec (:class:`gateway.bus.codec.FrameCodec`) runs the Data ID through the register once
per frame id when it compiles the DBC (:func:`data_id_register`) and finishes the CRC per frame
from there (:func:`e2e_crc_from`): 7 table lookups per frame.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final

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
