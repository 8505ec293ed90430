"""What one gateway costs per cycle, stage by stage, and what a design costs (``hil-fdi bench``).

The frames one gateway receives are made beforehand by the simulated FCC and ECUs, so only the
gateway is timed: decoding, alignment with the filter and decision, encoding of its own frames
and the Rerun recording. The figures are wall-clock times of this process; nothing here asserts
a limit on them. :func:`design_cost` times the deployed design of a whole system (its LMIs and
its verification) and the process's peak memory meanwhile.
"""

from __future__ import annotations

import resource
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import CommandFrame, PositionFrame
from gateway.bus.protocol import AgentState
from gateway.fdi.monitor import GatewayMonitor
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayNode
from gateway.sim.scenario import Signals
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

STAGES = ("decode", "align+filter+decide", "encode", "record")


@dataclass(frozen=True, slots=True)
class GatewayCost:
    """Seconds one gateway spent in each of :data:`STAGES` over ``cycles`` cycles."""

    agent_id: int
    cycles: int
    frames_in: int
    frames_out: int
    seconds: Mapping[str, float]

    @property
    def per_cycle(self) -> dict[str, float]:
        """Microseconds per cycle of each stage."""
        return {k: v / self.cycles * 1e6 for k, v in self.seconds.items()}

    @property
    def total(self) -> float:
        """Microseconds per cycle of all stages."""
        return sum(self.per_cycle.values())

    @property
    def frames_in_per_cycle(self) -> float:
        return self.frames_in / self.cycles

    @property
    def frames_out_per_cycle(self) -> float:
        return self.frames_out / self.cycles

    @property
    def frames_per_cycle(self) -> float:
        """Frames in and out per cycle: what the gateway's bus carries for it."""
        return self.frames_in_per_cycle + self.frames_out_per_cycle

    @property
    def sustained(self) -> float:
        """Frames per second the gateway keeps up with on one core."""
        return self.frames_per_cycle / (self.total * 1e-6)


def gateway_cost(
    system: SystemConfig,
    codec: FrameCodec,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    signals: Signals,
    cycles: int,
) -> GatewayCost:
    """Time the gateway of the first agent over the first ``cycles`` cycles of ``signals``.

    ``cycles`` is cut to the length of ``signals``.
    """
    from gateway.store.recording import GatewayRecorder  # noqa: PLC0415 (rerun: slow import)

    cycles = min(cycles, signals.cycles)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [
        ecu_for(codec, system.models[j], system.frame_period, signals) for j in system.agent_ids
    ]
    # Pre-generate the frames one gateway receives, so only the gateway is timed.
    frames: list[list[can.Message]] = []
    for k in range(cycles):
        cmd = fcc.command(k)
        frames.append([cmd, *[m for e in ecus for m in e.on_message(cmd)]])
    i = system.agent_ids[0]
    th = thresholds.gateways[i]
    with tempfile.TemporaryDirectory() as tmp:
        recorder = GatewayRecorder(
            i, designs[i].members, th.upper, th.lower, "bench", path=Path(tmp) / "bench.rrd"
        )
        monitor = GatewayMonitor(designs[i], th, thresholds.persistence, counters=codec.counters)
        node = GatewayNode(codec, monitor, recorder=recorder)
        cost = dict.fromkeys(STAGES, 0.0)
        clock = time.perf_counter
        sent = 0
        for batch in frames:
            for msg in batch:
                t0 = clock()
                frame = codec.decode(msg)
                t1 = clock()
                if isinstance(frame, CommandFrame):
                    reports = monitor.on_command(frame.cycle, frame.alive, frame.commands, 0.0)
                elif isinstance(frame, PositionFrame):
                    reports = monitor.on_position(
                        frame.agent, frame.cycle, frame.alive, frame.position, 0.0
                    )
                else:
                    reports = []
                t2 = clock()
                node.recorder = None
                out = node._emit(reports)  # the encode step alone
                t3 = clock()
                for r in reports:
                    recorder.add(r, monitor, node.counters)
                t4 = clock()
                sent += len(out)
                cost["decode"] += t1 - t0
                cost["align+filter+decide"] += t2 - t1
                cost["encode"] += t3 - t2
                cost["record"] += t4 - t3
        t0 = clock()
        recorder.close(compact=False)  # a per-cycle cost: the one-off rewrite is not one
        cost["record"] += clock() - t0
    return GatewayCost(i, cycles, sum(len(b) for b in frames), sent, cost)


