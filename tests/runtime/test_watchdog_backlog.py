"""The gateway's SYNC watchdog on a host that holds the gateway back: SYNCs that wait in its
receive queue are not a lost FCC; a silent FCC still is."""

from __future__ import annotations

import threading
import time

import can

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import StatusFrame
from gateway.bus.protocol import AgentState
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.node import run_node
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.sim.scenario import Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

T = 1e-3
CYCLES = 300
STALL_AT = 100  # the frame before which the gateway is held back
STALL = 0.15  # s, three times the 50 ms SYNC timeout
QUIET = 0.3  # s of an empty queue after the last frame before the test stops the node


class _QueuedBus(can.BusABC):  # type: ignore[misc]
    """Frames already queued, as in a receive buffer; taking frame ``STALL_AT`` stalls the
    taker for ``STALL`` s first (the scheduler held it back while they waited). Once the queue
    has been empty for ``QUIET`` s, ``stop`` is set."""

    def __init__(self, frames: list[can.Message], stop: threading.Event) -> None:
        super().__init__(channel="queued")
        self.frames = list(reversed(frames))
        self.taken = 0
        self.sent: list[can.Message] = []
        self.stop = stop
        self.empty_since: float | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.frames:
            if self.taken == STALL_AT:
                time.sleep(STALL)
            self.taken += 1
            return self.frames.pop(), False
        now = time.monotonic()
        self.empty_since = self.empty_since or now
        if now - self.empty_since > QUIET:
            self.stop.set()
        time.sleep(min(timeout or 0.0, 0.005))
        return None, False


def test_a_gateway_held_back_takes_its_queued_syncs_before_judging_the_fcc_lost(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    signals = scenario_signals(system, Scenario("backlog", duration=CYCLES * T, seed=3))
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids]
    frames = []
    for k in range(CYCLES):
        command = fcc.command(k)
        frames += [command, *[m for e in ecus for m in e.on_message(command)]]
    gateway = make_gateway_node(1, designs, thresholds, codec)
    stop = threading.Event()
    bus = _QueuedBus(frames, stop)
    try:
        run_node(bus, gateway, stop, period=T, nap=0.3 * T)
    finally:
        bus.shutdown()
    assert bus.taken == len(frames)
    statuses = [f for m in bus.sent if isinstance(f := codec.decode(m), StatusFrame)]
    lost = [f.cycle for f in statuses if f.states[1] is AgentState.COMM_LOST]
    # The FCC went silent after the last SYNC, and only then: COMM_LOST with the last cycle's
    # counter, every 10 ms of the quiet, none during the stall (cycle ~25 of a 4.6-frame cycle).
    assert lost, "the watchdog never called the silent FCC lost"
    assert set(lost) == {CYCLES - 1}, sorted(set(lost))
    told = [e for e in gateway.events if "FCC lost" in e]
    assert len(told) == 1, told
    assert not [e for e in gateway.events if "re-synchronising" in e]
