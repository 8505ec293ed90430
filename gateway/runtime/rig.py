"""A whole HIL run on the embedded bus: the FCC, one ECU per actuator, one gateway per agent.

Used by ``hil-fdi demo`` and the integration tests. The verdicts are read back from the status
frames on the bus (decoded like any other node would), not from the gateways' internals.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gateway.bus.codec import FrameCodec
from gateway.bus.embedded import INTERFACE as EMBEDDED_INTERFACE
from gateway.bus.generate import system_codec
from gateway.bus.protocol import AgentState
from gateway.fdi.monitor import GatewayMonitor, MonitorConfig
from gateway.fdi.thresholds import Thresholds
from gateway.model.agents import FloatArray
from gateway.model.system import SystemConfig
from gateway.runtime.node import (
    Clock,
    FrameLog,
    GatewayNode,
    Listener,
    StatusObserver,
    run_embedded,
)
from gateway.sim.bus_faults import BusJitter, JitterCounts, RuleCounts
from gateway.sim.outcome import Outcome, outcomes
from gateway.sim.scenario import Scenario, Signals, generate
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuFaults, EcuNode, FccNode, ecu_for


@dataclass
class HilRun:
    """Everything a finished run leaves behind."""

    signals: Signals
    cycles: int
    gateways: dict[int, GatewayNode]
    ecus: dict[int, EcuNode]
    observer: StatusObserver
    recordings: list[Path] = field(default_factory=list)
    jitter: JitterCounts | None = None  # what the jitter injector did (``build_and_run(jitter=)``)
    bus_faults: tuple[RuleCounts, ...] = ()  # what each of the scenario's bus faults did


def scenario_signals(system: SystemConfig, scenario: Scenario) -> Signals:
    """The one run of ``scenario`` (its own seed) that the rig's nodes play."""
    return generate(
        scenario,
        system.agent_ids,
        system.frame_period,
        {j: m.disturbance_bound for j, m in system.models.items()},
        [scenario.seed],
    )


def make_gateway_node(
    agent_id: int,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    codec: FrameCodec,
    *,
    monitor: MonitorConfig | None = None,
    record_dir: Path | None = None,
    recording_id: str = "hil",
    connect: str | None = None,
    clock: Clock = time.monotonic,
) -> GatewayNode:
    """The gateway of ``agent_id`` (its monitor, and a recorder when asked), as every mode runs it.

    Live and replayed gateways are built here, so they are the same code with the same
    parameters. The recording goes to ``record_dir/gateway_<agent_id>.rrd`` and/or a viewer
    at ``connect``.
    """
    th = thresholds.gateways[agent_id]
    recorder = None
    if record_dir is not None or connect is not None:
        from gateway.store.recording import GatewayRecorder  # noqa: PLC0415 (rerun: slow import)

        recorder = GatewayRecorder(
            agent_id,
            designs[agent_id].members,
            th.upper,
            th.lower,
            recording_id,
            path=None if record_dir is None else recording_path(record_dir, agent_id),
            connect=connect,
            run={i: d.members for i, d in designs.items()},
            cusum_limit=None if th.cusum is None else th.cusum.limit,
        )
    return GatewayNode(
        codec,
        GatewayMonitor(
            designs[agent_id], th, thresholds.persistence, monitor, counters=codec.counters
        ),
        recorder=recorder,
        clock=clock,
    )


def recording_path(record_dir: Path, agent_id: int) -> Path:
    return record_dir / f"gateway_{agent_id}.rrd"


