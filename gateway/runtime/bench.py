"""What one gateway costs per cycle, stage by stage, and what a design costs (``hil-fdi bench``).

The frames one gateway receives are made beforehand by the simulated FCC and ECUs, so only the
gateway is timed: decoding, alignment with the filter and decision, encoding of its own frames
and the Rerun recording. The figures are wall-clock times of this process; nothing here asserts
a limit on them. :func:`design_cost` times the deployed design of a whole system (its LMIs and
its verification) and the process's peak memory meanwhile. :func:`simulation_cost` times the
offline simulation in CPU seconds, one run and a batch of runs as calibration makes them.
:func:`bus_fanout` times the embedded bus against python-can's ``virtual`` on the same frames.
"""

from __future__ import annotations

import resource
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import can
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.embedded import EmbeddedBus
from gateway.bus.frames import CommandFrame, PositionFrame
from gateway.bus.protocol import AgentState
from gateway.fdi.monitor import GatewayMonitor
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.floors import (
    Batches,
    CycleFloor,
    DecodeFloor,
    Timing,
    cpu_time,
    decode_floor,
    reference_cycle,
)
from gateway.runtime.node import GatewayNode, GatewayRecorderLike
from gateway.sim.scenario import Scenario, Signals, generate
from gateway.sim.simulate import simulate
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

if TYPE_CHECKING:
    from gateway.bus.health import FrameCounters
    from gateway.fdi.monitor import CycleReport
    from gateway.fdi.telemetry import TimingSummary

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


def gateway_frames(
    system: SystemConfig, codec: FrameCodec, signals: Signals, cycles: int
) -> list[list[can.Message]]:
    """The frames of the first ``cycles`` cycles of ``signals`` (cut to its length), made by the
    simulated FCC and ECUs beforehand, so that only a gateway is timed: per cycle the SYNC,
    then each ECU's answer."""
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [
        ecu_for(codec, system.models[j], system.frame_period, signals) for j in system.agent_ids
    ]
    frames: list[list[can.Message]] = []
    for k in range(min(cycles, signals.cycles)):
        cmd = fcc.command(k)
        frames.append([cmd, *[m for e in ecus for m in e.on_message(cmd)]])
    return frames


@dataclass(frozen=True, slots=True)
class BusFanOut:
    """Each frame sent on one bus object and taken off by ``receivers`` others on its channel,
    in µs of CPU per frame: the embedded bus and python-can's ``virtual`` on the same frames."""

    receivers: int
    embedded: Timing  # per frame
    virtual: Timing  # per frame

    @property
    def ratio(self) -> float:
        """Embedded over virtual, best against best."""
        return self.embedded.best / self.virtual.best


def bus_fanout(frames: Sequence[can.Message], receivers: int, repeats: int) -> BusFanOut:
    """Time ``frames`` sent on one bus object and received by ``receivers`` others, unfiltered
    (as the embedded rig's gateways hear every frame), on each bus: the embedded one as
    :func:`gateway.runtime.node.run_embedded` opens it, and python-can's ``virtual``."""

    def timing(open_bus: Callable[[], can.BusABC]) -> Timing:
        buses = [open_bus() for _ in range(receivers + 1)]
        sender, others = buses[0], buses[1:]

        def work() -> None:
            for msg in frames:
                sender.send(msg)
                for bus in others:
                    if bus.recv(0) is None:
                        raise RuntimeError(f"bench: a frame sent on {sender} did not reach {bus}")

        try:
            return cpu_time(work, len(frames), repeats)
        finally:
            for bus in buses:
                bus.shutdown()

    embedded = timing(lambda: EmbeddedBus("hil-fdi-bench", None, preserve_timestamps=True))
    virtual = timing(
        lambda: can.Bus(
            "hil-fdi-bench", "virtual", receive_own_messages=False, preserve_timestamps=True
        )
    )
    return BusFanOut(receivers, embedded, virtual)


