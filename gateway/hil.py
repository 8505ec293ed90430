"""A whole HIL run on the embedded bus: the FCC, one ECU per actuator, one gateway per agent.

Used by ``hil-fdi demo`` and the integration tests. The verdicts are read back from the status
frames on the bus (decoded like any other node would), not from the gateways' internals.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gateway.bus.codec import AgentState, FrameCodec
from gateway.evaluation import Outcome, outcomes
from gateway.models import FloatArray
from gateway.monitor import CYCLE_MODULO, GatewayMonitor, MonitorConfig
from gateway.runtime import GatewayNode, Listener, StatusObserver, run_embedded
from gateway.scenario import Scenario, Signals, generate
from gateway.synthesis.design import FilterDesign
from gateway.system import SystemConfig
from gateway.thresholds import Thresholds
from sim_ecus.nodes import EcuFaults, EcuNode, FccNode


@dataclass
class HilRun:
    """Everything a finished run leaves behind."""

    signals: Signals
    cycles: int
    gateways: dict[int, GatewayNode]
    ecus: dict[int, EcuNode]
    observer: StatusObserver
    recordings: list[Path] = field(default_factory=list)


def scenario_signals(system: SystemConfig, scenario: Scenario) -> Signals:
    """The one run of ``scenario`` (its own seed) that the rig's nodes play."""
    return generate(
        scenario,
        system.agent_ids,
        system.frame_period,
        {j: m.disturbance_bound for j, m in system.models.items()},
        [scenario.seed],
    )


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
) -> HilRun:
    """Run ``scenario`` (seed ``scenario.seed``) through every node on the virtual bus."""
    codec = codec or FrameCodec(agents=system.agent_ids)
    signals = scenario_signals(system, scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = {
        j: EcuNode(
            codec,
            system.models[j],
            system.frame_period,
            signals.d[:, 0, c],
            signals.f[:, 0, c],
            (ecu_faults or {}).get(j),
            jam=signals.jam[:, 0, c],
            sensor=signals.sensor[:, 0, c],
        )
        for c, j in enumerate(system.agent_ids)
    }
    gateways: dict[int, GatewayNode] = {}
    recordings: list[Path] = []
    for i in system.agent_ids:
        th = thresholds.gateways[i]
        recorder = None
        if record_dir is not None:
            from gateway.recording import GatewayRecorder  # noqa: PLC0415 (rerun: slow import)

            path = record_dir / f"gateway_{i}.rrd"
            recorder = GatewayRecorder(
                i, designs[i].members, th.upper, th.lower, recording_id, path=path
            )
            recordings.append(path)
        gateways[i] = GatewayNode(
            codec,
            GatewayMonitor(designs[i], th, thresholds.persistence, monitor),
            recorder=recorder,
        )
    observer = StatusObserver(codec)
    try:
        done = run_embedded(
            fcc,
            [observer, *ecus.values(), *gateways.values(), *listeners],
            channel,
            signals.cycles,
            progress,
        )
    finally:
        for g in gateways.values():
            g.close()
    return HilRun(signals, done, gateways, ecus, observer, recordings)


def status_history(observer: StatusObserver, agent_id: int, cycles: int) -> NDArray[np.int64]:
    """Per cycle, the states gateway ``agent_id`` last reported for agents 1..6 (-1: none yet).

    Status frames carry the 12-bit cycle counter; they arrive in order, so the counter is
    unwrapped by counting wraps. Between frames the last reported states hold.
    """
    history = np.full((cycles, 6), -1, dtype=np.int64)
    marks: list[tuple[int, list[int]]] = []
    last = -1
    base = 0
    for _, frame in observer.frames:
        if frame.agent != agent_id:
            continue
        cycle = base + frame.cycle
        if cycle < last:
            base += CYCLE_MODULO
            cycle += CYCLE_MODULO
        last = cycle
        marks.append((cycle, [int(frame.states[q]) for q in range(1, 7)]))
    for (start, states), nxt in zip(marks, [*marks[1:], (cycles, [])], strict=True):
        history[start : min(nxt[0], cycles)] = states
    return history


def bus_outcomes(
    observer: StatusObserver,
    signals: Signals,
    cycles: int,
    system: SystemConfig,
    scenario: Scenario,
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
    faulty = np.abs(signals.f[:cycles]) > 0
    return outcomes(t, alarm, members, faulty, system.agent_ids, scenario.fault_onsets())


__all__ = ["HilRun", "build_and_run", "bus_outcomes", "status_history"]
