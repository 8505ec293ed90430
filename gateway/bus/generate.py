"""The bus description (DBC) made from the system configuration, with cantools' model and writer.

:func:`generate_bus` lays the HIL bus out for a :class:`gateway.model.system.SystemConfig` and
returns a ``cantools`` database; :func:`dbc_text` is that database as DBC text, written by
cantools' own writer (``hil-fdi dbc`` writes it to a file). The shipped ``dbc/hil_fdi.dbc`` is
:func:`dbc_text` of the paper preset, and a test keeps it so.

The layout (``docs/frames.md``, "How the bus is laid out"):

- **Identifiers** in four blocks of ``B = 16 ceil((n + 1) / 16)`` ids from 0x100, ``n`` the
  highest agent id (16 up to agent 15): command frames at 0x100, 0x101, ...;
  ``ECU_Position_q`` at 0x100 + B + q; ``GW_Status_q`` at 0x100 + 2B + q; ``FDI_Consensus``
  at 0x100 + 3B and ``GW_Residual_q`` at 0x100 + 3B + q. Lower ids win arbitration: commands
  first, then positions, then the gateways' frames.
- **Commands**: ``FCC_Command`` is the SYNC and comes first; when the agents' commands do not
  fit one frame, ``FCC_Command_2``, ``FCC_Command_3``, ... follow, each with its own CRC, alive
  counter and the cycle counter. ``U<q>`` are laid out in agent order, 13 bits each.
- **Status frames are sized to the agents the gateway monitors**: ``GW_Status_q`` has one
  ``State_A<j>`` per monitored agent ``j`` (ascending ``j``), and ``FaultMask`` and
  ``TestFailed`` a bit per slot in that order. The slot-to-agent map is the signal names.
- **Residual frames** carry the gateway's components ``R1..R<m>`` in its monitored order
  (``z_i``'s order: its own agent first).
- **Classic CAN** (the default): every frame 8 bytes. **CAN FD** (``fd=True``): each frame the
  smallest FD length that holds it, bit-rate switching on.

A frame that cannot hold what the system needs is refused with the numbers
(:class:`gateway.errors.ConfigError`); ``FDI_Consensus``, which only ``hil-fdi arbiter`` needs,
is left out (and the database comment says why) when it does not fit one frame.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction
from pathlib import Path
from typing import Any, Final

from cantools.database.can import Bus, Database, Message, Node, Signal
from cantools.database.can.formats.dbc.dbc_attribute import DbcAttribute
from cantools.database.can.formats.dbc.dbc_attribute_definition import DbcAttributeDefinition
from cantools.database.can.formats.dbc.dbc_specifics import DbcSpecifics
from cantools.database.conversion import BaseConversion

from gateway.bus.codec import CONSENSUS, FD_BITRATE_ATTRIBUTE, FrameCodec
from gateway.bus.frames import DATA_LENGTH, FD_LENGTHS
from gateway.bus.load import FD_DATA_BITRATE
from gateway.bus.protocol import AgentState, EcuStatus
from gateway.errors import ConfigError
from gateway.model.system import SystemConfig

DB_NAME: Final = "hil_fdi"
VERSION: Final = "hil_fdi 2.0"
BITRATE: Final = 1_000_000
CLASSIC_LENGTH: Final = DATA_LENGTH

# Signal widths and scales of the layout (the codec reads them back from the DBC).
HEADER_BITS: Final = 24  # CRC 8, Alive 4, Cycle 12
ALIVE_BITS: Final = 4
CYCLE_BITS: Final = 12
COMMAND_BITS: Final = 13
COMMAND_LSB: Final = Fraction(1, 3000)  # cmd
POSITION_BITS: Final = 32
STATE_BITS: Final = 3
RESIDUAL_BITS: Final = 16
RESIDUAL_LSB: Final = Fraction(1, 10_000)  # cmd
STATUS_EVERY: Final = 10
"""Frame periods between two cyclic status, residual and consensus frames."""

_FCC: Final = "FCC"
_ARB: Final = "ARB"
_NO_RECEIVER: Final = "Vector__XXX"
_SEND_TYPES: Final = ("Cyclic", "Spontaneous", "CyclicAndSpontan", "NoMsgSendType")
_FRAME_FORMATS: Final = (
    "StandardCAN",
    "ExtendedCAN",
    "reserved",
    "J1939PG",
    *["reserved"] * 10,
    "StandardCAN_FD",
    "ExtendedCAN_FD",
)
_E2E_COMMENT: Final = (
    "Safety-relevant frames (command, position, status, consensus) carry CRC and Alive in"
    " AUTOSAR E2E Profile 1 style: CRC-8 SAE J1850 (polynomial 0x1D, start 0xFF, final XOR"
    " 0xFF) over the Data ID (the frame id, 2 bytes little-endian) followed by data bytes"
    " 1..n-1; the CRC is byte 0. Reserved bits are sent as 0, are covered by the CRC and are"
    " ignored on receipt."
)


@dataclass(frozen=True, slots=True)
class BusLayout:
    """How the bus is laid out: the frame format and the bit rates.

    Attributes
    ----------
    fd
        CAN FD frames (up to 64 bytes, bit-rate switching) instead of classic 8-byte frames.
    bitrate
        Nominal (arbitration) bit rate, bit/s.
    data_bitrate
        Data-phase bit rate of CAN FD, bit/s (unused for classic CAN).
    """

    fd: bool = False
    bitrate: int = BITRATE
    data_bitrate: int = FD_DATA_BITRATE

    def __post_init__(self) -> None:
        for name, rate in (("bitrate", self.bitrate), ("data_bitrate", self.data_bitrate)):
            if not (isinstance(rate, int) and 10_000 <= rate <= 10_000_000):
                raise ConfigError(f"{name}: expected 10000..10000000 bit/s, got {rate!r}")
        if self.fd and self.data_bitrate < self.bitrate:
            raise ConfigError(
                f"data_bitrate: expected at least the nominal {self.bitrate} bit/s,"
                f" got {self.data_bitrate}"
            )

    @property
    def max_length(self) -> int:
        return FD_LENGTHS[-1] if self.fd else CLASSIC_LENGTH

    def length_for(self, bits: int, frame: str) -> int:
        """Data length of a frame whose signals end at bit ``bits`` (refused if none fits)."""
        if self.fd:
            for length in FD_LENGTHS:
                if 8 * length >= bits:
                    return length
        elif bits <= 8 * CLASSIC_LENGTH:
            return CLASSIC_LENGTH
        hint = "" if self.fd else "; a CAN FD layout (--fd) has frames of up to 64 bytes"
        raise ConfigError(
            f"{frame}: expected at most {8 * self.max_length} bits in a"
            f" {'CAN FD' if self.fd else 'classic CAN'} frame, the system needs {bits}"
            f" (monitor fewer agents per gateway{hint})"
        )


def id_block(highest_agent: int) -> int:
    """Ids per block (command, position, status, residual) for agent ids up to
    ``highest_agent``."""
    return 16 * math.ceil((highest_agent + 1) / 16)


MAX_AGENT_ID: Final = (0x800 - 0x100) // 4 - 1
"""The highest agent id the id plan fits in 11 bits (447: four blocks of 448 ids from 0x100)."""


def commands_per_frame(layout: BusLayout) -> int:
    """``U<q>`` signals one command frame holds."""
    return (8 * layout.max_length - HEADER_BITS) // COMMAND_BITS


def command_groups(agents: Sequence[int], layout: BusLayout) -> list[tuple[int, ...]]:
    """The agents whose commands each command frame carries, the SYNC's first."""
    per = commands_per_frame(layout)
    return [tuple(agents[i : i + per]) for i in range(0, len(agents), per)]


