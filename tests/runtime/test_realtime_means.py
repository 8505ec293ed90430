"""What keeps the rig at 1 ms, piece by piece: the ECU simulator process, the FCC's schedule,
the socket receive buffer, the scheduling request (no real time needed: these run anywhere)."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import can
import pytest

from gateway.bus.codec import FrameCodec
from gateway.cli._options import enlarge_receive_buffer, receive_buffer
from gateway.errors import ConfigError
from gateway.model.system import SystemConfig
from gateway.runtime.node import FccSchedule, run_fcc
from gateway.runtime.realtime import rt_budget, set_realtime
from gateway.runtime.rig import scenario_signals
from gateway.store.config import load_scenario
from sim_ecus.nodes import EcuGroup, FccNode, ecu_for


def test_one_simulator_process_answers_as_the_separate_ecus_do(system: SystemConfig) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    signals = scenario_signals(system, load_scenario())
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])

    def ecus() -> list:  # type: ignore[type-arg]
        return [
            ecu_for(codec, system.models[j], system.frame_period, signals) for j in system.agent_ids
        ]

    group, alone = EcuGroup(ecus()), ecus()
    for k in range(300):
        sync = fcc.command(k)
        together = group.on_message(sync)
        apart = [m for ecu in alone for m in ecu.on_message(sync)]
        assert [(m.arbitration_id, bytes(m.data)) for m in together] == [
            (m.arbitration_id, bytes(m.data)) for m in apart
        ], k
        # Frames that are not the command are not the ECUs' business.
        assert group.on_message(can.Message(arbitration_id=0x7FF, data=b"\0" * 8)) == []
    assert group.last_activity is not None
    with pytest.raises(ValueError, match="at least one ECU"):
        EcuGroup([])


class _SlowOnceBus(can.BusABC):  # type: ignore[misc]
    """Takes the sent frames; the 10th send stalls the sender for ``stall`` s."""

    def __init__(self, stall: float) -> None:
        super().__init__(channel="slow-once")
        self.sent: list[int] = []
        self.stall = stall

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(time.perf_counter())
        if len(self.sent) == 10:
            time.sleep(self.stall)

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def test_the_fcc_keeps_absolute_deadlines_and_catches_up_after_a_stall(
    system: SystemConfig,
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    signals = scenario_signals(system, load_scenario())
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    bus = _SlowOnceBus(stall=0.05)
    schedule = FccSchedule()
    period = 0.005
    try:
        assert run_fcc(bus, fcc, period, 40, threading.Event(), schedule=schedule) == 40
    finally:
        bus.shutdown()
    # Every SYNC sent, none skipped; those due during the 50 ms stall went back to back.
    assert schedule.sent == 40 and len(bus.sent) == 40
    assert schedule.late >= 8 and schedule.worst >= 0.04
    assert "sent back to back" in schedule.summary(period)
    # (No drift is by construction, deadlines from the start; how close to them the SYNCs
    # leave is a figure of the real-time benchmark, not of this test.)


def test_a_node_socket_gets_a_large_receive_buffer() -> None:
    class SocketBus(can.BusABC):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(channel="socket")
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def fileno(self) -> int:
            return self.sock.fileno()

        def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

        def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
            return None, False

    bus = SocketBus()
    before = bus.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    granted = enlarge_receive_buffer(bus, 1 << 20)
    assert granted is not None and granted > before
    assert bus.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == granted
    # Past the kernel's cap for users: forced as root (Linux grants twice what is asked),
    # capped at rmem_max (doubled) otherwise; either way the node's log says what it got.
    cap = int(Path("/proc/sys/net/core/rmem_max").read_text())
    granted = enlarge_receive_buffer(bus, 2 * cap)
    assert granted == (4 * cap if os.geteuid() == 0 else 2 * cap), (granted, cap)
    assert receive_buffer(bus) == (
        f"kernel receive buffer {granted / 2**20:.1f} MiB (~{granted // 832:,} frames)"
    )
    bus.sock.close()
    bus.shutdown()
    virtual = can.Bus(interface="virtual", channel="no-socket")
    assert enlarge_receive_buffer(virtual) is None  # no socket: nothing to ask
    assert receive_buffer(virtual) == "no kernel receive buffer (the bus has no socket)"
    virtual.shutdown()


def test_real_time_scheduling_is_validated_and_optional() -> None:
    assert set_realtime(None) == "normal scheduling (no --rt-priority)"
    for bad in (0, 100, "50"):
        with pytest.raises(ConfigError, match=r"expected an integer 1\.\.99"):
            set_realtime(bad)  # type: ignore[arg-type]
    assert "real-time budget" in rt_budget()
