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


CLASSIC_MAX_BITRATE: Final = 1_000_000  # the highest bit rate of classic CAN (ISO 11898-1)
DEFAULT_MAX_LOAD: Final = 0.80  # worst-case load a bus plan accepts unless told otherwise


@dataclass(frozen=True, slots=True)
class BusPlan:
    """What the loop's periodic frames take of a bus, at the system's frame period.

    Attributes
    ----------
    frame_period
        The loop's period (s): the SYNC's and the positions' cycle time.
    load
        Their load at the plan's bit rate (:func:`bus_load`).
    """

    frame_period: float
    load: BusLoad

    def describe(self) -> str:
        """One line: the frame rate and the load range at the plan's bit rate."""
        load = self.load
        return (
            f"{_rate(load.frames_per_second)} frames/s at a frame period of"
            f" {self.frame_period * 1e3:g} ms: {load.load:.1%} of {load.bitrate:,} bit/s"
            f" without stuff bits, {load.load_worst:.1%} worst case (ceiling"
            f" {load.max_frames_per_second:,.0f}-{load.max_frames_per_second_worst:,.0f}"
            " frames/s; on-change status frames come on top)"
        )

    def refusal(self, max_load: float) -> str | None:
        """Why the plan does not fit under ``max_load`` (worst-case stuffing), with what would
        fit; None when it fits."""
        load = self.load
        if load.load_worst <= max_load:
            return None
        ratio = load.load_worst / max_load
        period = self.frame_period * ratio
        bitrate = math.ceil(load.bitrate * ratio)
        if bitrate <= CLASSIC_MAX_BITRATE:
            faster = f"a bit rate of at least {bitrate:,} bit/s at this frame period"
        else:
            faster = (
                f"a bit rate of {bitrate:,} bit/s, more than classic CAN's"
                f" {CLASSIC_MAX_BITRATE:,}: no bit rate fits at this frame period"
            )
        return (
            f"bus plan: {_rate(load.frames_per_second)} frames/s at a frame period of"
            f" {self.frame_period * 1e3:g} ms load {load.bitrate:,} bit/s to"
            f" {load.load_worst:.1%} with worst-case stuffing ({load.load:.1%} without), over"
            f" the limit of {max_load:.0%}. What would fit: a frame period of at least"
            f" {period * 1e3:.3g} ms at this bit rate, or {faster} (CAN FD layouts are not"
            " available in this version)"
        )


def plan_bus(
    cycle_times: Mapping[int, float], command_id: int, frame_period: float, bitrate: int
) -> BusPlan:
    """The bus plan of the loop at ``frame_period``.

    The bus definition's cycle times (``GenMsgCycleTime``) are those of its nominal frame
    period, the SYNC's (``command_id``); every frame keeps its ratio to the SYNC (a status
    frame every 10 SYNCs), so its rate at ``frame_period`` is ``cycle_times[command_id] /
    (cycle_time * frame_period)``.

    Raises
    ------
    ConfigError
        For a frame period that is not a positive number, a ``command_id`` without a cycle
        time, or what :func:`bus_load` refuses.
    """
    if not (math.isfinite(frame_period) and frame_period > 0):
        raise ConfigError(f"frame_period: expected seconds > 0, got {frame_period!r}")
    if command_id not in cycle_times:
        raise ConfigError(f"command_id: expected one of the frames given, got 0x{command_id:03X}")
    sync = cycle_times[command_id]
    rates = {fid: sync / (t * frame_period) for fid, t in cycle_times.items()}
    return BusPlan(frame_period, bus_load(rates, bitrate))


def _rate(frames_per_second: float) -> str:
    """A frame rate to read: whole frames from 100/s on, three digits below (57.5)."""
    if frames_per_second >= 100:
        return f"{frames_per_second:,.0f}"
    return f"{frames_per_second:.3g}"