def command_frame_name(index: int) -> str:
    """``FCC_Command`` (the SYNC, index 0), then ``FCC_Command_2``, ..."""
    return "FCC_Command" if index == 0 else f"FCC_Command_{index + 1}"


@dataclass(frozen=True)
class GeneratedBus:
    """A generated bus description.

    Attributes
    ----------
    database
        The cantools database.
    notes
        What was left out and why (also in the database's comment).
    """

    database: Database
    notes: tuple[str, ...]

    @property
    def text(self) -> str:
        """The DBC text, by cantools' writer (lines end in CRLF, as it writes them)."""
        return str(self.database.as_dbc_string())


def generate_bus(system: SystemConfig, layout: BusLayout | None = None) -> GeneratedBus:
    """The bus description of ``system``: every frame, node, value table and attribute.

    Parameters
    ----------
    system
        Agents (their position LSBs), topology (who monitors whom) and frame period.
    layout
        Classic CAN (the default) or CAN FD, and the bit rates.

    Returns
    -------
    GeneratedBus
        The cantools database and what was left out of it.

    Raises
    ------
    ConfigError
        If the frame period is not a whole number of milliseconds (``GenMsgCycleTime`` is in
        ms), or a frame cannot hold what the system puts in it (the numbers and what would fit).
    """
    builder = _Builder(system, layout or BusLayout())
    database = builder.database()
    return GeneratedBus(database, tuple(builder.notes))