def gateway_cost(
    system: SystemConfig,
    codec: FrameCodec,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    frames: Batches,
) -> GatewayCost:
    """Time the gateway of the first agent over ``frames`` (:func:`gateway_frames`)."""
    from gateway.store.recording import GatewayRecorder  # noqa: PLC0415 (rerun: slow import)

    cycles = len(frames)
    i = system.agent_ids[0]
    th = thresholds.gateways[i]
    with tempfile.TemporaryDirectory() as tmp:
        recorder = GatewayRecorder(
            i,
            designs[i].members,
            th.upper,
            th.lower,
            "bench",
            path=Path(tmp) / "bench.rrd",
            cusum_limit=None if th.cusum is None else th.cusum.limit,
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


@dataclass(frozen=True, slots=True)
class SimulationCost:
    """CPU seconds of :func:`gateway.sim.simulate.simulate`, best of ``repeats``.

    ``single_seconds`` for one run of ``duration`` simulated seconds, ``batch_seconds`` for
    ``batch`` runs of it simulated together; ``first_call_seconds`` is the first, short call
    of the process (the compiled kernel's load from its cache, or its compilation).
    """

    duration: float
    batch: int
    repeats: int
    first_call_seconds: float
    single_seconds: float
    batch_seconds: float

    @property
    def single(self) -> float:
        """Simulated seconds per CPU second of one run (multiples of real time)."""
        return self.duration / self.single_seconds

    @property
    def batched(self) -> float:
        """Simulated seconds per CPU second of the batch (all its runs)."""
        return self.batch * self.duration / self.batch_seconds


def simulation_cost(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    scenario: Scenario,
    *,
    batch: int = 20,
    repeats: int = 3,
    seed_base: int = 1000,
) -> SimulationCost:
    """Time one run and ``batch`` runs of ``scenario`` with every plant and filter of ``system``.

    CPU time of this process (``time.process_time``): other load on the machine slows it less
    than the wall clock, but shared caches and cores still show.
    """
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}

    def signals(runs: int, duration: float) -> Signals:
        short = Scenario(
            name=scenario.name,
            duration=duration,
            faults=tuple(f for f in scenario.faults if f.onset < duration),
            commands=scenario.commands,
            admissible=scenario.admissible,
        )
        seeds = range(seed_base, seed_base + runs)
        return generate(short, system.agent_ids, system.frame_period, bounds, seeds)

    def best(s: Signals) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            simulate(system, designs, s)
            times.append(time.process_time() - t0)
        return min(times)

    t0 = time.process_time()
    simulate(system, designs, signals(1, 10 * system.frame_period))
    first = time.process_time() - t0
    return SimulationCost(
        duration=scenario.duration,
        batch=batch,
        repeats=repeats,
        first_call_seconds=first,
        single_seconds=best(signals(1, scenario.duration)),
        batch_seconds=best(signals(batch, scenario.duration)),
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


class _ResidualTap:
    """A recorder that keeps each cycle's residual (what the reference cycle is checked
    against), by cycle."""

    path: Path | None = None

    def __init__(self, cycles: int, members: int) -> None:
        self.residuals = np.full((cycles, members), np.nan)

    def add(self, report: CycleReport, monitor: GatewayMonitor, counters: FrameCounters) -> None:
        if 0 <= report.cycle < self.residuals.shape[0]:
            self.residuals[report.cycle] = report.residual

    def add_timing(self, cycle: int, timestamp: float, timing: TimingSummary) -> None:
        pass

    def close(self) -> str | None:
        return None


@dataclass(frozen=True, slots=True)
class CycleAgainstFloor:
    """One gateway's whole cycle (:meth:`GatewayNode.on_message` on every frame, recording to a
    file) against the hand-written reference cycle, and its codec against cantools."""

    agent_id: int
    frames_in: float  # per cycle
    product: Timing  # per cycle
    floor: CycleFloor  # per cycle
    decode: DecodeFloor  # per frame

    @property
    def ratio(self) -> float:
        """Product over floor, best against best."""
        return self.product.best / self.floor.timing.best


def cycle_against_floor(
    system: SystemConfig,
    codec: FrameCodec,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    frames: Batches,
    repeats: int = 3,
) -> CycleAgainstFloor:
    """Time the first agent's gateway, as it runs, on ``frames`` (:func:`gateway_frames`), and
    the floors (:mod:`gateway.runtime.floors`) on the same frames."""
    from gateway.store.recording import GatewayRecorder  # noqa: PLC0415 (rerun: slow import)

    i = system.agent_ids[0]
    design, th = designs[i], thresholds.gateways[i]
    flat = [m for batch in frames for m in batch]

    def node(recorder: GatewayRecorderLike) -> GatewayNode:
        monitor = GatewayMonitor(design, th, thresholds.persistence, counters=codec.counters)
        return GatewayNode(codec, monitor, recorder=recorder)

    tap = _ResidualTap(len(frames), len(design.members))
    checked = node(tap)
    for msg in flat:
        checked.on_message(msg)
    seconds = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            recorder = GatewayRecorder(
                i, design.members, th.upper, th.lower, "bench", path=Path(tmp) / f"{r}.rrd"
            )
            timed = node(recorder)
            t0 = time.process_time()
            for msg in flat:
                timed.on_message(msg)
            recorder.close(compact=False)  # the one-off rewrite is not a per-cycle cost
            seconds.append(time.process_time() - t0)
    floor = reference_cycle(
        codec.database, codec, design, th, thresholds.persistence, frames, tap.residuals, repeats
    )
    return CycleAgainstFloor(
        i,
        len(flat) / len(frames),
        Timing(len(frames), tuple(seconds)),
        floor,
        decode_floor(codec.database, codec, flat, repeats),
    )
