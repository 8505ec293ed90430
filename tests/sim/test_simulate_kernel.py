"""The compiled simulation (gateway.sim.kernel) against independent recursions of the same model.

Two references: the recursion written out here in plain Python, summing every product in
index order as the kernel documents (equal to the last bit), and the live path's objects
(``ActuatorPlant``, ``ResidualFilter``) stepped one run at a time with numpy (BLAS sums in its
own order: positions equal to the last bit, residuals to a bound set by the filters' gains).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gateway.fdi.filter import ResidualFilter
from gateway.model.lti import discretize
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.model.topology import relative_output_map
from gateway.sim.scenario import FAULT_KINDS, FaultSpec, Scenario, Signals, generate
from gateway.sim.simulate import SimulationResult, simulate
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign

# The filters' gains are large (|D_z| ~ 8e11, |B_z| ~ 2e13: positions in units of LSBs of 1e-17
# to 1e-11), so a residual is a difference of terms ~1e11 times larger. BLAS's order of
# summation moved fault-free 60 s residuals (|r| < 0.05) by up to 1.1e-13, and a saturated one
# (|r| ~ 5e3) by 4e-15 of its size; the bounds leave room.
RESIDUAL_ATOL = 1e-11
RESIDUAL_RTOL = 1e-13


def _every_fault() -> tuple[FaultSpec, ...]:
    faults = {
        "step": FaultSpec(1, "step", onset=0.05, size=0.3),
        "ramp": FaultSpec(2, "ramp", onset=0.08, size=-0.2, ramp_time=0.1),
        "oscillation": FaultSpec(3, "oscillation", onset=0.04, size=0.2, frequency_hz=7.0),
        "loss_of_effectiveness": FaultSpec(1, "loss_of_effectiveness", onset=0.12, size=0.5),
        "jam": FaultSpec(2, "jam", onset=0.1, size=1.0, end=0.2),
        # Far beyond agent 3's full scale (2^31 LSB of 2e-17): saturates while present.
        "sensor_bias": FaultSpec(3, "sensor_bias", onset=0.15, size=0.05, end=0.2),
    }
    assert set(faults) == set(FAULT_KINDS)
    return tuple(faults.values())


def _signals(system: SystemConfig, seeds: list[int], duration: float = 0.3) -> Signals:
    scenario = dataclasses.replace(
        load_scenario(), name="every fault", duration=duration, faults=_every_fault()
    )
    return _generate(system, scenario, seeds)


def _generate(system: SystemConfig, scenario: Scenario, seeds: list[int]) -> Signals:
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    return generate(scenario, system.agent_ids, system.frame_period, bounds, seeds)


def _dot(row: np.ndarray, v: list[float]) -> float:
    total = 0.0
    for a, x in zip(row.tolist(), v, strict=True):
        total += a * x
    return total


def _reference(
    system: SystemConfig, designs: dict[int, FilterDesign], s: Signals, run: int
) -> tuple[np.ndarray, dict[int, np.ndarray], int]:
    """Run ``run`` of ``s``: the plant and filter equations, term by term in index order."""
    ids = s.agent_ids
    discrete = {j: discretize(system.models[j], system.frame_period) for j in ids}
    x = {j: [0.0] * discrete[j].A.shape[0] for j in ids}
    xf = {i: [0.0] * designs[i].n_states for i in designs}
    positions = np.zeros((s.cycles, len(ids)))
    residuals = {i: np.zeros((s.cycles, len(designs[i].members))) for i in designs}
    saturated = 0
    for k in range(s.cycles):
        for c, j in enumerate(ids):
            dj = discrete[j]
            y = _dot(dj.C[0], x[j])
            u, d, f = (float(a[k, run, c]) for a in (s.u, s.d, s.f))
            if not s.jam[k, run, c]:
                x[j] = [
                    _dot(dj.A[i], x[j]) + u * dj.B_u[i, 0] + d * dj.B_d[i, 0] + f * dj.B_f[i, 0]
                    for i in range(len(x[j]))
                ]
            full_scale = ActuatorPlant(system.models[j], system.frame_period).full_scale
            v = y + float(s.sensor[k, run, c])
            saturated += abs(v) > full_scale
            resolution = system.models[j].position_resolution
            positions[k, c] = np.rint(min(max(v, -full_scale), full_scale) / resolution)
            positions[k, c] *= resolution
        for i, design in designs.items():
            cols = [ids.index(j) for j in design.members]
            z_map = relative_output_map(len(cols))
            z = [_dot(z_map[q], positions[k, cols].tolist()) for q in range(len(cols))]
            u_m = [float(s.u[k, run, c]) for c in cols]
            residuals[i][k] = [
                _dot(design.C[q], xf[i]) + _dot(design.D_z[q], z) for q in range(len(cols))
            ]
            xf[i] = [
                (_dot(design.A[n], xf[i]) + _dot(design.B_z[n], z)) + _dot(design.B_u[n], u_m)
                for n in range(design.n_states)
            ]
    return positions, residuals, saturated


def _live_objects(
    system: SystemConfig, designs: dict[int, FilterDesign], s: Signals, run: int
) -> tuple[np.ndarray, dict[int, np.ndarray], int]:
    """Run ``run`` of ``s`` stepped by the live path's plant and filter objects (one run)."""
    ids = s.agent_ids
    plants = {j: ActuatorPlant(system.models[j], system.frame_period) for j in ids}
    filters = {i: ResidualFilter(designs[i]) for i in designs}
    positions = np.zeros((s.cycles, len(ids)))
    residuals = {i: np.zeros((s.cycles, len(designs[i].members))) for i in designs}
    saturated = 0
    for k in range(s.cycles):
        sl = slice(run, run + 1)
        for c, j in enumerate(ids):
            y = plants[j].step(s.u[k, sl, c], s.d[k, sl, c], s.f[k, sl, c], s.jam[k, sl, c])
            y_bus, sat = plants[j].quantise(y + s.sensor[k, sl, c])
            positions[k, c] = y_bus[0]
            saturated += int(sat.sum())
        for i, filt in filters.items():
            cols = [ids.index(j) for j in designs[i].members]
            z = positions[k, cols][None, :] @ relative_output_map(len(cols)).T
            residuals[i][k] = filt.step(z, s.u[k, sl][:, cols])[0]
    return positions, residuals, saturated


