"""Load of the HIL bus: bits of a classic CAN frame and the bus time periodic frames take."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from gateway.bus.frames import DATA_LENGTH
from gateway.errors import ConfigError

# Classic CAN base frame (11-bit id), bit by bit:
#   SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4, data 8*n, CRC 15      (stuffed region)
#   CRC delimiter 1, ACK slot 1, ACK delimiter 1, end of frame 7           (fixed form)
#   interframe space (intermission) 3
_STUFFED_OVERHEAD: Final = 1 + 11 + 1 + 1 + 1 + 4 + 15  # 34 bits besides the data
_FIXED_TAIL: Final = 1 + 1 + 1 + 7 + 3  # 13 bits, never stuffed


def frame_bits(data_bytes: int = DATA_LENGTH) -> tuple[int, int]:
    """Bits a classic CAN frame with an 11-bit id occupies on the bus.

    Counted: SOF, 11-bit identifier, RTR, IDE, r0, DLC, the data, the 15-bit CRC, CRC
    delimiter, ACK slot and delimiter, 7-bit end of frame and the 3-bit interframe space:
    ``47 + 8 n`` bits, 111 for 8 bytes. Stuff bits can occur only from SOF to the end of the
    CRC sequence (``34 + 8 n`` bits); the worst case is ``floor((34 + 8 n - 1) / 4)`` of
    them (Davis et al., Real-Time Systems 35, 2007), 24 for 8 bytes, so 135 bits.

    Parameters
    ----------
    data_bytes
        Data length, 0..8.

    Returns
    -------
    tuple[int, int]
        Bits without stuffing and bits in the worst case of stuffing.
    """
    if not 0 <= data_bytes <= DATA_LENGTH:
        raise ConfigError(f"data_bytes: expected 0..8 for classic CAN, got {data_bytes!r}")
    stuffed = _STUFFED_OVERHEAD + 8 * data_bytes
    nominal = stuffed + _FIXED_TAIL
    return nominal, nominal + (stuffed - 1) // 4


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Load of a classic CAN bus by periodic frames (11-bit ids, 8 data bytes).

    Attributes
    ----------
    bitrate
        Bits per second.
    frames_per_second
        Sum over the frames given.
    bits_per_frame, bits_per_frame_worst
        Bits per frame without stuff bits and with the worst case of them (111 and 135).
    load, load_worst
        Fraction of the bus time used: the range from no stuffing to worst-case stuffing.
    max_frames_per_second, max_frames_per_second_worst
        Physical ceiling at this bitrate: back-to-back frames without and with worst-case
        stuffing.
    """

    bitrate: int
    frames_per_second: float
    bits_per_frame: int
    bits_per_frame_worst: int
    load: float
    load_worst: float
    max_frames_per_second: float
    max_frames_per_second_worst: float


def bus_load(
    frames_per_second_by_id: Mapping[int, float], bitrate: int, data_bytes: int = DATA_LENGTH
) -> BusLoad:
    """Bus load of periodic classic CAN frames with 11-bit ids.

    Only what is given is counted: frames sent spontaneously (``GW_Status_*`` on a state
    change), retransmissions after errors and error frames come on top.

    Parameters
    ----------
    frames_per_second_by_id
        Rate of each frame id, frames per second (e.g. ``1 / cycle_time``).
    bitrate
        Nominal bit rate, bits per second.
    data_bytes
        Data length of every frame (8 on this bus).

    Returns
    -------
    BusLoad
        The load range and the physical ceiling; see :func:`frame_bits` for what is counted.

    Raises
    ------
    ConfigError
        For a non-positive bitrate or a negative or non-finite rate.
    """
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise ConfigError(f"bitrate: expected a positive integer (bit/s), got {bitrate!r}")
    for frame_id, rate in frames_per_second_by_id.items():
        if not (math.isfinite(rate) and rate >= 0):
            raise ConfigError(
                f"frames_per_second_by_id[0x{frame_id:03X}]: expected a rate >= 0, got {rate!r}"
            )
    nominal, worst = frame_bits(data_bytes)
    fps = float(sum(frames_per_second_by_id.values()))
    return BusLoad(
        bitrate=bitrate,
        frames_per_second=fps,
        bits_per_frame=nominal,
        bits_per_frame_worst=worst,
        load=fps * nominal / bitrate,
        load_worst=fps * worst / bitrate,
        max_frames_per_second=bitrate / nominal,
        max_frames_per_second_worst=bitrate / worst,
    )
