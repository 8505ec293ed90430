"""Offline simulation of the whole multi-agent system, vectorised over runs.

The plants are the ECUs' exact discrete models (:class:`gateway.model.plant.ActuatorPlant`),
positions are quantised as the bus carries them, each gateway forms its ``z_i`` and runs its
:class:`gateway.fdi.filter.ResidualFilter`: the same code that runs live, stepped for all runs at
once (one Python loop over cycles, matrix products over runs).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from gateway.fdi.filter import ResidualFilter
from gateway.model.agents import FloatArray
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.model.topology import relative_output_map
from gateway.sim.scenario import Signals
from gateway.synthesis.design import FilterDesign

Progress = Callable[[int, int], None]


@dataclass(frozen=True, slots=True)
class SimulationResult:
    """Positions ``(cycles, runs, agents)`` and residuals per gateway ``(cycles, runs, m)``."""

    signals: Signals
    positions: FloatArray
    saturated: int
    residuals: Mapping[int, FloatArray]
    members: Mapping[int, tuple[int, ...]]


def simulate(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    signals: Signals,
    progress: Progress | None = None,
) -> SimulationResult:
    """Run every agent's plant and every gateway's filter over ``signals``."""
    ids = signals.agent_ids
    runs = signals.runs
    plants = {j: ActuatorPlant(system.models[j], system.frame_period, runs) for j in ids}
    filters = {i: ResidualFilter(designs[i], runs) for i in designs}
    columns = {i: [ids.index(j) for j in designs[i].members] for i in designs}
    z_maps = {i: relative_output_map(len(designs[i].members)).T for i in designs}
    cycles = signals.cycles
    positions = np.zeros((cycles, runs, len(ids)))
    residuals = {i: np.zeros((cycles, runs, len(designs[i].members))) for i in designs}
    saturated = 0
    every = max(cycles // 100, 1)
    for k in range(cycles):
        for c, j in enumerate(ids):
            y = plants[j].step(
                signals.u[k, :, c], signals.d[k, :, c], signals.f[k, :, c], signals.jam[k, :, c]
            )
            # A sensor bias is on the measurement only: after the plant, before quantisation.
            y_bus, sat = plants[j].quantise(y + signals.sensor[k, :, c])
            positions[k, :, c] = y_bus
            saturated += int(sat.sum())
        for i, filt in filters.items():
            y_members = positions[k][:, columns[i]]
            z = y_members @ z_maps[i]
            residuals[i][k] = filt.step(z, signals.u[k][:, columns[i]])
        if progress is not None and (k % every == 0 or k == cycles - 1):
            progress(k + 1, cycles)
    for a in (positions, *residuals.values()):
        a.setflags(write=False)
    return SimulationResult(
        signals=signals,
        positions=positions,
        saturated=saturated,
        residuals=residuals,
        members={i: designs[i].members for i in designs},
    )
