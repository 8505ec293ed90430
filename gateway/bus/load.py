"""Load of the HIL bus: bits of classic CAN and CAN FD frames and the bus time periodic frames
take."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Final

from gateway.bus.frames import DATA_LENGTH, FD_LENGTHS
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


# CAN FD base frame (11-bit id) with bit-rate switching, ISO 11898-1:2015:
#   nominal rate: SOF 1, identifier 11, RRS 1, IDE 1, FDF 1, res 1, BRS 1           (17)
#   data rate:    ESI 1, DLC 4, data 8*n, stuff count 4, CRC 17 (n <= 16) or 21,
#                 fixed stuff bits 6 or 7 (one before the stuff count, one after every
#                 4 bits of stuff count and CRC), CRC delimiter 1
#   nominal rate: ACK slot 1, ACK delimiter 1, end of frame 7, intermission 3       (12)
# Dynamic stuff bits can occur from SOF to the end of the data (22 + 8 n bits): at most
# floor((22 + 8 n - 1) / 4) of them, 4 of which fall in the 17 arbitration bits.
_FD_ARBITRATION: Final = 1 + 11 + 1 + 1 + 1 + 1 + 1
_FD_TAIL: Final = 1 + 1 + 7 + 3


@dataclass(frozen=True, slots=True)
class FdFrameBits:
    """Bits of a CAN FD frame in its two phases (nominal and data bit rate).

    Attributes
    ----------
    nominal, nominal_worst
        Bits at the nominal (arbitration) rate, without and with worst-case stuffing.
    data, data_worst
        Bits at the data-phase rate, without and with worst-case stuffing.
    """

    nominal: int
    nominal_worst: int
    data: int
    data_worst: int

    def seconds(self, bitrate: int, data_bitrate: int) -> tuple[float, float]:
        """Bus time of the frame without and with worst-case stuffing."""
        return (
            self.nominal / bitrate + self.data / data_bitrate,
            self.nominal_worst / bitrate + self.data_worst / data_bitrate,
        )


def fd_frame_bits(data_bytes: int) -> FdFrameBits:
    """Bits a CAN FD frame with an 11-bit id and bit-rate switching occupies on the bus.

    Counted as in the comment above (ISO 11898-1:2015): 29 bits at the nominal rate, and
    ``1 + 4 + 8 n + 4 + CRC + fixed stuff bits + 1`` at the data rate (97 for 8 bytes, 161
    for 16, 230 for 24 with the 21-bit CRC). Worst-case dynamic stuffing adds 4 bits at the
    nominal rate and ``floor((21 + 8 n) / 4) - 4`` at the data rate.

    Parameters
    ----------
    data_bytes
        Data length: one of 0..8, 12, 16, 20, 24, 32, 48, 64.
    """
    if not (0 <= data_bytes <= DATA_LENGTH or data_bytes in FD_LENGTHS):
        raise ConfigError(
            f"data_bytes: expected 0..8 or one of {FD_LENGTHS[1:]} for CAN FD, got {data_bytes!r}"
        )
    crc, fixed_stuff = (17, 6) if data_bytes <= 16 else (21, 7)
    data = 1 + 4 + 8 * data_bytes + 4 + crc + fixed_stuff + 1
    dynamic = (_FD_ARBITRATION + 1 + 4 + 8 * data_bytes - 1) // 4
    in_arbitration = (_FD_ARBITRATION - 1) // 4
    nominal = _FD_ARBITRATION + _FD_TAIL
    return FdFrameBits(
        nominal=nominal,
        nominal_worst=nominal + in_arbitration,
        data=data,
        data_worst=data + dynamic - in_arbitration,
    )


@dataclass(frozen=True, slots=True)
class FrameFormat:
    """How a frame goes on the bus: its data length and whether it is a CAN FD frame."""

    length: int = DATA_LENGTH
    fd: bool = False

    def seconds(self, bitrate: int, data_bitrate: int | None) -> tuple[float, float]:
        """Bus time of the frame without and with worst-case stuffing."""
        if self.fd:
            if data_bitrate is None:
                raise ConfigError("data_bitrate: expected the data-phase bit rate of CAN FD")
            return fd_frame_bits(self.length).seconds(bitrate, data_bitrate)
        nominal, worst = frame_bits(self.length)
        return nominal / bitrate, worst / bitrate


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Load of a bus by periodic frames (11-bit ids; classic CAN, CAN FD or both).

    Attributes
    ----------
    bitrate
        Nominal (arbitration) bit rate, bit/s.
    data_bitrate
        Data-phase bit rate of the CAN FD frames, bit/s (None: no FD frame counted).
    frames_per_second
        Sum over the frames given.
    bits_per_frame, bits_per_frame_worst
        Mean bus time of a frame in nominal bit times, without stuff bits and with the worst
        case of them (111 and 135 for classic 8-byte frames).
    load, load_worst
        Fraction of the bus time used: the range from no stuffing to worst-case stuffing.
    load_worst_nominal
        The part of ``load_worst`` spent at the nominal rate (all of it on classic CAN; the
        arbitration and acknowledge phases on CAN FD): what no data bit rate can shorten.
    max_frames_per_second, max_frames_per_second_worst
        Physical ceiling at these bit rates: back-to-back frames of the mean size without and
        with worst-case stuffing.
    """

    bitrate: int
    frames_per_second: float
    bits_per_frame: float
    bits_per_frame_worst: float
    load: float
    load_worst: float
    max_frames_per_second: float
    max_frames_per_second_worst: float
    data_bitrate: int | None = None
    load_worst_nominal: float = 0.0