@dataclass(frozen=True, slots=True)
class ArbiterCost:
    """Seconds the consensus arbiter spent on ``cycles`` SYNCs and the ``status_frames`` that
    came with them (one per gateway every ``status_every`` cycles, as the DBC's 10 ms);
    ``sent``: its FDI_Consensus frames."""

    cycles: int
    status_frames: int
    sent: int
    seconds: float

    @property
    def per_cycle(self) -> float:
        """Microseconds per SYNC, status frames included."""
        return self.seconds / self.cycles * 1e6


def arbiter_cost(
    system: SystemConfig, codec: FrameCodec, cycles: int, status_every: int = 10
) -> ArbiterCost:
    """Time :class:`ArbiterNode` over ``cycles`` SYNCs of the FCC (commands 0) and the status
    frames of every gateway (OK about each agent it monitors), made beforehand."""
    from gateway.fdi.consensus import Consensus  # noqa: PLC0415
    from gateway.runtime.arbiter import ArbiterNode  # noqa: PLC0415

    monitored = {i: system.topology.monitored(i) for i in system.agent_ids}
    zero = dict.fromkeys(system.agent_ids, 0.0)
    frames: list[list[can.Message]] = []
    alive = dict.fromkeys(system.agent_ids, 0)
    counters = codec.counters
    for k in range(cycles):
        counter = counters.cycle.wrap(k)
        batch = [codec.encode_command(counter, counters.alive.wrap(k), zero).message]
        if k % status_every == 0:
            for g, agents in monitored.items():
                ok = dict.fromkeys(agents, AgentState.OK)
                batch.append(codec.encode_status(g, counter, alive[g], ok).message)
                alive[g] = counters.alive.advance(alive[g])
        frames.append(batch)
    arbiter = ArbiterNode(codec, Consensus.of_topology(monitored, counters.cycle))
    clock = time.perf_counter
    t0 = clock()
    for batch in frames:
        for msg in batch:
            arbiter.on_message(msg)
    seconds = clock() - t0
    status = sum(len(b) - 1 for b in frames)
    return ArbiterCost(cycles, status, arbiter.sent, seconds)


@dataclass(frozen=True, slots=True)
class DesignCost:
    """Wall-clock seconds and peak memory of the deployed design of one system.

    ``peak_rss_mib`` is the process's peak resident set during the design (Linux: the high-water
    mark reset before it); where it cannot be reset it is the peak since the process started,
    and ``peak_since_start`` says so.
    """

    agents: int
    filter_states: int  # of the largest gateway filter
    lmi_seconds: float
    verify_seconds: float
    peak_rss_mib: float
    peak_since_start: bool
    accepted: bool

    @property
    def seconds(self) -> float:
        return self.lmi_seconds + self.verify_seconds


def design_cost(system: SystemConfig) -> DesignCost:
    """Design and verify every gateway of ``system`` (the deployed method), timing both parts."""
    from gateway.synthesis.methods import DiscreteSynthesis  # noqa: PLC0415 (cvxpy: slow import)

    reset = _reset_peak_rss()
    clock = time.perf_counter
    t0 = clock()
    blocks = DiscreteSynthesis.blocks(system)
    t1 = clock()
    outcomes = DiscreteSynthesis.gateways(system, blocks)
    t2 = clock()
    designs = [o.design for o in outcomes if o.design is not None]
    return DesignCost(
        agents=len(system.agent_ids),
        filter_states=max((d.n_states for d in designs), default=0),
        lmi_seconds=t1 - t0,
        verify_seconds=t2 - t1,
        peak_rss_mib=_peak_rss_mib(),
        peak_since_start=not reset,
        accepted=len(designs) == len(outcomes) and all(o.accepted for o in outcomes),
    )


def _reset_peak_rss() -> bool:
    """Reset this process's peak resident set (Linux ``clear_refs`` 5); ``False`` if not."""
    try:
        Path("/proc/self/clear_refs").write_text("5", encoding="ascii")
    except OSError:
        return False
    return True


def _peak_rss_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
