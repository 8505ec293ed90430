"""The simulated rig nodes, sans bus: frames in, frames out.

* :class:`FccNode`: the flight-control computer. Its command frame of cycle ``k`` is the SYNC
  of the loop: every ECU steps on it and every gateway aligns on its cycle counter.
* :class:`EcuNode`: one actuator ECU. On each command it samples its position (the frame of
  cycle ``k`` carries ``y[k]``), sends it with the command's cycle counter, and applies
  ``u[k] + f[k]`` with its disturbance ``d[k]`` for one period (exact discrete model).

Both take their scenario as arrays indexed by the unwrapped cycle; a node that runs past the
end of its scenario holds the last sample. The runtime (:mod:`gateway.runtime.node`) owns the bus.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import can
import numpy as np
from numpy.typing import NDArray

from gateway.bus.codec import FrameCodec
from gateway.bus.e2e import E2EStatus, SequenceReceiver
from gateway.bus.frames import CommandFrame
from gateway.bus.protocol import EcuStatus
from gateway.errors import FrameError
from gateway.model.agents import AgentModel, FloatArray
from gateway.model.plant import SinglePlant
from gateway.sim.scenario import Signals


class FccNode:
    """Sends ``FCC_Command`` for cycle ``k`` with ``u[k]`` of every agent."""

    def __init__(self, codec: FrameCodec, agent_ids: Sequence[int], commands: FloatArray) -> None:
        self.codec = codec
        self.agent_ids = tuple(agent_ids)
        self.commands = np.asarray(commands, dtype=np.float64)
        self.saturated = 0

    @property
    def cycles(self) -> int:
        return int(self.commands.shape[0])

    def command(self, cycle: int) -> can.Message:
        row = self.commands[min(cycle, self.cycles - 1)]
        encoded = self.codec.encode_command(
            self.codec.counters.cycle.wrap(cycle),
            self.codec.counters.alive.wrap(cycle),
            {j: float(row[c]) for c, j in enumerate(self.agent_ids)},
        )
        self.saturated += encoded.saturated
        return encoded.message


@dataclass
class EcuFaults:
    """Misbehaviour to inject (tests and rig drills): cycles to stay silent, frames to spoil."""

    silent: set[int] = field(default_factory=set)
    corrupt: dict[int, str] = field(default_factory=dict)  # cycle -> "crc"|"length"|"counter"


class EcuNode:
    """An actuator ECU answering each command with its position frame."""

    def __init__(
        self,
        codec: FrameCodec,
        model: AgentModel,
        dt: float,
        disturbance: FloatArray,
        fault: FloatArray,
        faults: EcuFaults | None = None,
        resume_commands: FloatArray | None = None,
        jam: NDArray[np.bool_] | None = None,
        sensor: FloatArray | None = None,
        loss: FloatArray | None = None,
    ) -> None:
        self.codec = codec
        # A restarted ECU process: the actuator kept moving while its software was down. With
        # the commands the FCC sent (the scenario's, as the bus carried them), the first
        # command's cycle tells how far to bring the plant forward before answering.
        self.resume_commands = resume_commands
        self.agent = model.agent_id
        self.plant = SinglePlant(model, dt)  # one run, in Python floats: see its docstring
        self.disturbance = np.asarray(disturbance, dtype=np.float64)
        self.fault = np.asarray(fault, dtype=np.float64)
        # Lock-in-place (state held) and position-sensor offset per cycle; none by default.
        self.jam = np.zeros(self.fault.shape, bool) if jam is None else np.asarray(jam, bool)
        self.sensor = np.zeros(self.fault.shape) if sensor is None else np.asarray(sensor, float)
        # Loss of effectiveness b: the plant gets (1 - b) u of the command u it *received*
        # (13 bits on the bus), so ``fault`` must not hold that term already.
        self.loss = np.zeros(self.fault.shape) if loss is None else np.asarray(loss, float)
        self.injected = faults or EcuFaults()
        self.alive = 0
        self.cycle: int | None = None
        self.saturated = 0
        self.bad_commands = 0  # commands that failed their CRC/length/range checks
        self.sync_check = SequenceReceiver(codec.counters)  # refused: out of sequence
        self.last_activity: float | None = None  # monotonic time of the last command
        # The only frames it looks at (the embedded bus's receive filter).
        self.frame_ids = frozenset({codec.frame_id("command")})

    def _unwrap(self, counter: int) -> int:
        return self.codec.counters.cycle.unwrap(counter, self.cycle)

    def _fault(self, k: int, u: float) -> float:
        """Additive fault of cycle ``k`` for the command ``u``: ``f - b u``."""
        return float(self.fault[k] - self.loss[k] * u)

    def _step(self, k: int, u: float) -> float:
        """The plant's position ``y[k]``, then one period on with the command ``u``."""
        return self.plant.step(u, float(self.disturbance[k]), self._fault(k, u), bool(self.jam[k]))

    def on_message(self, msg: can.Message) -> list[can.Message]:
        try:
            frame = self.codec.decode(msg)
        except FrameError:
            self.bad_commands += msg.arbitration_id == self.codec.frame_id("command")
            return []
        if not isinstance(frame, CommandFrame):
            return []
        return self.on_command(frame)

    def on_command(self, frame: CommandFrame) -> list[can.Message]:
        self.last_activity = time.monotonic()
        cycle = self._unwrap(frame.cycle)
        status = self.sync_check.check(cycle, frame.alive)
        if status in (E2EStatus.REPEATED, E2EStatus.BEHIND, E2EStatus.WRONG_SEQUENCE):
            # repeated or old: the actuator has already stepped on it; out of sequence (a
            # forged or garbled command with a valid CRC): not the loop's, ignored
            return []
        if status is E2EStatus.RESYNC:
            assert self.sync_check.cycle is not None
            cycle = self.sync_check.cycle  # the FCC restarted, or this ECU missed many commands
        if self.cycle is None and self.resume_commands is not None:
            for past in range(min(cycle, self.resume_commands.shape[0])):
                self._step(past, float(self.resume_commands[past]))
        self.cycle = cycle
        k = min(cycle, self.disturbance.shape[0] - 1)
        y = self._step(k, frame.commands[self.agent])
        y += float(self.sensor[k])  # sensor bias: the measurement only, not the plant
        if cycle in self.injected.silent:
            return []
        alive = self.alive
        self.alive = self.codec.counters.alive.advance(self.alive)
        kind = self.injected.corrupt.get(cycle)
        if kind == "counter":
            alive = self.codec.counters.alive.advance(alive, 5)
        encoded = self.codec.encode_position(self.agent, frame.cycle, alive, EcuStatus.OK, y)
        self.saturated += encoded.saturated
        msg = encoded.message
        if kind == "crc":
            msg.data[0] ^= 0x5A
        elif kind == "length":
            msg = can.Message(
                arbitration_id=msg.arbitration_id,
                data=msg.data[:6],
                is_extended_id=False,
                is_fd=msg.is_fd,
                bitrate_switch=msg.bitrate_switch,
            )
        return [msg]