def dbc_text(system: SystemConfig, layout: BusLayout | None = None) -> str:
    """:func:`generate_bus`'s DBC text."""
    return generate_bus(system, layout).text


def _fraction_float(value: Fraction) -> float:
    return value.numerator / value.denominator


def _decimal_product(count: int, lsb: float) -> float:
    """``count * lsb`` rounded once, from the LSB's shortest decimal form (so that 2147483647
    LSBs of 2e-16 are written 4.294967294e-07, not with a trailing binary error)."""
    return float(Decimal(count) * Decimal(repr(lsb)))


class _Builder:
    """Builds the database of one system; the methods are the frames."""

    def __init__(self, system: SystemConfig, layout: BusLayout) -> None:
        self.system = system
        self.layout = layout
        self.agents = tuple(sorted(system.agent_ids))
        if self.agents[-1] > MAX_AGENT_ID:
            raise ConfigError(
                f"agents: expected ids up to {MAX_AGENT_ID} (the 11-bit id plan of"
                f" docs/frames.md), got {self.agents[-1]}"
            )
        self.block = id_block(self.agents[-1])
        period_ms = system.frame_period * 1000.0
        if abs(period_ms - round(period_ms)) > 1e-9 or round(period_ms) < 1:
            raise ConfigError(
                f"frame_period: expected a whole number of milliseconds for the DBC's"
                f" GenMsgCycleTime, got {system.frame_period!r} s"
            )
        self.period_ms = round(period_ms)
        self.monitored = {q: system.topology.monitored(q) for q in self.agents}
        self.watchers = {
            j: tuple(q for q in self.agents if j in self.monitored[q]) for j in self.agents
        }
        self.definitions = self._definitions()
        self.notes: list[str] = []

    # --- names and helpers -------------------------------------------------------------

    @staticmethod
    def _ecu(q: int) -> str:
        return f"ECU_{q}"

    @staticmethod
    def _gw(q: int) -> str:
        return f"GW_{q}"

    def _definitions(self) -> OrderedDict[str, DbcAttributeDefinition[Any]]:
        defs: list[DbcAttributeDefinition[Any]] = [
            DbcAttributeDefinition("BusType", "CAN", None, "STRING"),
            DbcAttributeDefinition("Baudrate", BITRATE, None, "INT", 0, 10_000_000),
            DbcAttributeDefinition("DBName", "", None, "STRING"),
            DbcAttributeDefinition("GenMsgCycleTime", 0, "BO_", "INT", 0, 65535),
            DbcAttributeDefinition(
                "GenMsgSendType", "Cyclic", "BO_", "ENUM", choices=list(_SEND_TYPES)
            ),
            DbcAttributeDefinition(
                "VFrameFormat", "StandardCAN", "BO_", "ENUM", choices=list(_FRAME_FORMATS)
            ),
        ]
        if self.layout.fd:
            defs.append(DbcAttributeDefinition("CANFD_BRS", "1", "BO_", "ENUM", choices=["0", "1"]))
            defs.append(
                DbcAttributeDefinition(
                    FD_BITRATE_ATTRIBUTE, FD_DATA_BITRATE, None, "INT", 0, 16_000_000
                )
            )
        return OrderedDict((d.name, d) for d in defs)

    def _attribute(self, name: str, value: Any) -> DbcAttribute[Any]:
        return DbcAttribute(value, self.definitions[name])

    def _signal(
        self,
        name: str,
        start: int,
        length: int,
        receivers: Sequence[str],
        comment: str,
        *,
        signed: bool = False,
        scale: float = 1,
        span: tuple[float, float] | None = None,
        unit: str = "",
        choices: dict[int, str] | None = None,
    ) -> Signal:
        if span is None:
            lowest, highest = (0, (1 << length) - 1)
            if choices is not None:
                highest = max(choices)
            span = (lowest, highest)
        conversion = BaseConversion.factory(
            scale=scale,
            offset=0,
            choices=OrderedDict(sorted(choices.items())) if choices else None,
        )
        return Signal(
            name=name,
            start=start,
            length=length,
            byte_order="little_endian",
            is_signed=signed,
            conversion=conversion,
            minimum=span[0],
            maximum=span[1],
            unit=unit,
            comment=comment,
            receivers=list(receivers) or [_NO_RECEIVER],
        )

    def _header(
        self,
        frame_id: int,
        receivers: Sequence[str],
        cycle_comment: str,
        alive_comment: str,
        cycle_start: int = 8 + ALIVE_BITS,
    ) -> list[Signal]:
        """CRC, Alive and Cycle (``cycle_start``: a position frame has its Status first)."""
        return [
            self._signal(
                "CRC",
                0,
                8,
                receivers,
                f"CRC-8 SAE J1850 over Data ID 0x{frame_id:03X} (2 bytes, little-endian) and"
                " data bytes 1..n-1.",
            ),
            self._signal("Alive", 8, ALIVE_BITS, receivers, alive_comment),
            self._signal("Cycle", cycle_start, CYCLE_BITS, receivers, cycle_comment),
        ]

    def _message(
        self,
        frame_id: int,
        name: str,
        signals: list[Signal],
        sender: str,
        comment: str,
        *,
        every: int,
        send_type: str,
    ) -> Message:
        end = max(s.start + s.length for s in signals)
        length = self.layout.length_for(end, name)
        if end < 8 * length:
            comment += f" Bits {end}..{8 * length - 1} are reserved."
        attributes: OrderedDict[str, DbcAttribute[Any]] = OrderedDict(
            [
                ("GenMsgCycleTime", self._attribute("GenMsgCycleTime", every * self.period_ms)),
                ("GenMsgSendType", self._attribute("GenMsgSendType", _SEND_TYPES.index(send_type))),
            ]
        )
        if self.layout.fd:
            attributes["CANFD_BRS"] = self._attribute("CANFD_BRS", 1)
        return Message(
            frame_id=frame_id,
            name=name,
            length=length,
            signals=signals,
            comment=comment,
            senders=[sender],
            send_type=send_type,
            cycle_time=every * self.period_ms,
            dbc_specifics=DbcSpecifics(attributes=attributes),
            is_fd=self.layout.fd,
        )

    # --- frames --------------------------------------------------------------------------

    def command_frames(self) -> list[Message]:
        frames = []
        ecus = [self._ecu(q) for q in self.agents]
        gateways = [self._gw(q) for q in self.agents]
        groups = command_groups(self.agents, self.layout)
        full_scale = (1 << (COMMAND_BITS - 1)) - 1
        bound = _fraction_float(full_scale * COMMAND_LSB)
        lsb = _fraction_float(COMMAND_LSB)
        later = [q for group in groups[1:] for q in group]
        for index, group in enumerate(groups):
            frame_id = 0x100 + index
            name = command_frame_name(index)
            users = {self._ecu(q) for q in group}
            users |= {self._gw(g) for q in group for g in self.watchers[q]}
            # every node is clocked by the SYNC; a later command frame reaches its users only
            header_receivers = [*ecus, *gateways] if index == 0 else sorted(users, key=self._order)
            signals = self._header(
                frame_id,
                header_receivers,
                "SYNC cycle counter k of the loop, wraps 4095 -> 0."
                if index == 0
                else "SYNC cycle counter k of the loop: the cycle of the SYNC these commands"
                " belong to.",
                "E2E alive counter, incremented by one per frame sent, wraps 15 -> 0.",
            )
            for n, q in enumerate(group):
                receivers = [self._ecu(q), *(self._gw(g) for g in self.watchers[q])]
                signals.append(
                    self._signal(
                        f"U{q}",
                        HEADER_BITS + COMMAND_BITS * n,
                        COMMAND_BITS,
                        receivers,
                        f"Command u_{q} to actuator {q}; LSB 1/3000 cmd; raw"
                        f" -{full_scale + 1} is outside the signal range (invalid).",
                        signed=True,
                        scale=lsb,
                        span=(-bound, bound),
                        unit="cmd",
                    )
                )
            if index == 0:
                comment = (
                    "Actuator commands u_i of one loop cycle. This frame is the SYNC of the"
                    " loop: every ECU answers it with its position frame carrying the same"
                    " Cycle."
                )
                if len(groups) > 1:
                    comment += (
                        f" The commands of agents {', '.join(str(q) for q in later)} follow in"
                        f" {', '.join(command_frame_name(i) for i in range(1, len(groups)))},"
                        " sent right after it with the same Cycle."
                    )
            else:
                comment = (
                    f"Actuator commands of agents {list(group)} for the loop cycle named by"
                    " Cycle, sent right after the SYNC (FCC_Command) of that cycle."
                )
            frames.append(
                self._message(frame_id, name, signals, _FCC, comment, every=1, send_type="Cyclic")
            )
        return frames

    def position_frame(self, q: int) -> Message:
        frame_id = 0x100 + self.block + q
        lsb = float(self.system.models[q].position_resolution)
        full_scale = (1 << (POSITION_BITS - 1)) - 1
        bound = _decimal_product(full_scale, lsb)
        receivers = [self._gw(g) for g in self.watchers[q]]
        signals = self._header(
            frame_id,
            receivers,
            "Cycle of the FCC_Command this position answers.",
            "E2E alive counter, incremented by one per frame sent, wraps 15 -> 0.",
            cycle_start=16,
        )
        signals += [
            self._signal(
                "Status",
                12,
                4,
                receivers,
                "Health of the ECU as it reports itself.",
                choices={s.value: s.name for s in EcuStatus},
            ),
            self._signal(
                "Position",
                32,
                POSITION_BITS,
                receivers,
                f"Position y_{q} = raw * {lsb:g} pos; raw -2^31 is outside the signal range"
                " (invalid).",
                signed=True,
                scale=lsb,
                span=(-bound, bound),
                unit="pos",
            ),
        ]
        comment = (
            f"Measured position y_{q} of actuator {q} for the command cycle named by Cycle."
            f" Positions are scaled integers: the LSB ({lsb:g} pos) is chosen from the"
            " signal's range, so quantisation is at most LSB/2; the thresholds are calibrated"
            " with it. Bits 28..31 are reserved."
        )
        return self._message(
            frame_id,
            f"ECU_Position_{q}",
            signals,
            self._ecu(q),
            comment,
            every=1,
            send_type="Cyclic",
        )

    def _states(
        self, slots: Sequence[int], receivers: Sequence[str], about: str
    ) -> tuple[list[Signal], int]:
        signals = [
            self._signal(
                f"State_A{j}",
                HEADER_BITS + STATE_BITS * n,
                STATE_BITS,
                receivers,
                f"{about} agent {j}.",
                choices={s.value: s.name for s in AgentState},
            )
            for n, j in enumerate(slots)
        ]
        return signals, HEADER_BITS + STATE_BITS * len(slots)

    def _status_receivers(self) -> list[str]:
        return [_FCC, _ARB] if self._consensus_fits() else [_FCC]

    def status_frame(self, q: int) -> Message:
        frame_id = 0x100 + 2 * self.block + q
        slots = tuple(sorted(self.monitored[q]))
        receivers = self._status_receivers()
        signals = self._header(
            frame_id,
            receivers,
            "SYNC cycle of the latest evaluation behind these verdicts.",
            "E2E alive counter, incremented by one per frame sent (cyclic or on change),"
            " wraps 15 -> 0.",
        )
        states, start = self._states(slots, receivers, f"Verdict of gateway {q} about")
        signals += states
        m = len(slots)
        signals.append(
            self._signal(
                "FaultMask",
                start,
                m,
                receivers,
                "Bit n is set exactly when the n-th state slot (State_A<j>, ascending j) is"
                " FAULT (redundant with the states; a mismatch is a malformed frame).",
            )
        )
        signals.append(
            self._signal(
                "TestFailed",
                start + m,
                m,
                receivers,
                "Bit n is set when the per-cycle decision about the agent of the n-th state slot"
                " failed in the cycle of this frame (ISO 14229 testFailed); its State_A<j>"
                " carries the confirmed verdict, which a fault keeps until it has healed.",
            )
        )
        comment = (
            f"Verdicts of gateway {q} about the agents it monitors ({', '.join(map(str, slots))})."
            f" Sent every {STATUS_EVERY} frame periods and also at once when a verdict changes"
            " (GenMsgSendType CyclicAndSpontan)."
        )
        return self._message(
            frame_id,
            f"GW_Status_{q}",
            signals,
            self._gw(q),
            comment,
            every=STATUS_EVERY,
            send_type="CyclicAndSpontan",
        )

    def residual_frame(self, q: int) -> Message:
        frame_id = 0x100 + 3 * self.block + q
        members = self.monitored[q]
        span = _fraction_float(((1 << (RESIDUAL_BITS - 1)) - 1) * RESIDUAL_LSB)
        signals = [self._signal("Cycle", 0, CYCLE_BITS, [], "SYNC cycle the residual belongs to.")]
        for n, j in enumerate(members):
            what = "its own agent" if n == 0 else f"agent {j}"
            signals.append(
                self._signal(
                    f"R{n + 1}",
                    CYCLE_BITS + RESIDUAL_BITS * n,
                    RESIDUAL_BITS,
                    [],
                    f"Residual component {n + 1} of gateway {q}: {what}.",
                    signed=True,
                    scale=_fraction_float(RESIDUAL_LSB),
                    span=(-span, span),
                    unit="cmd",
                )
            )
        comment = (
            f"Residual of gateway {q}, for monitoring only (no CRC, no alive counter: nothing"
            " may act on it)."
        )
        return self._message(
            frame_id,
            f"GW_Residual_{q}",
            signals,
            self._gw(q),
            comment,
            every=STATUS_EVERY,
            send_type="Cyclic",
        )

    def _consensus_bits(self) -> int:
        n = len(self.agents)
        return HEADER_BITS + (STATE_BITS + 3) * n

    def _consensus_fits(self) -> bool:
        return self._consensus_bits() <= 8 * self.layout.max_length

    def consensus_frame(self) -> Message | None:
        if not self._consensus_fits():
            self.notes.append(
                f"No FDI_Consensus: {len(self.agents)} agents need {self._consensus_bits()} bits,"
                f" more than the {8 * self.layout.max_length} of one frame"
                + ("; a CAN FD layout (--fd) holds it." if not self.layout.fd else ".")
            )
            return None
        frame_id = 0x100 + 3 * self.block
        receivers = [_FCC]
        signals = self._header(
            frame_id,
            receivers,
            "SYNC cycle of the newest frame behind these verdicts.",
            "E2E alive counter, incremented by one per frame sent (cyclic or on change),"
            " wraps 15 -> 0.",
        )
        states, start = self._states(self.agents, receivers, "Consolidated verdict about")
        signals += states
        n = len(self.agents)
        for k, (name, comment) in enumerate(
            (
                (
                    "FaultMask",
                    "Bit n is set exactly when the n-th state slot (State_A<j>, ascending j) is"
                    " FAULT (redundant with the states; a mismatch is a malformed frame).",
                ),
                (
                    "Disagreeing",
                    "Bit n is set when the n-th gateway (ascending agent id) votes OK or FAULT"
                    " about some agent against its consolidated OK or FAULT.",
                ),
                (
                    "Silent",
                    "Bit n is set when the n-th gateway (ascending agent id) sent no status"
                    " frame for more than the arbiter's silence time; its verdicts do not vote.",
                ),
            )
        ):
            signals.append(self._signal(name, start + k * n, n, receivers, comment))
        comment = (
            "Consolidated verdicts of the arbiter about every agent: State_A<j> is FAULT (or OK)"
            " when at least k of the gateways watching agent j and not silent say so, NOT_READY"
            f" when neither reaches k. Sent every {STATUS_EVERY} frame periods and also at once"
            " when a verdict, Disagreeing or Silent changes (GenMsgSendType CyclicAndSpontan)."
        )
        return self._message(
            frame_id,
            CONSENSUS,
            signals,
            _ARB,
            comment,
            every=STATUS_EVERY,
            send_type="CyclicAndSpontan",
        )

    # --- the database ------------------------------------------------------------------

    def _order(self, node: str) -> tuple[int, int]:
        kind, _, number = node.partition("_")
        rank = {"ECU": 1, "GW": 2}.get(kind, 0 if node == _FCC else 3)
        return (rank, int(number) if number.isdigit() else 0)

    def nodes(self, arbiter: bool) -> list[Node]:
        nodes = [
            Node(
                _FCC,
                "Flight-control computer simulator. Its command frame is the SYNC of the loop.",
            )
        ]
        for q in self.agents:
            model = self.system.models[q]
            what = model.name or model.kind
            nodes.append(Node(self._ecu(q), f"Actuator ECU simulator of agent {q} ({what})."))
        for q in self.agents:
            nodes.append(Node(self._gw(q), f"Diagnostic gateway of agent {q}."))
        if arbiter:
            nodes.append(
                Node(
                    _ARB,
                    "Consensus arbiter: combines the gateways' status frames into one verdict"
                    " per agent (k of the n gateways that watch it).",
                )
            )
        return nodes

    def database(self) -> Database:
        messages = self.command_frames()
        messages += [self.position_frame(q) for q in self.agents]
        messages += [self.status_frame(q) for q in self.agents]
        consensus = self.consensus_frame()
        if consensus is not None:
            messages.append(consensus)
        messages += [self.residual_frame(q) for q in self.agents]
        fd = self.layout.fd
        kind = (
            f"CAN FD, {self.layout.bitrate // 1000} kbit/s arbitration and"
            f" {self.layout.data_bitrate // 1000} kbit/s data phase (bit-rate switching),"
            " frames of 8 to 64 bytes"
            if fd
            else f"Classic CAN, {self.layout.bitrate // 1000} kbit/s, 8-byte frames"
        )
        comment = (
            f"HIL bus of the multi-agent fault detection rig (Cao et al., Actuators 2022, 11,"
            f" 113), {len(self.agents)} agents, generated by hil-fdi dbc from the system"
            f" configuration (model hash {self.system.model_hash[:16]}). {kind}, 11-bit"
            f" identifiers, Intel (little-endian) signals, frame period {self.period_ms} ms."
            f" {_E2E_COMMENT}"
        )
        if self.notes:
            comment += " " + " ".join(self.notes)
        attributes = OrderedDict(
            [
                ("BusType", self._attribute("BusType", "CAN FD" if fd else "CAN")),
                ("DBName", self._attribute("DBName", DB_NAME)),
            ]
        )
        if fd:
            attributes[FD_BITRATE_ATTRIBUTE] = self._attribute(
                FD_BITRATE_ATTRIBUTE, self.layout.data_bitrate
            )
        bus = Bus(
            DB_NAME,
            comment=comment,
            baudrate=self.layout.bitrate,
            fd_baudrate=self.layout.data_bitrate if fd else None,
        )
        db = Database(
            messages=messages,
            nodes=self.nodes(arbiter=consensus is not None),
            buses=[bus],
            version=VERSION,
            dbc_specifics=DbcSpecifics(
                attributes=attributes, attribute_definitions=self.definitions
            ),
            strict=True,
        )
        return db


