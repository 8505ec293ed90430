"""What the embedded demo and the replay of its log cost (``hil-fdi bench``): CPU seconds of
this process for ``hil-fdi demo``'s run on the embedded bus (every node, the recordings written
and compacted) and for ``hil-fdi replay`` of its bus log (three gateways, recording), in
multiples of real time."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can

from gateway.bus.generate import system_codec
from gateway.fdi.thresholds import Thresholds
from gateway.logs.replay import replay
from gateway.model.system import SystemConfig
from gateway.runtime.floors import Timing
from gateway.runtime.rig import build_and_run, make_gateway_node
from gateway.sim.scenario import Scenario
from gateway.synthesis.design import FilterDesign


@dataclass(frozen=True, slots=True)
class RigCost:
    """The embedded demo and the replay of its log, in CPU seconds, over ``cycles`` cycles of
    ``period``: how many times real time each runs (one core)."""

    cycles: int
    period: float
    frames: int  # on the bus (the log replayed)
    demo: Timing  # build_and_run: set-up, the loop, the recordings closed (compacted)
    replay: Timing  # three gateways fed the log, recording as replay does

    @property
    def simulated(self) -> float:
        """Seconds of bus time run."""
        return self.cycles * self.period

    def times_real_time(self, timing: Timing) -> tuple[float, float]:
        """Bus seconds per CPU second: of the best and of the median repeat."""
        per_cycle = self.period * 1e6
        return per_cycle / timing.best, per_cycle / timing.median


def shortened(scenario: Scenario, seconds: float | None) -> Scenario:
    """``scenario`` cut to its first ``seconds`` (None: whole), without the faults that begin
    later."""
    if seconds is None or seconds >= scenario.duration:
        return scenario
    faults = tuple(f for f in scenario.faults if f.onset < seconds)
    return dataclasses.replace(scenario, duration=seconds, faults=faults)


def rig_cost(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    repeats: int = 1,
) -> RigCost:
    """Time ``hil-fdi demo``'s embedded run of ``scenario`` (every node, recordings to files)
    and ``hil-fdi replay`` of its bus log (three gateways recording)."""

    codec = system_codec(system)
    demo, again = [], []
    log: list[can.Message] = []
    cycles = 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            log = []
            t0 = time.process_time()
            run = build_and_run(
                system,
                designs,
                thresholds,
                scenario,
                record_dir=Path(tmp) / f"demo{r}",
                codec=codec,
                log=log.append,
            )
            demo.append(time.process_time() - t0)
            cycles = run.cycles
            for msg in log:
                msg.is_rx = True
            t0 = time.process_time()
            nodes = {
                i: make_gateway_node(
                    i, designs, thresholds, codec, record_dir=Path(tmp) / f"replay{r}"
                )
                for i in system.agent_ids
            }
            replay(log, nodes, codec, period=system.frame_period)
            for node in nodes.values():
                node.close()
            again.append(time.process_time() - t0)
    return RigCost(
        cycles,
        system.frame_period,
        len(log),
        Timing(cycles, tuple(demo)),
        Timing(cycles, tuple(again)),
    )
