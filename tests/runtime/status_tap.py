"""A bus node for the tests: keeps every frame and decodes the gateways' status frames with
cantools from the DBC (not with the project's codec, and not from the gateways' internals)."""

from __future__ import annotations

import threading

import can
import cantools

from gateway.bus.codec import default_dbc_path
from gateway.fdi.monitor import MonitorConfig
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run
from gateway.sim.scenario import Scenario
from gateway.synthesis.design import FilterDesign

STATE = {0: "OK", 1: "FAULT", 2: "COMM_LOST", 3: "NOT_READY", 4: "DATA_INVALID"}


class StatusTap:
    """Listener of an embedded run (``build_and_run(listeners=[tap])``)."""

    def __init__(self) -> None:
        self.db = cantools.database.load_file(str(default_dbc_path()), strict=True)
        self.frames: list[can.Message] = []

    def on_message(self, msg: can.Message) -> list[can.Message]:
        self.frames.append(msg)
        return []

    def _decoded(self, name: str) -> list[tuple[int, dict[str, float]]]:
        """``(cycle, raw signals)`` of every frame named ``name``, the cycle unwrapped."""
        message = self.db.get_message_by_name(name)
        out: list[tuple[int, dict[str, float]]] = []
        base = last = 0
        for msg in self.frames:
            if msg.arbitration_id != message.frame_id:
                continue
            signals = message.decode(msg.data, decode_choices=False)
            cycle = base + int(signals["Cycle"])
            if cycle < last:
                base += 4096
                cycle += 4096
            last = cycle
            out.append((cycle, signals))
        return out

    def history(self, gateway: int, agent: int) -> list[tuple[int, str, bool]]:
        """``(cycle, State_A<agent>, TestFailed bit of agent)`` of every status frame of
        ``gateway``, the cycle unwrapped."""
        return [
            (
                cycle,
                STATE[int(signals[f"State_A{agent}"])],
                bool(int(signals["TestFailed"]) >> (agent - 1) & 1),
            )
            for cycle, signals in self._decoded(f"GW_Status_{gateway}")
        ]

    def states(self, gateway: int, agent: int) -> list[tuple[int, str]]:
        """``(cycle, state)`` of every status frame of ``gateway`` about ``agent``."""
        return [(cycle, state) for cycle, state, _ in self.history(gateway, agent)]

    def consensus(self, agent: int) -> list[tuple[int, str, int, int]]:
        """``(cycle, State_A<agent>, Disagreeing, Silent)`` of every ``FDI_Consensus`` frame,
        the cycle unwrapped."""
        return [
            (
                cycle,
                STATE[int(signals[f"State_A{agent}"])],
                int(signals["Disagreeing"]),
                int(signals["Silent"]),
            )
            for cycle, signals in self._decoded("FDI_Consensus")
        ]


def fault_episodes(history: list[tuple[int, str, bool]]) -> int:
    """How many times a :meth:`StatusTap.history` went to FAULT."""
    episodes, before = 0, None
    for _, state, _ in history:
        episodes += state == "FAULT" and before != "FAULT"
        before = state
    return episodes


def tapped_run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    monitor: MonitorConfig | None = None,
) -> StatusTap:
    """``scenario`` on the embedded bus (a channel of its own), every frame in the tap."""
    tap = StatusTap()
    build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        monitor=monitor,
        listeners=[tap],
        channel=f"tap-{threading.get_ident()}-{id(tap)}",
    )
    return tap