def _assert_run(
    result: SimulationResult,
    run: int,
    expected: tuple[np.ndarray, dict[int, np.ndarray], int],
    atol: float,
    rtol: float = 0.0,
) -> None:
    positions, residuals, _ = expected
    np.testing.assert_array_equal(result.positions[:, run], positions)
    for i, r in residuals.items():
        np.testing.assert_allclose(result.residuals[i][:, run], r, rtol=rtol, atol=atol)


@pytest.mark.parametrize(
    "seeds",
    [
        [7],  # one run: its sums in registers, no padding
        [3, 4],  # the first run, then one run in the vector loop and three padding runs
        [3, 4, 8, 9, 10],  # the first run, then four runs in the vector loop, no padding
    ],
)
def test_equals_the_recursion_term_by_term_for_every_fault_kind(
    system: SystemConfig, designs: dict[int, FilterDesign], seeds: list[int]
) -> None:
    s = _signals(system, seeds)
    result = simulate(system, designs, s)
    saturated = 0
    for run in range(s.runs):
        expected = _reference(system, designs, s, run)
        _assert_run(result, run, expected, atol=0.0)
        saturated += expected[2]
    assert result.saturated == saturated > 0


def test_equals_the_live_plant_and_filter_objects(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    s = _signals(system, [5, 6, 7], duration=1.0)
    result = simulate(system, designs, s)
    saturated = 0
    for run in range(s.runs):
        expected = _live_objects(system, designs, s, run)
        _assert_run(result, run, expected, atol=RESIDUAL_ATOL, rtol=RESIDUAL_RTOL)
        saturated += expected[2]
    assert result.saturated == saturated > 0


def test_runs_batched_equal_runs_one_by_one(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    seeds = [11, 12, 13, 14, 15, 16]  # the first run, five in the vector loop, three padding
    batched = simulate(system, designs, _signals(system, seeds))
    for run, seed in enumerate(seeds):
        alone = simulate(system, designs, _signals(system, [seed]))
        np.testing.assert_array_equal(batched.positions[:, run], alone.positions[:, 0])
        for i, r in alone.residuals.items():
            np.testing.assert_array_equal(batched.residuals[i][:, run], r[:, 0])


def test_reports_progress_to_the_last_cycle(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    s = _signals(system, [1], duration=0.25)
    seen: list[tuple[int, int]] = []
    result = simulate(system, designs, s, lambda done, total: seen.append((done, total)))
    assert seen[-1] == (s.cycles, s.cycles)
    assert [done for done, _ in seen] == sorted({done for done, _ in seen})
    assert result.positions.shape == (s.cycles, 1, len(s.agent_ids))
    assert not result.positions.flags.writeable


def test_without_gateways_simulates_the_plants(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    s = _signals(system, [2])
    assert np.array_equal(simulate(system, {}, s).positions, simulate(system, designs, s).positions)


@pytest.mark.parametrize("duration", [0.001, 0.002])
def test_shortest_runs(
    system: SystemConfig, designs: dict[int, FilterDesign], duration: float
) -> None:
    scenario = dataclasses.replace(load_scenario(), duration=duration, faults=())
    s = _generate(system, scenario, [0])
    result = simulate(system, designs, s)
    expected = _reference(system, designs, s, 0)
    _assert_run(result, 0, expected, atol=0.0)
