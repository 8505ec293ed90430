"""The facts of the HIL bus protocol that the cores share, in one place.

The FDI core, the simulated ECUs and the runtime all count cycles and alive counters and speak
of verdicts; they take those rules from here, never from a literal. This module imports no
CAN library: the FDI core uses it without loading the bus layer's codec.

Where a fact is also in the DBC, the DBC is the authority and the codec checks it when it
loads (:class:`gateway.bus.codec.FrameCodec`): the value tables of ``State_Aq`` and
``Status`` must equal :class:`AgentState` and :class:`EcuStatus`, and the moduli of the
``Alive`` and ``Cycle`` counters are read from their bit lengths into :attr:`FrameCodec.counters`.
The frame layout is described in ``docs/frames.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class EcuStatus(IntEnum):
    """``Status`` of an ECU position frame (its own health, as it reports it)."""

    OK = 0
    DEGRADED = 1
    FAILED = 2


class AgentState(IntEnum):
    """A gateway's verdict about one agent: ``State_Aq`` of its status frame.

    The monitor decides the first five; ``NOT_MONITORED`` stands for an agent outside the
    gateway's neighbourhood (its status frame has no slot for it) and for a slot not given
    to an encoder.
    """

    OK = 0
    FAULT = 1
    COMM_LOST = 2
    NOT_READY = 3
    DATA_INVALID = 4
    NOT_MONITORED = 7


@dataclass(frozen=True, slots=True)
class Counter:
    """A counter that wraps on the bus (the E2E alive counter, the cycle counter).

    Attributes
    ----------
    modulo
        Number of values the counter takes on the bus (``2**bits`` of its DBC signal).
    """

    modulo: int

    def __post_init__(self) -> None:
        if not (isinstance(self.modulo, int) and self.modulo >= 2):
            raise ValueError(f"modulo: expected an integer >= 2, got {self.modulo!r}")

    def wrap(self, value: int) -> int:
        """``value`` as sent on the bus."""
        return value % self.modulo

    def advance(self, value: int, steps: int = 1) -> int:
        """The counter ``steps`` values after ``value``, as sent on the bus."""
        return (value + steps) % self.modulo

    def unwrap(self, counter: int, reference: int | None) -> int:
        """The unwrapped value nearest ``reference`` that is sent as ``counter``.

        With no reference yet (the first frame), ``counter`` is taken as it is. Correct while
        the true value is less than half the modulo away from ``reference``.
        """
        if reference is None:
            return counter
        half = self.modulo // 2
        return reference + (counter - reference + half) % self.modulo - half


@dataclass(frozen=True, slots=True)
class Counters:
    """The bus's two wrapping counters, as the DBC defines them."""

    alive: Counter
    cycle: Counter
