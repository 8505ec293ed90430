"""The floors ``hil-fdi bench`` measures the product against, on the same frames in the same run.

A figure in microseconds says little on its own (the machine, its load, the Python build); the
ratio of the product to the least that the same work can cost, measured side by side, says how
far the code is from that work. Two floors:

* :func:`reference_cycle`: the least a gateway cycle must do, written out by hand: check each
  frame's E2E CRC, take the signals out of the data word (their layout read from the DBC by
  cantools), form ``z_i``, step the residual filter as one preallocated product, compare with
  the thresholds and keep a k-of-n count. No alignment by cycle counter, no alive counters,
  no missing frames, no recovery, no telemetry, no recording: what the product adds is what
  it costs beyond this. Its residuals are checked against the product's
  (:attr:`CycleFloor.residual_error`), so the two did the same arithmetic on the same frames.
* :func:`decode_floor`: cantools' own decoding of the same frames (the message pre-resolved,
  as a receiver would), with the checks the product's codec makes (CRC, each signal's range),
  beside the product's :class:`gateway.bus.codec.FrameCodec`: what the hand-compiled codec
  gains over the library, measured.

Times are CPU seconds of this process (``time.process_time``), the best of ``repeats``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import cast

import can
import cantools
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.e2e import data_id_register, e2e_crc_from
from gateway.bus.frames import CommandFrame, Frame, PositionFrame
from gateway.bus.protocol import EcuStatus
from gateway.fdi.decision import Persistence
from gateway.fdi.thresholds import GatewayThresholds
from gateway.model.agents import FloatArray
from gateway.synthesis.design import FilterDesign

Batches = Sequence[Sequence[can.Message]]  # the frames of each cycle, the SYNC first


@dataclass(frozen=True, slots=True)
class Timing:
    """CPU seconds of each repeat of one piece of work over ``units`` units (cycles, frames)."""

    units: int
    seconds: tuple[float, ...]

    @property
    def best(self) -> float:
        """Microseconds per unit, the fastest repeat."""
        return min(self.seconds) / self.units * 1e6

    @property
    def median(self) -> float:
        """Microseconds per unit, the median repeat."""
        return statistics.median(self.seconds) / self.units * 1e6


def cpu_time(work: Callable[[], object], units: int, repeats: int) -> Timing:
    """``work()`` run ``repeats`` times, each timed in CPU seconds."""
    seconds = []
    for _ in range(repeats):
        t0 = time.process_time()
        work()
        seconds.append(time.process_time() - t0)
    return Timing(units, tuple(seconds))


@dataclass(frozen=True, slots=True)
class _Signal:
    start: int
    mask: int
    sign_bit: int  # 0 for an unsigned signal
    scale: float
    offset: float

    @classmethod
    def of(cls, message: cantools.database.can.Message, name: str) -> _Signal:
        s = message.get_signal_by_name(name)
        if s.byte_order != "little_endian":
            raise ValueError(f"{message.name}.{name}: the reference reads Intel signals only")
        mask = (1 << s.length) - 1
        return cls(s.start, mask, 1 << (s.length - 1) if s.is_signed else 0, s.scale, s.offset)

    def value(self, word: int) -> float:
        raw = (word >> self.start) & self.mask
        if raw & self.sign_bit:
            raw -= self.mask + 1
        return raw * self.scale + self.offset


@dataclass(frozen=True, slots=True)
class CycleFloor:
    """The reference cycle's time and its residuals' largest difference from the product's."""

    timing: Timing
    residual_error: float  # max |r_reference - r_product| over the cycles both evaluated


def reference_cycle(
    db: cantools.database.can.Database,
    codec: FrameCodec,
    design: FilterDesign,
    thresholds: GatewayThresholds,
    persistence: Persistence,
    batches: Batches,
    product_residuals: FloatArray,
    repeats: int,
) -> CycleFloor:
    """Time the least gateway cycle of ``design``'s agent on ``batches`` and check its
    residuals against ``product_residuals`` (cycles x members; NaN where the product did not
    evaluate a cycle)."""
    members = design.members
    m, n = len(members), design.n_states
    command_id = codec.frame_id("command")
    command = db.get_message_by_frame_id(command_id)
    u_signals = [_Signal.of(command, f"U{j}") for j in members]
    slot = {codec.frame_id("position", j): q for q, j in enumerate(members)}
    position = {fid: _Signal.of(db.get_message_by_frame_id(fid), "Position") for fid in slot}
    registers = {fid: data_id_register(fid) for fid in (command_id, *slot)}
    # [x, z, u] @ step = [r, x_next]
    step = np.block(
        [
            [design.C.T, design.A.T],
            [design.D_z.T, design.B_z.T],
            [np.zeros((design.B_u.shape[1], m)), design.B_u.T],
        ]
    )
    upper, lower = thresholds.upper.tolist(), thresholds.lower.tolist()
    k_of, n_of = persistence.k, persistence.n
    window = (1 << n_of) - 1
    out = np.full((len(batches), m), np.nan)

    def run() -> None:
        w = np.zeros(n + 2 * m)
        y = [0.0] * m
        u = [0.0] * m
        history = [0] * m
        alarm = [False] * m
        for k, batch in enumerate(batches):
            for msg in batch:
                fid = msg.arbitration_id
                data = msg.data
                register = registers.get(fid)
                if register is None or e2e_crc_from(register, data) != data[0]:
                    continue
                word = int.from_bytes(data, "little")
                if fid == command_id:
                    u = [s.value(word) for s in u_signals]
                else:
                    y[slot[fid]] = position[fid].value(word)
            w[n : n + m] = [y[0], *[y[0] - v for v in y[1:]]]
            w[n + m :] = u
            result = w @ step
            w[:n] = result[m:]
            r = result[:m]
            out[k] = r
            for q, v in enumerate(r.tolist()):
                history[q] = (history[q] << 1 | (v > upper[q] or v < lower[q])) & window
                count = history[q].bit_count()
                alarm[q] = count >= k_of or (count > 0 and alarm[q])

    timing = cpu_time(run, len(batches), repeats)
    both = np.isfinite(product_residuals) & np.isfinite(out)
    error = float(np.max(np.abs(out - product_residuals)[both])) if both.any() else np.nan
    return CycleFloor(timing, error)


