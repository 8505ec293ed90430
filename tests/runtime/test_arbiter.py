"""The consensus arbiter on the bus: one gateway that lies changes no consolidated verdict.

The rig in one process (FCC, three ECUs, three gateways) plays a scenario written for this
test: a step on agent 1 at 2 s and a ramp on agent 3 from 3.5 s, agent 2 healthy. Gateway 1 is
made to lie (every status frame it sends says OK, or FAULT, about every agent); the arbiter's
``FDI_Consensus`` frames are decoded with cantools from the DBC.
"""

from __future__ import annotations

import can
import pytest
from status_tap import StatusTap

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import StatusFrame
from gateway.bus.protocol import AgentState
from gateway.fdi.consensus import Consensus
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.arbiter import ArbiterNode
from gateway.runtime.node import GatewayNode
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.runtime.soak import InProcessRig
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

SCENARIO = Scenario(
    "test-arbiter",
    duration=6.0,
    faults=(
        FaultSpec(1, "step", onset=2.0, size=0.3),
        FaultSpec(3, "ramp", onset=3.5, size=0.3, ramp_time=1.0),
    ),
    seed=7,
)
ONSET = {1: 2_000, 3: 3_500}  # cycles
ALL = {1: (1, 2, 3), 2: (1, 2, 3), 3: (1, 2, 3)}  # the paper's topology: each monitors all


class Liar:
    """Gateway ``node`` on the bus, except that each status frame it sends says ``state``
    about every agent it monitors (re-encoded: a lie that passes every E2E check)."""

    def __init__(self, node: GatewayNode, codec: FrameCodec, state: AgentState) -> None:
        self.node, self.codec, self.state = node, codec, state
        self.agent = node.monitor.agent_id
        self._id = codec.frame_id("status", self.agent)

    def on_message(self, msg: can.Message) -> list[can.Message]:
        out = []
        for m in self.node.on_message(msg):
            if m.arbitration_id == self._id:
                frame = self.codec.decode(m)
                assert isinstance(frame, StatusFrame)
                lie = dict.fromkeys(self.node.monitor.members, self.state)
                out.append(
                    self.codec.encode_status(self.agent, frame.cycle, frame.alive, lie).message
                )
            else:
                out.append(m)
        return out


def _run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    lie: AgentState | None,
) -> tuple[StatusTap, ArbiterNode]:
    codec = FrameCodec(agents=system.agent_ids)
    signals = scenario_signals(system, SCENARIO)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [ecu_for(codec, system.models[j], system.frame_period, signals) for j in fcc.agent_ids]
    gateways: list[GatewayNode | Liar] = [
        make_gateway_node(i, designs, thresholds, codec) for i in system.agent_ids
    ]
    if lie is not None:
        gateways[0] = Liar(gateways[0], codec, lie)  # type: ignore[arg-type]
    monitored = {i: system.topology.monitored(i) for i in system.agent_ids}
    arbiter = ArbiterNode(codec, Consensus.of_topology(monitored, codec.counters.cycle))
    tap = StatusTap()
    rig = InProcessRig(fcc, [*ecus, *gateways, arbiter, tap], system.frame_period)
    rig.run(signals.cycles)
    return tap, arbiter


@pytest.fixture(scope="module")
def runs(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> dict[str, tuple[StatusTap, ArbiterNode]]:
    return {
        name: _run(system, designs, thresholds, lie)
        for name, lie in (("honest", None), ("ok", AgentState.OK), ("fault", AgentState.FAULT))
    }


def _fault_onsets(tap: StatusTap, agent: int) -> list[int]:
    """Cycles at which the consolidated verdict about ``agent`` went to FAULT."""
    onsets, before = [], None
    for cycle, state, _, _ in tap.consensus(agent):
        if state == "FAULT" and before != "FAULT":
            onsets.append(cycle)
        before = state
    return onsets


def test_the_honest_rig_is_consolidated_as_its_gateways_say(
    runs: dict[str, tuple[StatusTap, ArbiterNode]],
) -> None:
    tap, arbiter = runs["honest"]
    assert arbiter.bad == 0 and arbiter.sent > 600  # every 10 cycles, and on each change
    for agent in (1, 3):
        onsets = _fault_onsets(tap, agent)
        # One FAULT, after the onset, when the second of the three gateways said so: decided
        # on the SYNC after its status frame.
        second = sorted(
            next(k for k, s in tap.states(g, agent) if s == "FAULT") for g in (1, 2, 3)
        )[1]
        assert onsets == [second + 1] and second >= ONSET[agent], (agent, onsets)
    assert _fault_onsets(tap, 2) == []
    assert all(d == 0 and s == 0 for _, _, d, s in tap.consensus(1))


@pytest.mark.parametrize("lie", ["ok", "fault"])
def test_one_gateway_that_lies_changes_no_consolidated_verdict(
    runs: dict[str, tuple[StatusTap, ArbiterNode]], lie: str
) -> None:
    honest, _ = runs["honest"]
    tap, arbiter = runs[lie]
    for agent in (1, 2, 3):
        assert _fault_onsets(tap, agent) == _fault_onsets(honest, agent), (lie, agent)
        final = tap.consensus(agent)[-1][1]
        assert final == honest.consensus(agent)[-1][1], (lie, agent)
    # The liar is named: it contradicts a consolidated verdict about some agent.
    assert any(d == 0b001 for _, _, d, _ in tap.consensus(1)), lie
    assert any("gateway 1: disagrees" in e for e in arbiter.events), lie


def test_a_forged_sync_or_status_frame_moves_nothing() -> None:
    """CRC-valid frames out of sequence: a SYNC 1,000 cycles ahead (it would make every
    gateway silent for a second) and a status frame of gateway 1 saying FAULT about every
    agent for a cycle the SYNCs have not reached. Both refused; the consensus stays OK."""
    codec = FrameCodec()
    arbiter = ArbiterNode(codec, Consensus.of_topology(ALL, codec.counters.cycle))
    ok = dict.fromkeys((1, 2, 3), AgentState.OK)
    sent: list[can.Message] = []

    def cycle(k: int) -> None:
        sent.extend(
            arbiter.on_message(codec.encode_command(k, k % 16, dict.fromkeys(ok, 0.0)).message)
        )
        for g in (1, 2, 3):
            arbiter.on_message(codec.encode_status(g, k, k % 16, ok).message)

    for k in range(20):
        cycle(k)
    arbiter.on_message(codec.encode_command(1_020, 5, dict.fromkeys(ok, 0.0)).message)
    lie = dict.fromkeys((1, 2, 3), AgentState.FAULT)
    arbiter.on_message(codec.encode_status(1, 500, 3, lie).message)
    for k in range(20, 80):
        cycle(k)
    assert arbiter.sync_check.refused == 1 and arbiter.refused == 1
    now = arbiter.consensus.decide()
    assert now.cycle == 79 and now.states == ok and not now.silent and not now.disagreeing
    assert len(sent) == 8  # every 10 SYNCs from cycle 1: nothing changed
    decoded = [codec.decode(m) for m in sent]
    assert all(f.states[j] is AgentState.OK for f in decoded for j in (1, 2, 3))  # type: ignore[union-attr]
    assert all(f.silent == 0 and f.disagreeing == 0 for f in decoded)  # type: ignore[union-attr]
    assert any("SYNC refused: counter 1020" in e for e in arbiter.events)