# --- the bus a system runs on ----------------------------------------------------------------

_SYSTEM_BUSES: dict[tuple[object, ...], tuple[BusLayout, str]] = {}
"""The layout and DBC text of each system this process has generated one for."""


def _system_bus(system: SystemConfig) -> tuple[BusLayout, str]:
    """:func:`system_layout` and its DBC text, each system's made once per process."""
    key = (
        system.model_hash,
        tuple((q, system.models[q].name) for q in sorted(system.agent_ids)),
    )
    known = _SYSTEM_BUSES.get(key)
    if known is not None:
        return known
    classic = BusLayout()
    chosen: tuple[BusLayout, str] | None = None
    if len(command_groups(tuple(sorted(system.agent_ids)), classic)) == 1:
        try:
            chosen = (classic, generate_bus(system, classic).text)
        except ConfigError:  # a frame does not fit 8 bytes
            chosen = None
    if chosen is None:
        fd = BusLayout(fd=True)
        chosen = (fd, dbc_text(system, fd))
    _SYSTEM_BUSES[key] = chosen
    return chosen


def system_layout(system: SystemConfig) -> BusLayout:
    """The layout a system runs on when no bus description is given.

    Classic CAN when every frame fits a classic frame and the commands fit the SYNC alone (the
    paper's three agents); CAN FD otherwise (the runtime reads one command frame: see
    ``docs/frames.md``).
    """
    return _system_bus(system)[0]


def system_dbc_text(system: SystemConfig) -> str:
    """:func:`dbc_text` of the system in :func:`system_layout`, generated once per process."""
    return _system_bus(system)[1]


def system_codec(system: SystemConfig, dbc: Path | str | None = None) -> FrameCodec:
    """The codec of the system's agents.

    Parameters
    ----------
    system
        The system configuration.
    dbc
        A bus description to use (``--dbc``); ``None``: the one generated from ``system``
        (:func:`system_dbc_text`; for the paper preset it is ``dbc/hil_fdi.dbc``).

    Raises
    ------
    ConfigError
        If ``dbc`` does not carry the system's agents (the full list of what is missing).
    """
    if dbc is not None:
        return FrameCodec(dbc, system.agent_ids)
    layout, text = _system_bus(system)
    kind = "CAN FD" if layout.fd else "classic CAN"
    return FrameCodec(
        text=text,
        agents=system.agent_ids,
        source=f"the bus description of the configuration ({kind}; hil-fdi dbc writes it)",
    )