@dataclass(frozen=True, slots=True)
class DecodeFloor:
    """Microseconds per frame: the product's codec and cantools with the same checks."""

    product: Timing
    cantools: Timing

    @property
    def ratio(self) -> float:
        """Product over cantools, best against best (below 1: the codec earns its place)."""
        return self.product.best / self.cantools.best


def _builder(codec: FrameCodec, frame_id: int) -> Callable[[Mapping[str, float]], Frame] | None:
    """What makes the codec's frame value of a command or position frame from cantools'
    signal values (the floor does the codec's whole work on the frames the bench feeds);
    None for the other kinds."""
    agents = codec.agents
    if frame_id == codec.frame_id("command"):
        names = [(j, f"U{j}") for j in agents]

        def command(v: Mapping[str, float]) -> Frame:
            commands = {j: v[name] for j, name in names}
            return CommandFrame(cycle=int(v["Cycle"]), alive=int(v["Alive"]), commands=commands)

        return command
    for j in agents:
        if frame_id == codec.frame_id("position", j):

            def position(v: Mapping[str, float], agent: int = j) -> Frame:
                return PositionFrame(
                    agent=agent,
                    cycle=int(v["Cycle"]),
                    alive=int(v["Alive"]),
                    status=EcuStatus(int(v["Status"])),
                    position=v["Position"],
                )

            return position
    return None


def decode_floor(
    db: cantools.database.can.Database,
    codec: FrameCodec,
    frames: Sequence[can.Message],
    repeats: int,
) -> DecodeFloor:
    """Time the product's :meth:`FrameCodec.decode` and cantools' decoding of ``frames``
    (messages pre-resolved by id, scaled, without value-table names) followed by the checks the
    codec makes (the E2E CRC, every signal within its [minimum, maximum]) and, for command and
    position frames, the same frame value the codec returns."""
    ids = {m.arbitration_id for m in frames}
    messages = {fid: db.get_message_by_frame_id(fid) for fid in ids}
    registers = {fid: data_id_register(fid) for fid in ids}
    limits = {
        fid: [
            (s.name, s.minimum, s.maximum)
            for s in msg.signals
            if s.name != "CRC" and s.minimum is not None and s.maximum is not None
        ]
        for fid, msg in messages.items()
    }

    builders = {fid: _builder(codec, fid) for fid in ids}

    def with_cantools() -> None:
        for frame in frames:
            fid = frame.arbitration_id
            data = frame.data
            if e2e_crc_from(registers[fid], data) != data[0]:
                raise ValueError(f"frame 0x{fid:03X}: CRC")
            # cantools reads a bytearray as it reads bytes (no copy taken here, as none is
            # taken on the codec's side); without choices every value is a number.
            values = cast(
                "Mapping[str, float]",
                messages[fid].decode(data, decode_choices=False),  # type: ignore[arg-type]
            )
            for name, low, high in limits[fid]:
                if not low <= values[name] <= high:
                    raise ValueError(f"frame 0x{fid:03X}: {name} out of range")
            build = builders[fid]
            if build is not None:
                build(values)

    def with_codec() -> None:
        decode = codec.decode
        for frame in frames:
            decode(frame)

    return DecodeFloor(
        cpu_time(with_codec, len(frames), repeats), cpu_time(with_cantools, len(frames), repeats)
    )


REGRESSION_FACTOR = 2.0  # a ratio this many times its baseline's fails ``hil-fdi bench --check``


def regressions(
    ratios: Mapping[str, float], baseline: Mapping[str, float], factor: float = REGRESSION_FACTOR
) -> list[str]:
    """The ratios (product over its floor: lower is better) more than ``factor`` times their
    baseline's, each as a line that says both; a ratio missing on either side is named too."""
    problems = [f"{name}: in the baseline, not measured" for name in baseline if name not in ratios]
    for name, ratio in ratios.items():
        base = baseline.get(name)
        if base is None:
            problems.append(f"{name}: measured ({ratio:.3g}), not in the baseline")
        elif not ratio <= factor * base:
            problems.append(
                f"{name}: ratio {ratio:.3g}, expected at most {factor:g} x the baseline's"
                f" {base:.3g}"
            )
    return problems
