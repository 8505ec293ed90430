"""Offline simulation of the whole multi-agent system, vectorised over runs.

The plants are the ECUs' exact discrete models (:class:`gateway.model.plant.ActuatorPlant`),
positions are quantised as the bus carries them, each gateway forms its ``z_i`` and runs its
:class:`gateway.fdi.filter.ResidualFilter`: the same models and filters that run live, their
recursion compiled (:mod:`gateway.sim.kernel`) and run for all runs at once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from gateway.fdi.filter import ResidualFilter
from gateway.model.agents import FloatArray
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.model.topology import relative_output_map
from gateway.sim.scenario import Signals
from gateway.synthesis.design import FilterDesign

Progress = Callable[[int, int], None]
T = TypeVar("T", bound=np.generic)


@dataclass(frozen=True, slots=True)
class SimulationResult:
    """Positions ``(cycles, runs, agents)`` and residuals per gateway ``(cycles, runs, m)``."""

    signals: Signals
    positions: FloatArray
    saturated: int
    residuals: Mapping[int, FloatArray]
    members: Mapping[int, tuple[int, ...]]


def _read_only(a: NDArray[T]) -> NDArray[T]:
    view = np.ascontiguousarray(a).view()
    view.setflags(write=False)
    return view


def simulate(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    signals: Signals,
    progress: Progress | None = None,
) -> SimulationResult:
    """Run every agent's plant and every gateway's filter over ``signals``.

    Progress is reported about every 1 % of the cycles.
    """
    from gateway.sim.kernel import (  # noqa: PLC0415 (numba: 0.3 s import, not at every start-up)
        PACK,
        run_cycles,
        sparse_rows,
    )

    ids = signals.agent_ids
    runs = signals.runs
    cycles = signals.cycles
    plants = [ActuatorPlant(system.models[j], system.frame_period) for j in ids]
    gateways = list(designs)
    for i in gateways:
        ResidualFilter(designs[i])  # refuses a continuous-time design
    n_plant = max(p.discrete.A.shape[0] for p in plants)
    plant_b = np.zeros((len(ids), 3, n_plant))
    plant_c = np.zeros((len(ids), n_plant))
    for c, p in enumerate(plants):
        n = p.discrete.A.shape[0]
        plant_b[c, :, :n] = np.hstack([p.discrete.B_u, p.discrete.B_d, p.discrete.B_f]).T
        plant_c[c, :n] = p.discrete.C[0]
    members = {i: designs[i].members for i in gateways}
    m_max = max((len(members[i]) for i in gateways), default=1)
    n_filter = max((designs[i].n_states for i in gateways), default=1)
    columns = np.full((len(gateways), m_max), -1, dtype=np.int64)
    for g, i in enumerate(gateways):
        columns[g, : len(members[i])] = [ids.index(j) for j in members[i]]
    filter_matrices = {
        name: sparse_rows([getattr(designs[i], name) for i in gateways], rows)
        for name, rows in (("A", n_filter), ("B_z", n_filter), ("B_u", n_filter))
    }
    filter_matrices["C"] = sparse_rows([designs[i].C for i in gateways], m_max)
    filter_matrices["D_z"] = sparse_rows([designs[i].D_z for i in gateways], m_max)
    z_maps = sparse_rows([relative_output_map(len(members[i])) for i in gateways], m_max)

    width = 1 + PACK * -(-(runs - 1) // PACK)
    plant_x = np.zeros((2, len(ids), n_plant, width))
    filter_x = np.zeros((2, len(gateways), n_filter, width))
    positions = np.zeros((cycles, runs, len(ids)))
    residuals = np.zeros((len(gateways), cycles, runs, m_max))
    # Read-only contiguous views, as generate() makes them: one compiled signature.
    u, d, f, sensor = (_read_only(a) for a in (signals.u, signals.d, signals.f, signals.sensor))
    jam = _read_only(signals.jam)
    plant_n = np.array([p.discrete.A.shape[0] for p in plants], dtype=np.int64)
    plant_a = sparse_rows([p.discrete.A for p in plants], n_plant)
    resolution = np.array([p.resolution for p in plants])
    full_scale = np.array([p.full_scale for p in plants])
    filter_n = np.array([designs[i].n_states for i in gateways], dtype=np.int64)
    saturated = 0
    # Blocks of ~1 % of the cycles: the compiled loop reports no progress itself.
    every = max(cycles // 100, 1)
    for start in range(0, cycles, every):
        stop = min(start + every, cycles)
        saturated += run_cycles(
            start,
            stop,
            u,
            d,
            f,
            jam,
            sensor,
            plant_n,
            plant_a,
            plant_b,
            plant_c,
            resolution,
            full_scale,
            plant_x,
            filter_n,
            columns,
            z_maps,
            filter_matrices["A"],
            filter_matrices["B_z"],
            filter_matrices["B_u"],
            filter_matrices["C"],
            filter_matrices["D_z"],
            filter_x,
            positions,
            residuals,
        )
        if progress is not None:
            progress(stop, cycles)
    by_gateway = {
        i: np.ascontiguousarray(residuals[g, :, :, : len(members[i])])
        for g, i in enumerate(gateways)
    }
    for a in (positions, *by_gateway.values()):
        a.setflags(write=False)
    return SimulationResult(
        signals=signals,
        positions=positions,
        saturated=int(saturated),
        residuals=by_gateway,
        members=members,
    )
