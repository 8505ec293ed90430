"""Gaps of 1 to 10,000 cycles and joins mid-run, at node level: 0 false FAULT.

At monitor level this is ``tests/fdi/test_recovery.py`` (gaps of 1..10,000 cycles, joins at
any cycle). Here whole :class:`GatewayNode` s on the in-process rig (FCC, three ECUs, frames
made by the nodes and the codec) miss every frame of a window, as a gateway does whose
receive buffer overflowed or that was stopped: gaps of :data:`GAPS` cycles from cycle
:data:`GAP_FROM`, and gateways that start at cycles :data:`JOINS`. Their GW_Status frames are
decoded with cantools (``status_tap``). Figures (printed): FAULT verdicts (0 required), and
that each is OK again at the end.
"""

from __future__ import annotations

import can
from runtime.status_tap import StatusTap

from gateway.bus.codec import FrameCodec
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayNode
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.runtime.soak import InProcessRig, fault_free
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuGroup, FccNode, ecu_for

GAP_FROM = 2_000
GAPS = (1, 2, 10, 100, 1_000, 4_095, 4_096, 4_097, 10_000)
JOINS = (1, 777, 4_096, 9_001)
CYCLES = GAP_FROM + max(GAPS) + 2_000


class Deaf:
    """A gateway that misses every frame of cycles ``start <= k < start + length``; its
    status frames go to its own tap, not to the bus (several gateways share an agent here)."""

    def __init__(self, node: GatewayNode, start: int, length: int, label: str) -> None:
        self.node = node
        self.start = start
        self.length = length
        self.label = label
        self.tap = StatusTap()
        self.rig: InProcessRig | None = None

    def on_message(self, msg: can.Message) -> list[can.Message]:
        assert self.rig is not None
        if self.start <= self.rig.cycles < self.start + self.length:
            return []
        for out in self.node.on_message(msg):
            self.tap.on_message(out)
        return []


def test_gateways_that_miss_up_to_10000_cycles_or_join_mid_run_raise_no_fault(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    T = system.frame_period
    signals = scenario_signals(system, fault_free(load_scenario(), CYCLES * T, 4242))
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = EcuGroup([ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids])
    agents = system.agent_ids
    deaf = [
        Deaf(make_gateway_node(agents[n % 3], designs, thresholds, codec), GAP_FROM, k, f"gap {k}")
        for n, k in enumerate(GAPS)
    ] + [
        Deaf(make_gateway_node(agents[n % 3], designs, thresholds, codec), 0, k, f"join at {k}")
        for n, k in enumerate(JOINS)
    ]
    rig = InProcessRig(fcc, [ecus, *deaf], T, start=50.0)
    for d in deaf:
        d.rig = rig
    rig.run(CYCLES)
    lines = []
    for d in deaf:
        agent = d.node.agent
        states = {j: d.tap.states(agent, j) for j in d.node.monitor.members}
        faults = sum(s == "FAULT" for h in states.values() for _, s in h)
        last = {j: h[-1][1] for j, h in states.items()}
        lines.append(f"{d.label} (gateway {agent}): FAULT {faults}, at the end {last}")
        assert faults == 0, d.label
        assert set(last.values()) == {"OK"}, (d.label, last)
        d.node.close()
    print("\n" + "\n".join(lines))