def _positive_bitrate(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{name}: expected a positive integer (bit/s), got {value!r}")
    return value


def bus_load(
    frames_per_second_by_id: Mapping[int, float],
    bitrate: int,
    data_bytes: int = DATA_LENGTH,
    *,
    formats: Mapping[int, FrameFormat] | None = None,
    data_bitrate: int | None = None,
) -> BusLoad:
    """Bus load of periodic frames with 11-bit ids.

    Only what is given is counted: frames sent spontaneously (``GW_Status_*`` on a state
    change), retransmissions after errors and error frames come on top.

    Parameters
    ----------
    frames_per_second_by_id
        Rate of each frame id, frames per second (e.g. ``1 / cycle_time``).
    bitrate
        Nominal bit rate, bits per second.
    data_bytes
        Data length of a classic frame whose id ``formats`` does not give (8 on this bus).
    formats
        Length and kind (classic or FD) of each frame id, as the bus definition says.
    data_bitrate
        Data-phase bit rate, needed when a frame is a CAN FD frame.

    Returns
    -------
    BusLoad
        The load range and the physical ceiling; see :func:`frame_bits` and
        :func:`fd_frame_bits` for what is counted.

    Raises
    ------
    ConfigError
        For a non-positive bit rate, a negative or non-finite rate, or an FD frame without a
        data bit rate.
    """
    _positive_bitrate("bitrate", bitrate)
    if data_bitrate is not None:
        _positive_bitrate("data_bitrate", data_bitrate)
    for frame_id, rate in frames_per_second_by_id.items():
        if not (math.isfinite(rate) and rate >= 0):
            raise ConfigError(
                f"frames_per_second_by_id[0x{frame_id:03X}]: expected a rate >= 0, got {rate!r}"
            )
    formats = formats or {}
    default = FrameFormat(data_bytes)
    time = worst = worst_nominal = 0.0
    fd_counted = False
    for frame_id, rate in frames_per_second_by_id.items():
        form = formats.get(frame_id, default)
        seconds, seconds_worst = form.seconds(bitrate, data_bitrate)
        time += rate * seconds
        worst += rate * seconds_worst
        if form.fd:
            fd_counted = True
            worst_nominal += rate * fd_frame_bits(form.length).nominal_worst / bitrate
        else:
            worst_nominal += rate * seconds_worst
    fps = float(sum(frames_per_second_by_id.values()))
    if fps > 0:
        per_frame, per_frame_worst = time / fps, worst / fps
    else:
        per_frame, per_frame_worst = default.seconds(bitrate, data_bitrate)
    return BusLoad(
        bitrate=bitrate,
        frames_per_second=fps,
        bits_per_frame=per_frame * bitrate,
        bits_per_frame_worst=per_frame_worst * bitrate,
        load=time,
        load_worst=worst,
        max_frames_per_second=1 / per_frame,
        max_frames_per_second_worst=1 / per_frame_worst,
        data_bitrate=data_bitrate if fd_counted else None,
        load_worst_nominal=worst_nominal,
    )


CLASSIC_MAX_BITRATE: Final = 1_000_000  # the highest bit rate of classic CAN (ISO 11898-1)
DEFAULT_MAX_LOAD: Final = 0.80  # worst-case load a bus plan accepts unless told otherwise


FD_DATA_BITRATE: Final = 5_000_000  # the data-phase bit rate a refusal's CAN FD figure assumes


@dataclass(frozen=True, slots=True)
class BusPlan:
    """What the loop's periodic frames take of a bus, at the system's frame period.

    Attributes
    ----------
    frame_period
        The loop's period (s): the SYNC's and the positions' cycle time.
    load
        Their load at the plan's bit rate (:func:`bus_load`).
    rates
        Frames per second of each frame id at ``frame_period``.
    formats
        Length and kind of each frame id (empty: classic 8-byte frames).
    """

    frame_period: float
    load: BusLoad
    rates: Mapping[int, float] = field(default_factory=dict)
    formats: Mapping[int, FrameFormat] = field(default_factory=dict)

    @property
    def fd(self) -> bool:
        """Whether the plan has CAN FD frames."""
        return self.load.data_bitrate is not None

    def _bus(self) -> str:
        load = self.load
        if load.data_bitrate is None:
            return f"{load.bitrate:,} bit/s"
        return f"CAN FD at {load.bitrate:,}/{load.data_bitrate:,} bit/s"

    def describe(self) -> str:
        """One line: the frame rate and the load range at the plan's bit rate."""
        load = self.load
        return (
            f"{_rate(load.frames_per_second)} frames/s at a frame period of"
            f" {self.frame_period * 1e3:g} ms: {load.load:.1%} of {self._bus()}"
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
        options = [f"a frame period of at least {period * 1e3:.3g} ms at this bit rate"]
        if self.fd:
            options.append(self._faster_data_phase(max_load))
        else:
            bitrate = math.ceil(load.bitrate * ratio - 1e-6)  # not a float's last digit
            if bitrate <= CLASSIC_MAX_BITRATE:
                options.append(f"a bit rate of at least {bitrate:,} bit/s at this frame period")
            else:
                options.append(
                    f"a bit rate of {bitrate:,} bit/s, more than classic CAN's"
                    f" {CLASSIC_MAX_BITRATE:,}: no bit rate fits at this frame period"
                )
            options.append(self._as_fd())
        return (
            f"bus plan: {_rate(load.frames_per_second)} frames/s at a frame period of"
            f" {self.frame_period * 1e3:g} ms load {self._bus()} to"
            f" {load.load_worst:.1%} with worst-case stuffing ({load.load:.1%} without), over"
            f" the limit of {max_load:.0%}. What would fit: {', or '.join(options)}"
        )

    def _faster_data_phase(self, max_load: float) -> str:
        load = self.load
        assert load.data_bitrate is not None
        nominal = load.load_worst_nominal
        data = load.load_worst - nominal
        if nominal >= max_load:
            return (
                f"no data-phase bit rate: the phases at the nominal rate alone take {nominal:.1%}"
            )
        needed = math.ceil(load.data_bitrate * data / (max_load - nominal))
        return f"a data-phase bit rate of at least {needed:,} bit/s at this frame period"

    def _as_fd(self) -> str:
        """The same frames as CAN FD frames with bit-rate switching: what they would load."""
        formats = {
            fid: FrameFormat(self.formats.get(fid, FrameFormat()).length, fd=True)
            for fid in self.rates
        }
        fd = bus_load(self.rates, self.load.bitrate, formats=formats, data_bitrate=FD_DATA_BITRATE)
        return (
            f"CAN FD (hil-fdi dbc --fd): these frames as FD frames at"
            f" {self.load.bitrate:,}/{FD_DATA_BITRATE:,} bit/s would load {fd.load_worst:.1%}"
            " worst case"
        )


def plan_bus(
    cycle_times: Mapping[int, float],
    command_id: int,
    frame_period: float,
    bitrate: int,
    *,
    formats: Mapping[int, FrameFormat] | None = None,
    data_bitrate: int | None = None,
) -> BusPlan:
    """The bus plan of the loop at ``frame_period``.

    The bus definition's cycle times (``GenMsgCycleTime``) are those of its nominal frame
    period, the SYNC's (``command_id``); every frame keeps its ratio to the SYNC (a status
    frame every 10 SYNCs), so its rate at ``frame_period`` is ``cycle_times[command_id] /
    (cycle_time * frame_period)``. ``formats`` and ``data_bitrate`` are as in
    :func:`bus_load` (classic 8-byte frames when not given).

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
    formats = dict(formats or {})
    load = bus_load(rates, bitrate, formats=formats, data_bitrate=data_bitrate)
    return BusPlan(frame_period, load, rates, formats)


def _rate(frames_per_second: float) -> str:
    """A frame rate to read: whole frames from 100/s on, three digits below (57.5)."""
    if frames_per_second >= 100:
        return f"{frames_per_second:,.0f}"
    return f"{frames_per_second:.3g}"