def build_and_run(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    *,
    monitor: MonitorConfig | None = None,
    ecu_faults: Mapping[int, EcuFaults] | None = None,
    record_dir: Path | None = None,
    recording_id: str = "hil",
    channel: str = "hil-fdi",
    progress: Callable[[int, int], None] | None = None,
    codec: FrameCodec | None = None,
    listeners: Sequence[Listener] = (),
    log: FrameLog | None = None,
    jitter: BusJitter | None = None,
    stop: threading.Event | None = None,
    connect: str | None = None,
    interface: str = EMBEDDED_INTERFACE,
    start_time: float | None = None,
) -> HilRun:
    """Run ``scenario`` (seed ``scenario.seed``) through every node on the embedded bus.

    ``interface`` and ``start_time`` go to :func:`gateway.runtime.node.run_embedded` (python-can's
    ``virtual`` bus instead of the zero-copy one; the bus clock's start, default the wall clock).

    ``stop`` set: the run ends after the cycle under way (:attr:`HilRun.cycles` says how many
    ran); the recordings are closed as at the end.

    ``log`` is given every frame on the bus, in the order every node sees them; ``jitter``
    delays and drops position frames, and its counts are in :attr:`HilRun.jitter`; the
    scenario's ``bus_faults`` act on the bus's frames, and what each did is in
    :attr:`HilRun.bus_faults` (see :func:`gateway.runtime.node.run_embedded`).
    """
    codec = codec or system_codec(system)
    signals = scenario_signals(system, scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = {
        j: ecu_for(codec, system.models[j], system.frame_period, signals, (ecu_faults or {}).get(j))
        for j in system.agent_ids
    }
    gateways = {
        i: make_gateway_node(
            i,
            designs,
            thresholds,
            codec,
            monitor=monitor,
            record_dir=record_dir,
            recording_id=recording_id,
            connect=connect,
        )
        for i in system.agent_ids
    }
    recordings = [
        g.recorder.path
        for g in gateways.values()
        if g.recorder is not None and g.recorder.path is not None
    ]
    observer = StatusObserver(codec)
    try:
        result = run_embedded(
            fcc,
            [observer, *ecus.values(), *gateways.values(), *listeners],
            channel,
            signals.cycles,
            progress,
            log=log,
            period=system.frame_period,
            jitter=jitter,
            stop=stop,
            bus_faults=scenario.bus_faults,
            interface=interface,
            start_time=start_time,
        )
    finally:
        for g in gateways.values():
            g.close()
    return HilRun(
        signals,
        result.cycles,
        gateways,
        ecus,
        observer,
        recordings,
        result.jitter,
        result.bus_faults,
    )


def status_marks(observer: StatusObserver, agent_id: int) -> list[tuple[int, list[int]]]:
    """(cycle, states of agents 1..n) of every status frame of gateway ``agent_id``, in order.

    ``n`` is the highest agent id of the codec; an agent without a slot in the frame (one the
    gateway does not monitor) is ``NOT_MONITORED``. Status frames carry the wrapping cycle
    counter; they arrive in order, so each is unwrapped next to the one before it (the first
    is taken as it is).
    """
    marks: list[tuple[int, list[int]]] = []
    agents = range(1, max(observer.codec.agents) + 1)
    absent = AgentState.NOT_MONITORED
    cycle_counter = observer.codec.counters.cycle
    last: int | None = None
    for _, frame in observer.frames:
        if frame.agent != agent_id:
            continue
        cycle = cycle_counter.unwrap(frame.cycle, last)
        last = cycle
        marks.append((cycle, [int(frame.states.get(q, absent)) for q in agents]))
    return marks


def status_history(observer: StatusObserver, agent_id: int, cycles: int) -> NDArray[np.int64]:
    """Per cycle, the states gateway ``agent_id`` last reported for agents 1..n (-1: none yet;
    column ``j - 1`` is agent ``j``).

    Between frames the last reported states hold (see :func:`status_marks`).
    """
    history = np.full((cycles, max(observer.codec.agents)), -1, dtype=np.int64)
    marks = status_marks(observer, agent_id)
    for (start, states), nxt in zip(marks, [*marks[1:], (cycles, [])], strict=True):
        history[start : min(nxt[0], cycles)] = states
    return history


def state_transitions(
    observer: StatusObserver, agent_id: int, monitored: int
) -> list[tuple[int, AgentState]]:
    """(cycle, state) each time gateway ``agent_id``'s status frames change their verdict about
    agent ``monitored`` (the first frame counts as a change)."""
    changes: list[tuple[int, AgentState]] = []
    for cycle, states in status_marks(observer, agent_id):
        state = AgentState(states[monitored - 1])
        if not changes or changes[-1][1] is not state:
            changes.append((cycle, state))
    return changes


def bus_outcomes(
    observer: StatusObserver,
    signals: Signals,
    cycles: int,
    system: SystemConfig,
) -> list[Outcome]:
    """Detection rows computed from the status frames read off the bus."""
    t: FloatArray = np.arange(cycles, dtype=np.float64) * system.frame_period
    alarm: dict[int, NDArray[np.bool_]] = {}
    members: dict[int, tuple[int, ...]] = {}
    for i in system.agent_ids:
        history = status_history(observer, i, cycles)
        members[i] = system.topology.monitored(i)
        alarm[i] = np.stack([history[:, j - 1] == AgentState.FAULT for j in members[i]], axis=-1)[
            :, None, :
        ]
    return outcomes(t, alarm, members, signals.faulty[:cycles], system.agent_ids)


__all__ = [
    "HilRun",
    "build_and_run",
    "bus_outcomes",
    "make_gateway_node",
    "state_transitions",
    "status_history",
    "status_marks",
]
