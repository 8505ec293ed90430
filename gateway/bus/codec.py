"""The HIL bus codec: its DBC (``dbc/hil_fdi.dbc`` or made by ``hil-fdi dbc``) compiled once.

The DBC is loaded once with ``strict=True``; every message and signal a node needs is resolved
at construction and compiled into a bit layout (start bit, width, sign, scale, raw range).
The per-frame path is then a dict lookup, integer shifts and masks, and a 9-byte table CRC:
no cantools call and no string lookup per frame. Measured on the development machine
(CPython 3.11, best of 5 x 100 000 calls): encode 2.5 us (position) to 4.8 us (status),
decode 2.2 us (position) to 4.8 us (status), ``can.Message`` construction (0.5 us) included.

Rules at the two ends
---------------------
Encoding (the sender):

- Counters (``Alive``, ``Cycle``) wrap: they are sent modulo their range.
- Physical values (commands, positions, residuals) outside the signal's [min, max] are clamped
  to it. Where that changes the value by more than the quantisation bound (half an LSB), the
  signal's name is returned in :attr:`Encoded.clamped`. An ECU
  whose position saturates keeps sending; it is told, and decides what its status says.
  ``NaN`` has no clamped value and raises :class:`BadFrameError` (``kind="range"``).
- Enumerated values (``Status``, ``State_Aq``) must be defined in the DBC value table, and a
  given ``FaultMask`` must agree with the states; otherwise :class:`BadFrameError` is raised
  (these are the sender's own bugs, not measurements).

Decoding (the receiver) returns ``None`` for traffic this codec does not handle and raises
:class:`BadFrameError` (a :class:`gateway.errors.FrameError`) with ``kind``:

- ``"format"``: an error frame, a remote frame on one of our ids, a CAN FD frame on a classic
  id or a classic frame on an FD id, or a status frame whose ``FaultMask`` contradicts its
  states;
- ``"length"``: a data length other than the frame's (8 for a classic frame);
- ``"crc"``: the E2E CRC does not match;
- ``"range"``: a raw value outside the signal's [min, max] or not in its value table (the most
  negative raw value of every signed signal is outside its range and so marks invalid data).

The receive loop catches these, counts them and carries on: one malformed frame must not stop
a gateway.

The E2E CRC is :mod:`gateway.bus.e2e`, the frame values are :mod:`gateway.bus.frames` and the
bus load is :mod:`gateway.bus.load`. This module stays over 500 lines because :class:`FrameCodec`
is one unit: its compile step lays out each frame's fields in the order in which its encoders
and decoders index them, so both sides of that layout are kept in one class.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from importlib import resources
from pathlib import Path
from typing import Final

import can
import cantools

from gateway.bus.e2e import data_id_register, e2e_crc_from
from gateway.bus.frames import (
    DATA_LENGTH,
    FD_LENGTHS,
    FRAME_KINDS,
    BadFrameError,
    CommandFrame,
    ConsensusFrame,
    Encoded,
    Frame,
    FrameKind,
    PositionFrame,
    ResidualFrame,
    StatusFrame,
)
from gateway.bus.load import FrameFormat
from gateway.bus.protocol import AgentState, Counter, Counters, EcuStatus
from gateway.errors import ConfigError

DBC_NAME: Final = "hil_fdi.dbc"
FD_BITRATE_ATTRIBUTE: Final = "BaudrateCANFD"  # the data-phase bit rate, as Vector's tools name it
CONSENSUS: Final = "FDI_Consensus"  # the arbiter's frame (optional in a bus definition)

_ECU_STATUS: Final = {s.value: s for s in EcuStatus}
_AGENT_STATE: Final = {s.value: s for s in AgentState}


# --- Compiled layout ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Field:
    """One signal compiled to integer arithmetic on the 64-bit little-endian payload."""

    name: str
    start: int
    mask: int
    sign_bit: int  # 0 for unsigned signals
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    choices: frozenset[int] | None

    def describe_range(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(str(v) for v in sorted(self.choices))
        return f"[{self.raw_min}, {self.raw_max}]"


@dataclass(frozen=True, slots=True)
class _Layout:
    """A message compiled for one role: its fields in the order its builder reads them."""

    name: str
    frame_id: int
    kind: FrameKind
    agent: int | None
    crc_register: int | None  # CRC register after the Data ID; None: no CRC in this frame
    fields: tuple[_Field, ...]
    slots: tuple[int, ...]  # command agents, status slots or residual component numbers
    length: int = DATA_LENGTH  # data bytes
    fd: bool = False  # a CAN FD frame (sent with bit-rate switching)


def default_dbc_path() -> Path:
    """Locate ``hil_fdi.dbc``.

    Looks inside the installed package first (``gateway/dbc``: the build copies the
    repository's ``dbc/`` there, see ``setup.py``), then in the checkout the package runs from
    (``<repo>/dbc``: a source tree or an editable install, where the package has no copy).

    Returns
    -------
    Path
        The first candidate that exists.

    Raises
    ------
    ConfigError
        If none exists; the message lists the places searched.
    """
    candidates = (
        Path(str(resources.files("gateway"))) / "dbc" / DBC_NAME,
        Path(__file__).resolve().parents[2] / "dbc" / DBC_NAME,
    )
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(c) for c in candidates)
    raise ConfigError(f"{DBC_NAME}: expected the bus definition in one of {searched}, found none")


_SLOT_NAME = re.compile(r"(?:State_A|R)(\d+)$")


def _missing_for_agents(db: cantools.database.can.Database, agents: Sequence[int]) -> list[str]:
    """Every frame and signal the agents need that the database lacks, named for a message.

    Checked before anything is compiled so that a system with more agents than the bus
    definition carries is refused with the whole list, not with the first missing signal.
    """
    names = {m.name: m for m in db.messages}

    def signals(name: str) -> set[str]:
        return {sig.name for sig in names[name].signals} if name in names else set()

    missing = []
    command = signals("FCC_Command")
    absent = [q for q in agents if f"U{q}" not in command]
    later = sorted(
        name
        for name in names
        if name.startswith("FCC_Command_") and any(f"U{q}" in signals(name) for q in absent)
    )
    missing += [f"FCC_Command.'U{q}'" for q in absent]
    if later:  # a classic layout with more command frames: the runtime reads the SYNC's only
        missing[-1] += (
            f" (in {', '.join(later)}: this version reads the commands of the SYNC frame"
            " only; a CAN FD layout, hil-fdi dbc --fd, holds them in it)"
        )
    for q in agents:
        missing += [
            f"{kind}_{q}"
            for kind in ("ECU_Position", "GW_Status", "GW_Residual")
            if f"{kind}_{q}" not in names
        ]
    for q in agents:
        # a gateway's frames are sized to the agents it monitors: its own agent at least
        # (which others, the gateway checks against its topology: status_slots)
        for frame, signal in ((f"GW_Status_{q}", f"State_A{q}"), (f"GW_Residual_{q}", "R1")):
            if frame in names and signal not in signals(frame):
                missing.append(f"{frame}.{{{signal}}}")
    return missing


class FrameCodec:
    """Encoder and decoder of the frames one node needs, compiled once from the DBC.

    Parameters
    ----------
    dbc_path
        The bus definition; ``None`` uses :func:`default_dbc_path`.
    agents
        The agent ids whose frames this codec handles (command signals ``U<q>``, position,
        status and residual frames of each ``q``).

    Raises
    ------
    ConfigError
        If the file cannot be loaded strictly, or a message or signal the agents need is
        missing or not laid out as this codec requires (a classic 8-byte or CAN FD frame with
        an 11-bit id, Intel signals, CRC in byte 0, full-range counters, value tables matching
        :class:`EcuStatus` and :class:`AgentState`). The message names the file.

    ``text`` (with ``source``, the name its messages give it) is a DBC held in memory instead
    of a file: the bus description :func:`gateway.bus.generate.system_codec` generates.
    """

    def __init__(
        self,
        dbc_path: Path | str | None = None,
        agents: Sequence[int] = (1, 2, 3),
        *,
        text: str | None = None,
        source: str = "the generated bus description",
    ):
        if text is not None and dbc_path is not None:
            raise ConfigError(f"{dbc_path}: expected a DBC file or a DBC text, got both")
        if text is not None:
            self.path = Path(source)
        else:
            self.path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        if not agents or len(set(agents)) != len(agents):
            raise ConfigError(f"{self.path}: expected distinct agent ids, got {list(agents)!r}")
        self.agents: tuple[int, ...] = tuple(agents)
        try:
            if text is None:
                db = cantools.database.load_file(str(self.path), database_format="dbc", strict=True)
            else:
                db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot read ({exc.strerror})") from exc
        except Exception as exc:  # cantools raises several types for a bad file
            raise ConfigError(f"{self.path}: not a valid strict DBC: {exc}") from exc
        if not isinstance(db, cantools.database.can.Database):
            raise ConfigError(f"{self.path}: expected a CAN database, got {type(db).__name__}")
        self._db = db
        self.baudrate: int | None = db.buses[0].baudrate if db.buses else None
        data_rate = db.dbc.attributes.get(FD_BITRATE_ATTRIBUTE) if db.dbc is not None else None
        self.data_bitrate: int | None = int(data_rate.value) if data_rate is not None else None
        """The CAN FD data-phase bit rate the bus definition names (``BaudrateCANFD``)."""
        missing = _missing_for_agents(db, self.agents)
        if missing:
            raise ConfigError(
                f"{self.path}: expected frames and signals for agents {list(self.agents)},"
                f" got a bus definition without {', '.join(missing)}"
            )

        self._counter_masks: dict[str, set[int]] = {"Alive": set(), "Cycle": set()}
        layouts = [self._compile_command()]
        for q in self.agents:
            layouts.append(self._compile_position(q))
            layouts.append(self._compile_status(q))
            layouts.append(self._compile_residual(q))
        # The arbiter's frame, when the bus definition has one (only ``hil-fdi arbiter``
        # needs it; the bus plan of the loop does not count it: see :meth:`cycle_times`).
        optional = []
        if any(m.name == CONSENSUS for m in db.messages):
            optional.append(self._compile_consensus())
        self._ids: dict[tuple[FrameKind, int | None], int] = {
            (lay.kind, lay.agent): lay.frame_id for lay in layouts
        }
        builders: dict[FrameKind, Callable[[_Layout, list[int]], Frame]] = {
            "command": self._build_command,
            "position": self._build_position,
            "status": self._build_status,
            "residual": self._build_residual,
            "consensus": self._build_consensus,
        }
        self._ids.update({(lay.kind, lay.agent): lay.frame_id for lay in optional})
        self._layouts: dict[int, _Layout] = {lay.frame_id: lay for lay in [*layouts, *optional]}
        self._decoders: dict[int, tuple[_Layout, Callable[[_Layout, list[int]], Frame]]] = {
            lay.frame_id: (lay, builders[lay.kind]) for lay in self._layouts.values()
        }
        for name, masks in self._counter_masks.items():
            if len(masks) != 1:
                widths = sorted(m.bit_length() for m in masks)
                raise ConfigError(
                    f"{self.path}: {name}: expected the same bit length in every frame,"
                    f" got {widths}"
                )
        self.counters = Counters(
            alive=Counter(max(self._counter_masks["Alive"]) + 1),
            cycle=Counter(max(self._counter_masks["Cycle"]) + 1),
        )
        """The alive and cycle counters' moduli, from their bit lengths in the DBC."""
        self._cycle_times: dict[int, float] = {}
        for lay in layouts:
            cycle_ms = db.get_message_by_frame_id(lay.frame_id).cycle_time
            if not cycle_ms:
                raise ConfigError(
                    f"{self.path}: {lay.name}: expected a GenMsgCycleTime attribute, got none"
                )
            self._cycle_times[lay.frame_id] = cycle_ms / 1000.0

    # --- compilation ---------------------------------------------------------------------

    def _message(self, name: str) -> cantools.database.can.Message:
        try:
            message = self._db.get_message_by_name(name)
        except KeyError:
            raise ConfigError(f"{self.path}: expected a message {name!r}, found none") from None
        where = f"{self.path}: {name}"
        if message.is_extended_frame:
            raise ConfigError(f"{where}: expected an 11-bit id, got a 29-bit one")
        if message.is_fd and message.length not in FD_LENGTHS:
            raise ConfigError(
                f"{where}: expected a CAN FD length of {', '.join(map(str, FD_LENGTHS))} bytes,"
                f" got {message.length}"
            )
        if not message.is_fd and message.length != DATA_LENGTH:
            raise ConfigError(
                f"{where}: expected a length of 8 bytes for a classic frame, got {message.length}"
            )
        if message.is_multiplexed():
            raise ConfigError(f"{where}: expected a message without multiplexing")
        return message

    def _field(self, message: cantools.database.can.Message, name: str) -> _Field:
        where = f"{self.path}: {message.name}"
        try:
            signal = message.get_signal_by_name(name)
        except KeyError:
            raise ConfigError(f"{where}: expected a signal {name!r}, found none") from None
        where = f"{where}.{name}"
        if signal.byte_order != "little_endian" or signal.is_float:
            raise ConfigError(f"{where}: expected a little-endian integer signal")
        length = signal.length
        if signal.is_signed:
            lowest, highest = -(1 << (length - 1)), (1 << (length - 1)) - 1
        else:
            lowest, highest = 0, (1 << length) - 1
        scale, offset = float(signal.scale), float(signal.offset)
        raw_min, raw_max = lowest, highest
        if signal.minimum is not None:
            raw_min = max(lowest, _raw_bound((signal.minimum - offset) / scale, math.ceil))
        if signal.maximum is not None:
            raw_max = min(highest, _raw_bound((signal.maximum - offset) / scale, math.floor))
        if raw_min > raw_max:
            raise ConfigError(f"{where}: expected minimum <= maximum")
        choices = frozenset(int(v) for v in signal.choices) if signal.choices else None
        return _Field(
            name=name,
            start=signal.start,
            mask=(1 << length) - 1,
            sign_bit=(1 << (length - 1)) if signal.is_signed else 0,
            scale=scale,
            offset=offset,
            raw_min=raw_min,
            raw_max=raw_max,
            choices=choices,
        )

    def _counter(self, message: cantools.database.can.Message, name: str) -> _Field:
        field = self._field(message, name)
        if field.sign_bit or field.raw_min != 0 or field.raw_max != field.mask:
            raise ConfigError(
                f"{self.path}: {message.name}.{name}: expected an unsigned counter over its"
                f" full range [0, {field.mask}], got [{field.raw_min}, {field.raw_max}]"
            )
        self._counter_masks[name].add(field.mask)
        return field

    def _enum(
        self, message: cantools.database.can.Message, name: str, enum: type[IntEnum]
    ) -> _Field:
        field = self._field(message, name)
        choices = message.get_signal_by_name(name).choices
        table = {int(v): str(n) for v, n in choices.items()} if choices else {}
        expected = {m.value: m.name for m in enum}
        if table != expected:
            raise ConfigError(
                f"{self.path}: {message.name}.{name}: expected the value table {expected},"
                f" got {table}"
            )
        return field

    def _crc_register(self, message: cantools.database.can.Message) -> int:
        crc = self._field(message, "CRC")
        if crc.start != 0 or crc.mask != 0xFF or crc.sign_bit:
            raise ConfigError(
                f"{self.path}: {message.name}.CRC: expected an unsigned 8-bit signal in byte 0"
            )
        return data_id_register(message.frame_id)

    def _slots(self, message: cantools.database.can.Message, prefix: str) -> tuple[int, ...]:
        slots = []
        for signal in message.signals:
            match = _SLOT_NAME.match(signal.name)
            if match and signal.name.startswith(prefix):
                slots.append(int(match.group(1)))
        return tuple(sorted(slots))

    def _slot_mask(
        self, message: cantools.database.can.Message, name: str, slots: Sequence[int]
    ) -> _Field:
        """A mask signal with a bit per state slot (``FaultMask``, ``TestFailed``, ...)."""
        field = self._field(message, name)
        width = field.mask.bit_length()
        if field.sign_bit or width != len(slots):
            raise ConfigError(
                f"{self.path}: {message.name}.{name}: expected an unsigned signal of"
                f" {len(slots)} bits (one per state slot {list(slots)}), got {width} bits"
            )
        return field

    @staticmethod
    def _layout_of(
        message: cantools.database.can.Message,
        kind: FrameKind,
        agent: int | None,
        crc_register: int | None,
        fields: tuple[_Field, ...],
        slots: tuple[int, ...],
    ) -> _Layout:
        return _Layout(
            message.name,
            message.frame_id,
            kind,
            agent,
            crc_register,
            fields,
            slots,
            length=message.length,
            fd=message.is_fd,
        )

    def _compile_command(self) -> _Layout:
        message = self._message("FCC_Command")
        fields = [self._counter(message, "Alive"), self._counter(message, "Cycle")]
        fields += [self._field(message, f"U{q}") for q in self.agents]
        return self._layout_of(
            message,
            "command",
            None,
            self._crc_register(message),
            tuple(fields),
            self.agents,
        )

    def _compile_position(self, agent: int) -> _Layout:
        message = self._message(f"ECU_Position_{agent}")
        fields = (
            self._counter(message, "Alive"),
            self._enum(message, "Status", EcuStatus),
            self._counter(message, "Cycle"),
            self._field(message, "Position"),
        )
        return self._layout_of(
            message,
            "position",
            agent,
            self._crc_register(message),
            fields,
            (),
        )

    def _compile_status(self, agent: int) -> _Layout:
        message = self._message(f"GW_Status_{agent}")
        slots = self._slots(message, "State_A")
        fields = [self._counter(message, "Alive"), self._counter(message, "Cycle")]
        fields += [self._enum(message, f"State_A{q}", AgentState) for q in slots]
        fields += [self._slot_mask(message, name, slots) for name in ("FaultMask", "TestFailed")]
        return self._layout_of(
            message,
            "status",
            agent,
            self._crc_register(message),
            tuple(fields),
            slots,
        )

    def _compile_consensus(self) -> _Layout:
        message = self._message(CONSENSUS)
        slots = self._slots(message, "State_A")
        fields = [self._counter(message, "Alive"), self._counter(message, "Cycle")]
        fields += [self._enum(message, f"State_A{q}", AgentState) for q in slots]
        fields += [
            self._slot_mask(message, name, slots) for name in ("FaultMask", "Disagreeing", "Silent")
        ]
        return self._layout_of(
            message,
            "consensus",
            None,
            self._crc_register(message),
            tuple(fields),
            slots,
        )

    def _compile_residual(self, agent: int) -> _Layout:
        message = self._message(f"GW_Residual_{agent}")
        slots = self._slots(message, "R")
        if slots != tuple(range(1, len(slots) + 1)):
            raise ConfigError(
                f"{self.path}: {message.name}: expected residual signals R1..R{len(slots)},"
                f" got {['R' + str(s) for s in slots]}"
            )
        fields = [self._counter(message, "Cycle")]
        fields += [self._field(message, f"R{n}") for n in slots]
        return self._layout_of(message, "residual", agent, None, tuple(fields), slots)

    # --- lookups -----------------------------------------------------------------------

    def frame_id(self, kind: FrameKind, agent: int | None = None) -> int:
        """Arbitration id of a frame.

        Parameters
        ----------
        kind
            ``"command"`` and ``"consensus"`` (no agent), ``"position"``, ``"status"`` or
            ``"residual"``.
        agent
            The agent (ECU or gateway) the frame belongs to.

        Raises
        ------
        ConfigError
            If this codec has no such frame.
        """
        try:
            return self._ids[(kind, agent)]
        except KeyError:
            raise ConfigError(
                f"frame_id: expected a kind in {FRAME_KINDS} with an agent in {self.agents}"
                f" (none for 'command' and 'consensus'), got ({kind!r}, {agent!r})"
            ) from None

    def has(self, kind: FrameKind, agent: int | None = None) -> bool:
        """Whether this codec has the frame (``FDI_Consensus`` is optional in a bus
        definition)."""
        return (kind, agent) in self._ids

    @property
    def frame_ids(self) -> frozenset[int]:
        """Ids of every frame this codec handles (the DBC's frames of its agents)."""
        return frozenset(self._layouts)

    def name(self, frame_id: int) -> str:
        """DBC name of a frame this codec handles (``KeyError`` otherwise)."""
        return self._layouts[frame_id].name

    @property
    def database(self) -> cantools.database.can.Database:
        """The cantools database this codec was compiled from (for decoding with cantools
        itself, as an independent check)."""
        return self._db

    def frame_formats(self) -> dict[int, FrameFormat]:
        """Length and kind (classic or CAN FD) of every frame this codec handles, by id."""
        return {fid: FrameFormat(lay.length, lay.fd) for fid, lay in self._layouts.items()}

    def cycle_times(self) -> dict[int, float]:
        """Cycle time of each frame of the loop and the gateways (``GenMsgCycleTime``), in
        seconds, by frame id. Not the arbiter's ``FDI_Consensus``, which is on the bus only
        when ``hil-fdi arbiter`` runs (100 frames/s more)."""
        return dict(self._cycle_times)

    # --- editing a frame (the bus-fault injector's FrameEditor) --------------------------

    def frame_id_of(self, name: str) -> int:
        """Id of the frame this codec handles with DBC name ``name``.

        Raises
        ------
        ConfigError
            If there is none; the message lists the names there are.
        """
        for frame_id, layout in self._layouts.items():
            if layout.name == name:
                return frame_id
        names = ", ".join(lay.name for lay in self._layouts.values())
        raise ConfigError(f"frame: expected one of {names}, got {name!r}")

    def _edit_layout(self, frame_id: int) -> _Layout:
        layout = self._layouts.get(frame_id)
        if layout is None:
            raise ConfigError(
                f"frame 0x{frame_id:03X}: expected a frame of the DBC's agents"
                f" {list(self.agents)} (only those can be edited), got a foreign id"
            )
        return layout

    def _edit_field(self, layout: _Layout, signal: str) -> _Field:
        for f in layout.fields:
            if f.name == signal:
                return f
        names = ", ".join(f.name for f in layout.fields)
        raise ConfigError(f"{layout.name}.signal: expected one of {names}, got {signal!r}")

    def check_signal(self, frame_id: int, signal: str, value: float | None) -> None:
        """Whether frame ``frame_id`` has ``signal`` (``"CRC"``: an E2E CRC) and, when
        ``value`` is given, can carry that physical value exactly as it is (inside the range,
        in the value table), so that :meth:`with_signal` never clamps.

        Raises
        ------
        ConfigError
            Naming the frame, the signal, what it takes and the value seen.
        """
        layout = self._edit_layout(frame_id)
        if signal == "CRC":
            if layout.crc_register is None:
                raise ConfigError(f"{layout.name}: expected a frame with an E2E CRC, got none")
            return
        f = self._edit_field(layout, signal)
        if value is None:
            return
        raw = (value - f.offset) / f.scale
        lowest = f.raw_min * f.scale + f.offset
        highest = f.raw_max * f.scale + f.offset
        where = f"{layout.name}.{signal}"
        if f.choices is not None:
            if not (math.isfinite(raw) and raw == round(raw) and round(raw) in f.choices):
                raise ConfigError(f"{where}: expected {f.describe_range()}, got {value!r}")
        elif not (math.isfinite(raw) and f.raw_min - 0.5 <= raw <= f.raw_max + 0.5):
            raise ConfigError(
                f"{where}: expected a value in [{lowest:g}, {highest:g}], got {value!r}"
            )

    def raw_signal(self, frame_id: int, data: bytes, signal: str) -> int:
        """The raw value of ``signal`` in the data of frame ``frame_id`` (not checked)."""
        f = self._edit_field(self._edit_layout(frame_id), signal)
        raw = (int.from_bytes(data, "little") >> f.start) & f.mask
        return raw - (f.mask + 1) if raw & f.sign_bit else raw

    def with_signal(self, frame_id: int, data: bytes, signal: str, value: float) -> bytes:
        """``data`` of frame ``frame_id`` with ``signal`` set to the physical ``value`` (see
        :meth:`check_signal`) and the E2E CRC recomputed: a frame that passes decoding with
        that value. The other bits are kept as they are."""
        layout = self._edit_layout(frame_id)
        f = self._edit_field(layout, signal)
        raw = min(max(round((value - f.offset) / f.scale), f.raw_min), f.raw_max)
        length = layout.length
        word = int.from_bytes(data.ljust(length, b"\0")[:length], "little")
        word = (word & ~(f.mask << f.start)) | ((raw & f.mask) << f.start)
        out = bytearray(word.to_bytes(length, "little"))
        if layout.crc_register is not None:
            out[0] = e2e_crc_from(layout.crc_register, out)
        return bytes(out)

    def with_bad_crc(self, frame_id: int, data: bytes, xor: int) -> bytes:
        """``data`` of frame ``frame_id`` with its E2E CRC byte XORed with ``xor`` (1..255):
        a frame that fails decoding with ``kind="crc"``."""
        self.check_signal(frame_id, "CRC", None)
        out = bytearray(data)
        out[0] ^= xor
        return bytes(out)

    # --- encoding ----------------------------------------------------------------------

    def _pack(self, layout: _Layout, raws: Sequence[int]) -> can.Message:
        word = 0
        for field, raw in zip(layout.fields, raws, strict=True):
            word |= (raw & field.mask) << field.start
        data = bytearray(word.to_bytes(layout.length, "little"))
        if layout.crc_register is not None:
            data[0] = e2e_crc_from(layout.crc_register, data)
        if layout.fd:
            return can.Message(
                arbitration_id=layout.frame_id,
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=True,
                dlc=layout.length,
                data=data,
            )
        return can.Message(
            arbitration_id=layout.frame_id, is_extended_id=False, dlc=DATA_LENGTH, data=data
        )

    def _physical(self, layout: _Layout, field: _Field, value: float, clamped: list[str]) -> int:
        x = (value - field.offset) / field.scale
        # Within half an LSB of the range the sent value is as close as quantisation allows:
        # only beyond that is the value reported as clamped.
        if x > field.raw_max:
            if x > field.raw_max + 0.5:
                clamped.append(field.name)
            return field.raw_max
        if x < field.raw_min:
            if x < field.raw_min - 0.5:
                clamped.append(field.name)
            return field.raw_min
        if math.isnan(x):
            raise BadFrameError(
                "range",
                layout.name,
                layout.frame_id,
                f"{field.name}: expected a number, got {value!r}",
            )
        return round(x)

    def _code(self, layout: _Layout, field: _Field, value: int) -> int:
        if field.choices is not None and value not in field.choices:
            raise BadFrameError(
                "range",
                layout.name,
                layout.frame_id,
                f"{field.name}: expected {field.describe_range()}, got {value!r}",
            )
        return int(value)

    def encode_command(self, cycle: int, alive: int, commands: Mapping[int, float]) -> Encoded:
        """Encode ``FCC_Command``.

        Parameters
        ----------
        cycle, alive
            Counters; sent modulo their range.
        commands
            Command ``u_q`` for exactly the agents of this codec.

        Returns
        -------
        Encoded
            The frame and the names of the clamped command signals.

        Raises
        ------
        BadFrameError
            ``kind="format"`` if ``commands`` does not name exactly this codec's agents;
            ``kind="range"`` for a NaN command.
        """
        layout = self._layouts[self._ids[("command", None)]]
        if len(commands) != len(layout.slots) or any(q not in commands for q in layout.slots):
            raise BadFrameError(
                "format",
                layout.name,
                layout.frame_id,
                f"expected commands for agents {list(layout.slots)}, got {sorted(commands)}",
            )
        fields = layout.fields
        clamped: list[str] = []
        raws = [alive, cycle]
        raws += [
            self._physical(layout, fields[2 + i], commands[q], clamped)
            for i, q in enumerate(layout.slots)
        ]
        return Encoded(self._pack(layout, raws), tuple(clamped))

    def encode_position(
        self, agent: int, cycle: int, alive: int, status: int, position: float
    ) -> Encoded:
        """Encode ``ECU_Position_<agent>``.

        Parameters
        ----------
        agent
            The ECU's agent id.
        cycle
            Cycle of the command this position answers (sent modulo the cycle counter's range).
        alive
            E2E alive counter (sent modulo 16).
        status
            An :class:`EcuStatus` value.
        position
            Position ``y`` in position units; clamped to the signal range if outside it.

        Returns
        -------
        Encoded
            The frame; ``clamped == ("Position",)`` when the position saturated.

        Raises
        ------
        BadFrameError
            ``kind="range"`` for an undefined status or a NaN position.
        """
        layout = self._layout("position", agent)
        _, f_status, _, f_position = layout.fields
        clamped: list[str] = []
        raws = (
            alive,
            self._code(layout, f_status, status),
            cycle,
            self._physical(layout, f_position, position, clamped),
        )
        return Encoded(self._pack(layout, raws), tuple(clamped))

    def encode_status(
        self,
        agent: int,
        cycle: int,
        alive: int,
        states: Mapping[int, int],
        fault_mask: int | None = None,
        test_failed: int = 0,
    ) -> Encoded:
        """Encode ``GW_Status_<agent>``.

        Parameters
        ----------
        agent
            The gateway's agent id.
        cycle, alive
            Counters; sent modulo their range.
        states
            Verdict (an :class:`AgentState` value) per agent slot; slots not given are sent
            as ``NOT_MONITORED``.
        fault_mask
            Bit ``q-1`` set for each agent ``q`` in ``FAULT``. ``None`` derives it from
            ``states``; a given value must equal the derived one.
        test_failed
            Bit ``q-1`` set for each agent ``q`` whose per-cycle decision failed this cycle
            (the states carry the confirmed verdicts).

        The frame's masks have a bit per slot (the ``n``-th ``State_A`` signal), not per agent
        id; the codec maps between the two.

        Returns
        -------
        Encoded
            The frame (nothing in it can be clamped: ``clamped`` is empty).

        Raises
        ------
        BadFrameError
            ``kind="range"`` for an unknown slot, an undefined state or a ``test_failed`` bit
            of an agent without a slot, ``kind="format"`` for a ``fault_mask`` that
            contradicts ``states``.
        """
        layout = self._layout("status", agent)
        values = self._state_codes(layout, states)
        derived = _fault_mask(layout.slots, values)
        if fault_mask is not None and fault_mask != _agent_bits(layout.slots, derived):
            raise BadFrameError(
                "format",
                layout.name,
                layout.frame_id,
                f"FaultMask: expected {_agent_bits(layout.slots, derived):#08b} (bit q-1 for"
                f" agent q) from the states, got {fault_mask:#08b}",
            )
        failed = _slot_bits(layout, "TestFailed", test_failed)
        return Encoded(self._pack(layout, [alive, cycle, *values, derived, failed]), ())

    def encode_consensus(
        self,
        cycle: int,
        alive: int,
        states: Mapping[int, int],
        disagreeing: Sequence[int] = (),
        silent: Sequence[int] = (),
    ) -> Encoded:
        """Encode ``FDI_Consensus``: consolidated verdict per agent slot (slots not given are
        sent as ``NOT_MONITORED``), the gateways that disagree and those that are silent (bit
        ``g-1`` each). ``ConfigError`` when the bus definition has no such frame."""
        if not self.has("consensus"):
            raise ConfigError(f"{self.path}: expected a message {CONSENSUS!r}, found none")
        layout = self._layout("consensus", None)
        fields = layout.fields
        values = self._state_codes(layout, states)
        width = fields[-1].mask.bit_length()  # Disagreeing and Silent: a bit per gateway
        masks = []
        for name, gateways in (("Disagreeing", disagreeing), ("Silent", silent)):
            if any(not 1 <= g <= width for g in gateways):
                raise BadFrameError(
                    "range",
                    layout.name,
                    layout.frame_id,
                    f"{name}: expected gateways 1..{width}, got {sorted(gateways)}",
                )
            masks.append(_slot_bits(layout, name, sum(1 << (g - 1) for g in set(gateways))))
        derived = _fault_mask(layout.slots, values)
        return Encoded(self._pack(layout, [alive, cycle, *values, derived, *masks]), ())

    def _state_codes(self, layout: _Layout, states: Mapping[int, int]) -> list[int]:
        """The raw ``State_A<q>`` values of a status or consensus frame, one per agent slot
        (``NOT_MONITORED`` for a slot not given); ``BadFrameError`` for an unknown slot."""
        values = [AgentState.NOT_MONITORED.value] * len(layout.slots)
        for q, state in states.items():
            try:
                index = layout.slots.index(q)
            except ValueError:
                raise BadFrameError(
                    "range",
                    layout.name,
                    layout.frame_id,
                    f"states: expected agent slots {list(layout.slots)}, got {q!r}",
                ) from None
            # The State_A fields follow the Alive and Cycle counters.
            values[index] = self._code(layout, layout.fields[2 + index], state)
        return values

    def status_slots(self, agent: int) -> tuple[int, ...]:
        """The agents ``GW_Status_<agent>`` has a ``State_A<j>`` slot for (ascending)."""
        return self._layout("status", agent).slots

    def residual_capacity(self, agent: int) -> int:
        """How many residual components ``GW_Residual_<agent>`` holds (``R1..Rn``)."""
        return len(self._layout("residual", agent).slots)

    def encode_residual(self, agent: int, cycle: int, residuals: Sequence[float]) -> Encoded:
        """Encode ``GW_Residual_<agent>`` (monitoring only: no CRC, no alive counter).

        Parameters
        ----------
        agent
            The gateway's agent id.
        cycle
            SYNC cycle of the residual (sent modulo the cycle counter's range).
        residuals
            Components in the gateway's monitored order (own agent first); at most as many
            as the frame holds, the rest is sent as 0. Values outside the signal range are
            clamped.

        Returns
        -------
        Encoded
            The frame and the names (``"R1"``...) of the clamped components.

        Raises
        ------
        BadFrameError
            ``kind="format"`` for too many components, ``kind="range"`` for a NaN.
        """
        layout = self._layout("residual", agent)
        if len(residuals) > len(layout.slots):
            raise BadFrameError(
                "format",
                layout.name,
                layout.frame_id,
                f"expected at most {len(layout.slots)} residual components, got {len(residuals)}",
            )
        fields = layout.fields
        clamped: list[str] = []
        raws = [cycle]
        raws += [
            self._physical(layout, fields[1 + n], value, clamped)
            for n, value in enumerate(residuals)
        ]
        raws += [0] * (len(layout.slots) - len(residuals))
        return Encoded(self._pack(layout, raws), tuple(clamped))

    def _layout(self, kind: FrameKind, agent: int | None) -> _Layout:
        return self._layouts[self.frame_id(kind, agent)]

    # --- decoding ----------------------------------------------------------------------

    def decode(self, msg: can.Message) -> Frame | None:
        """Decode a received frame.

        Parameters
        ----------
        msg
            A frame from the bus.

        Returns
        -------
        CommandFrame | PositionFrame | StatusFrame | ResidualFrame | None
            The decoded frame, or ``None`` for a frame this codec does not handle (another
            id, or a 29-bit id): foreign traffic is not an error.

        Raises
        ------
        BadFrameError
            With ``kind`` ``"format"``, ``"length"``, ``"crc"`` or ``"range"`` (see the
            module docstring).
        """
        if msg.is_error_frame:
            raise BadFrameError(
                "format",
                "error frame",
                msg.arbitration_id,
                "expected a data frame, got an error frame",
            )
        if msg.is_extended_id:
            return None
        entry = self._decoders.get(msg.arbitration_id)
        if entry is None:
            return None
        layout, build = entry
        if msg.is_remote_frame or msg.is_fd != layout.fd:
            expected = "a CAN FD data frame" if layout.fd else "a classic data frame"
            seen = (
                "a remote frame"
                if msg.is_remote_frame
                else "a CAN FD frame"
                if msg.is_fd
                else "a classic frame"
            )
            raise BadFrameError(
                "format", layout.name, layout.frame_id, f"expected {expected}, got {seen}"
            )
        data = msg.data
        length = layout.length
        if msg.dlc != length or len(data) != length:
            raise BadFrameError(
                "length",
                layout.name,
                layout.frame_id,
                f"expected {length} data bytes, got DLC {msg.dlc} with {len(data)} data bytes",
            )
        if layout.crc_register is not None:
            crc = e2e_crc_from(layout.crc_register, data)
            if crc != data[0]:
                raise BadFrameError(
                    "crc",
                    layout.name,
                    layout.frame_id,
                    f"expected CRC 0x{crc:02X}, got 0x{data[0]:02X}",
                )
        word = int.from_bytes(data, "little")
        raws = []
        for field in layout.fields:
            raw = (word >> field.start) & field.mask
            if raw & field.sign_bit:
                raw -= field.mask + 1
            if (
                raw < field.raw_min
                or raw > field.raw_max
                or (field.choices is not None and raw not in field.choices)
            ):
                raise BadFrameError(
                    "range",
                    layout.name,
                    layout.frame_id,
                    f"{field.name}: expected a raw value in {field.describe_range()}, got {raw}",
                )
            raws.append(raw)
        return build(layout, raws)

    @staticmethod
    def _build_command(layout: _Layout, raws: list[int]) -> Frame:
        fields = layout.fields
        commands = {
            q: raws[2 + i] * fields[2 + i].scale + fields[2 + i].offset
            for i, q in enumerate(layout.slots)
        }
        return CommandFrame(cycle=raws[1], alive=raws[0], commands=commands)

    @staticmethod
    def _build_position(layout: _Layout, raws: list[int]) -> Frame:
        f_position = layout.fields[3]
        assert layout.agent is not None
        return PositionFrame(
            agent=layout.agent,
            cycle=raws[2],
            alive=raws[0],
            status=_ECU_STATUS[raws[1]],
            position=raws[3] * f_position.scale + f_position.offset,
        )

    @staticmethod
    def _states(layout: _Layout, values: list[int], mask: int) -> dict[int, AgentState]:
        """The agent slots' states of a status or consensus frame, checked against its
        ``FaultMask``."""
        derived = _fault_mask(layout.slots, values)
        if mask != derived:
            raise BadFrameError(
                "format",
                layout.name,
                layout.frame_id,
                f"FaultMask: expected {derived:#08b} from the states (bit n for the n-th slot),"
                f" got {mask:#08b}",
            )
        return {q: _AGENT_STATE[v] for q, v in zip(layout.slots, values, strict=True)}

    @staticmethod
    def _build_status(layout: _Layout, raws: list[int]) -> Frame:
        assert layout.agent is not None
        mask, test_failed = raws[-2], raws[-1]
        return StatusFrame(
            agent=layout.agent,
            cycle=raws[1],
            alive=raws[0],
            states=FrameCodec._states(layout, raws[2:-2], mask),
            fault_mask=_agent_bits(layout.slots, mask),
            test_failed=_agent_bits(layout.slots, test_failed),
        )

    @staticmethod
    def _build_consensus(layout: _Layout, raws: list[int]) -> Frame:
        mask, disagreeing, silent = raws[-3:]
        states = FrameCodec._states(layout, raws[2:-3], mask)
        slots = layout.slots
        return ConsensusFrame(
            raws[1],
            raws[0],
            states,
            _agent_bits(slots, mask),
            _agent_bits(slots, disagreeing),
            _agent_bits(slots, silent),
        )

    @staticmethod
    def _build_residual(layout: _Layout, raws: list[int]) -> Frame:
        assert layout.agent is not None
        fields = layout.fields
        residuals = tuple(
            raws[1 + n] * fields[1 + n].scale + fields[1 + n].offset
            for n in range(len(layout.slots))
        )
        return ResidualFrame(agent=layout.agent, cycle=raws[0], residuals=residuals)


def _raw_bound(x: float, outward: Callable[[float], int]) -> int:
    """Raw limit for a physical limit: the nearest integer if ``x`` is one up to the decimal
    rounding of the DBC text, otherwise the integer on the inner side (``outward`` is ceil
    for a minimum, floor for a maximum)."""
    nearest = round(x)
    if abs(x - nearest) <= 1e-9 * max(1.0, abs(x)):
        return nearest
    return outward(x)


def _fault_mask(slots: Sequence[int], values: Sequence[int]) -> int:
    """``FaultMask`` as sent: bit ``n`` for the ``n``-th state slot in FAULT."""
    mask = 0
    for n, value in enumerate(values):
        if value == AgentState.FAULT:
            mask |= 1 << n
    return mask


def _agent_bits(slots: Sequence[int], slot_bits: int) -> int:
    """A frame's bit-per-slot mask as bits per agent (bit ``q - 1`` for agent ``q``)."""
    if not slot_bits:
        return 0
    return sum(1 << (q - 1) for n, q in enumerate(slots) if slot_bits >> n & 1)


def _slot_bits(layout: _Layout, name: str, agent_bits: int) -> int:
    """Bits per agent (bit ``q - 1`` for agent ``q``) as the frame's bit-per-slot mask;
    ``BadFrameError`` for an agent without a slot in the frame."""
    if not agent_bits:
        return 0
    bits = 0
    for n, q in enumerate(layout.slots):
        if agent_bits >> (q - 1) & 1:
            bits |= 1 << n
    if _agent_bits(layout.slots, bits) != agent_bits:
        raise BadFrameError(
            "range",
            layout.name,
            layout.frame_id,
            f"{name}: expected bits of the agents {list(layout.slots)} (bit q-1 for agent q),"
            f" got {agent_bits:#b}",
        )
    return bits
