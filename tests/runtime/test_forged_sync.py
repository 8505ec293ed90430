"""A forged SYNC on the bus: one CRC-valid ``FCC_Command`` whose cycle counter is far ahead.

It used to move every gateway's SYNC at once (the gateway closed ~2,000 phantom cycles in one
call, then took the real SYNCs for late ones and sent no GW_Status for 2 s) and every ECU's
(it applied the forged command and ignored the real ones after it). Both now refuse it: the
SYNC's sequence check (:class:`gateway.bus.e2e.SequenceReceiver`).
"""

from __future__ import annotations

import can
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import StatusFrame
from gateway.bus.protocol import AgentState
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.sim.scenario import Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

T = 1e-3
CYCLES = 1_500
FORGED_AT = 1_000  # after the 200-cycle warm-up
AHEAD = 2_047  # the farthest ahead a 12-bit counter can be and still unwrap forward


def test_a_forged_sync_moves_neither_the_gateways_nor_the_ecus(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    nodes = {j: make_gateway_node(j, designs, thresholds, codec) for j in system.agent_ids}
    signals = scenario_signals(system, Scenario("forged", duration=CYCLES * T, seed=4))
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = {j: ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids}
    counters = codec.counters
    forged = codec.encode_command(
        counters.cycle.wrap(FORGED_AT + AHEAD),
        counters.alive.wrap(FORGED_AT + AHEAD),
        {j: 1.0 for j in system.agent_ids},
    ).message
    status: dict[int, list[StatusFrame]] = {j: [] for j in nodes}
    answered = dict.fromkeys(ecus, 0)

    def deliver(msg: can.Message) -> None:
        """``msg`` to every node, and what they send to every node after it (bus order)."""
        queue = [msg]
        while queue:
            frame = queue.pop(0)
            for j, ecu in ecus.items():
                out = ecu.on_message(frame)
                answered[j] += len(out)
                queue += out
            for node in nodes.values():
                for sent in node.on_message(frame):
                    decoded = codec.decode(sent)
                    if isinstance(decoded, StatusFrame):
                        status[decoded.agent].append(decoded)

    for k in range(CYCLES):
        command = fcc.command(k)
        command.timestamp = 10.0 + k * T
        deliver(command)
        if k == FORGED_AT:
            forged.timestamp = command.timestamp + 0.2e-3
            deliver(forged)

    assert answered == dict.fromkeys(ecus, CYCLES)  # every real command, not the forged one
    for j, ecu in ecus.items():
        assert ecu.sync_check.refused == 1, j
        assert ecu.cycle == CYCLES - 1, j
    for j, node in nodes.items():
        monitor = node.monitor
        assert monitor.processed == CYCLES, j  # no phantom cycle
        assert monitor.health[0].counter_jumps == 1, j
        assert monitor.health[0].late == 0, j  # the real SYNCs after it were taken
        cycles = np.array([counters.cycle.unwrap(f.cycle, 0) for f in status[j]])
        # GW_Status every 10 ms through the forged frame (the cycle counter of 12 bits does
        # not wrap in this run)
        assert np.diff(cycles).max() <= 10, j
        assert cycles[-1] >= CYCLES - 11, j
        assert not any(AgentState.FAULT in f.states.values() for f in status[j]), j
        assert all(s is AgentState.OK for s in monitor.states), j
        assert any("SYNC refused" in e for e in node.events), j
        node.close()
