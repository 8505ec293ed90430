"""Several gateways in one process (``hil-fdi gateway --agent 1 2 3``): each frame decoded once,
every gateway deciding and sending as it would alone."""

from __future__ import annotations

import copy

import can
import pytest

from gateway.bus.codec import FrameCodec
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayGroup, GatewayNode
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

T = 1e-3
CYCLES = 1_500


def _frames(system: SystemConfig, codec: FrameCodec) -> list[can.Message]:
    """The loop's frames of a run with a fault on agent 3 at 0.8 s, one SYNC lost, a position
    frame with a broken CRC and one on an id no gateway knows."""
    scenario = Scenario(
        "group",
        duration=CYCLES * T,
        seed=7,
        faults=(FaultSpec(agent=3, kind="step", onset=0.8, size=0.3),),
    )
    signals = scenario_signals(system, scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids]
    frames: list[can.Message] = []
    for k in range(CYCLES):
        command = fcc.command(k)
        command.timestamp = k * T
        answers = [m for e in ecus for m in e.on_message(command)]
        if k != 400:
            frames.append(command)
        for m in answers:
            m.timestamp = k * T + 2e-4
        if k == 600:
            broken = copy.copy(answers[1])
            broken.data = bytearray(broken.data)
            broken.data[-1] ^= 0xFF
            answers[1] = broken
        frames += answers
        if k == 700:
            frames.append(can.Message(arbitration_id=0x7AB, data=b"\x00", timestamp=k * T))
    return frames


def _sent(outputs: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in outputs]


def test_a_group_sends_what_each_gateway_sends_alone(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    frames = _frames(system, codec)

    def gateways() -> list[GatewayNode]:
        return [make_gateway_node(i, designs, thresholds, codec) for i in system.agent_ids]

    alone = gateways()
    expected = {g.agent: _sent([o for m in frames for o in g.on_message(m)]) for g in alone}
    grouped = gateways()
    group = GatewayGroup(grouped)
    out = _sent([o for m in frames for o in group.on_message(m)])
    status_ids = {codec.frame_id("status", i): i for i in system.agent_ids}
    residual_ids = {codec.frame_id("residual", i): i for i in system.agent_ids}
    owner = status_ids | residual_ids
    for g in grouped:
        mine = [f for f in out if owner[f[0]] == g.agent]
        assert mine == expected[g.agent], g.agent
        # The run had something to decide: agent 3's fault, the lost SYNC, the broken frame.
        assert g.counters.bad == alone[g.agent - 1].counters.bad
        assert g.monitor.health[0].missing == 1, g.agent
        assert any("agent 3: OK -> FAULT" in e for e in g.events), g.agent
    assert sum(g.counters.bad.get("crc", 0) for g in grouped) >= 1
    assert group.last_activity == max(g.last_activity or 0.0 for g in grouped)
    assert not any(group.on_idle(0.0, 0.05, 0.01))  # the FCC is not lost at t = 0


def test_a_group_needs_gateways_on_one_codec(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    a = make_gateway_node(1, designs, thresholds, FrameCodec(agents=system.agent_ids))
    b = make_gateway_node(2, designs, thresholds, FrameCodec(agents=system.agent_ids))
    with pytest.raises(ValueError, match="sharing one codec"):
        GatewayGroup([a, b])
    with pytest.raises(ValueError, match="one or more"):
        GatewayGroup([])
