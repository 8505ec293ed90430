"""The values of the HIL bus frames: what the codec decodes, what its encoders return.

:class:`gateway.bus.codec.FrameCodec` builds these from the frames it compiled out of the DBC;
the runtime and the simulated ECUs read them. :class:`BadFrameError` is what the codec raises
for a frame it cannot encode or decode (its kinds are described in :mod:`gateway.bus.codec`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal, NamedTuple

import can

from gateway.bus.protocol import AgentState, EcuStatus
from gateway.errors import FrameError

FrameKind = Literal["command", "position", "status", "residual", "consensus"]
FrameErrorKind = Literal["length", "crc", "range", "format"]

FRAME_KINDS: Final[tuple[FrameKind, ...]] = (
    "command",
    "position",
    "status",
    "residual",
    "consensus",
)
DATA_LENGTH: Final = 8
"""Data bytes of a classic CAN frame."""
FD_LENGTHS: Final = (8, 12, 16, 20, 24, 32, 48, 64)
"""The data lengths a CAN FD frame can have (DLC 8..15 from 8 bytes on)."""


class BadFrameError(FrameError):
    """A frame that cannot be encoded or decoded.

    Parameters
    ----------
    kind
        ``"length"``, ``"crc"``, ``"range"`` or ``"format"``.
    frame
        Name of the frame (DBC message name, or a description such as ``"error frame"``).
    frame_id
        Its arbitration id.
    detail
        What was expected and what was seen.
    """

    def __init__(self, kind: FrameErrorKind, frame: str, frame_id: int, detail: str) -> None:
        super().__init__(f"{frame} (0x{frame_id:03X}): {detail}")
        self.kind: FrameErrorKind = kind
        self.frame = frame
        self.frame_id = frame_id


@dataclass(frozen=True, slots=True)
class CommandFrame:
    """``FCC_Command``: the SYNC of the loop.

    Attributes
    ----------
    cycle
        SYNC cycle counter (0..4095, wraps).
    alive
        E2E alive counter (0..15, wraps).
    commands
        Command ``u_q`` (command units) for each agent ``q`` of the codec.
    """

    cycle: int
    alive: int
    commands: dict[int, float]


@dataclass(frozen=True, slots=True)
class PositionFrame:
    """``ECU_Position_q``: position of agent ``q`` for one command cycle."""

    agent: int
    cycle: int
    alive: int
    status: EcuStatus
    position: float


@dataclass(frozen=True, slots=True)
class StatusFrame:
    """``GW_Status_q``: the verdicts of gateway ``agent`` about every agent slot of the frame.

    ``states`` holds every slot of the frame: one per agent the gateway monitors. The masks
    are bits per agent (bit ``q - 1`` for agent ``q``), whatever the frame's slot order.
    """

    agent: int
    cycle: int
    alive: int
    states: dict[int, AgentState]
    fault_mask: int
    test_failed: int = 0  # bit q-1: the per-cycle decision about agent q failed (not confirmed)


@dataclass(frozen=True, slots=True)
class ResidualFrame:
    """``GW_Residual_q``: residual components of gateway ``agent`` (monitoring only).

    ``residuals`` is in the gateway's monitored order (own agent first, then its neighbours)
    and always has as many entries as the frame has components (3); a gateway with fewer
    components sends the remaining ones as 0.
    """

    agent: int
    cycle: int
    residuals: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class ConsensusFrame:
    """``FDI_Consensus``: the arbiter's consolidated verdict about every agent slot, and the
    gateways that disagree or are silent (every mask a bit per agent: bit ``g-1`` for
    gateway or agent ``g``)."""

    cycle: int
    alive: int
    states: dict[int, AgentState]
    fault_mask: int
    disagreeing: int
    silent: int


Frame = CommandFrame | PositionFrame | StatusFrame | ResidualFrame | ConsensusFrame


class Encoded(NamedTuple):
    """An encoded frame and what had to be clamped to fit it.

    Attributes
    ----------
    message
        The frame, ready for ``bus.send``.
    clamped
        Names of the signals whose value was outside the signal range and was sent clamped to
        it (empty when nothing was clamped).
    """

    message: can.Message
    clamped: tuple[str, ...]

    @property
    def saturated(self) -> bool:
        """Whether any value was clamped."""
        return bool(self.clamped)