class EcuGroup:
    """Several simulated ECUs in one process on one bus, as a HIL simulator hosts every plant
    model on one target: each command is decoded once and every ECU answers it in turn."""

    def __init__(self, ecus: Sequence[EcuNode]) -> None:
        if not ecus:
            raise ValueError("EcuGroup: expected at least one ECU, got none")
        self.ecus = tuple(ecus)
        self.codec = ecus[0].codec
        self._command_id = self.codec.frame_id("command")
        self.frame_ids = frozenset({self._command_id})  # the embedded bus's receive filter

    @property
    def last_activity(self) -> float | None:
        times = [e.last_activity for e in self.ecus if e.last_activity is not None]
        return max(times) if times else None

    def on_message(self, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id != self._command_id:
            return []
        try:
            frame = self.codec.decode(msg)
        except FrameError:
            for ecu in self.ecus:
                ecu.bad_commands += 1
            return []
        if not isinstance(frame, CommandFrame):
            return []
        return [out for ecu in self.ecus for out in ecu.on_command(frame)]


def scenario_arrays(
    agent_ids: Sequence[int], u: FloatArray, d: FloatArray, f: FloatArray
) -> Mapping[int, tuple[FloatArray, FloatArray]]:
    """Per agent ``(d, f)`` columns of a one-run :class:`gateway.sim.scenario.Signals`."""
    return {j: (d[:, 0, c], f[:, 0, c]) for c, j in enumerate(agent_ids)}


def ecu_for(
    codec: FrameCodec,
    model: AgentModel,
    dt: float,
    signals: Signals,
    faults: EcuFaults | None = None,
    resume_commands: FloatArray | None = None,
) -> EcuNode:
    """The ECU of ``model`` playing run 0 of ``signals`` (its disturbance and faults)."""
    c = signals.column(model.agent_id)
    return EcuNode(
        codec,
        model,
        dt,
        signals.d[:, 0, c],
        signals.additive_without_loss()[:, 0, c],
        faults,
        resume_commands=resume_commands,
        jam=signals.jam[:, 0, c],
        sensor=signals.sensor[:, 0, c],
        loss=signals.loss[:, 0, c],
    )
