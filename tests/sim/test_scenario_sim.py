"""Scenario signals, the offline simulator and the residual filter's behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.model.system import SystemConfig
from gateway.sim.scenario import AdmissibleSet, FaultSpec, Scenario, Signals, generate
from gateway.sim.simulate import simulate
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign


def _bounds(system: SystemConfig) -> dict[int, float]:
    return {j: m.disturbance_bound for j, m in system.models.items()}


def test_disturbances_are_admissible_and_reproducible(system: SystemConfig) -> None:
    scenario = Scenario("s", duration=5.0)
    a = generate(scenario, system.agent_ids, 1e-3, _bounds(system), [1, 2])
    b = generate(scenario, system.agent_ids, 1e-3, _bounds(system), [1, 2])
    np.testing.assert_array_equal(a.d, b.d)
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(a.d[:, 0], a.d[:, 1])  # seeds differ
    for c, j in enumerate(system.agent_ids):
        assert np.abs(a.d[:, :, c]).max() <= system.models[j].disturbance_bound
    assert np.abs(a.u).max() <= scenario.admissible.command_amplitude + 1e-12


def test_unclipped_disturbance_is_the_same_noise_without_the_clip(system: SystemConfig) -> None:
    bounds = _bounds(system)
    clipped = generate(Scenario("c", duration=30.0), system.agent_ids, 1e-3, bounds, [1, 2])
    gauss = Scenario("g", 30.0, admissible=AdmissibleSet(disturbance_clipped=False))
    free = generate(gauss, system.agent_ids, 1e-3, bounds, [1, 2])
    np.testing.assert_array_equal(free.u, clipped.u)
    for c, j in enumerate(system.agent_ids):
        bound = system.models[j].disturbance_bound
        np.testing.assert_array_equal(np.clip(free.d[:, :, c], -bound, bound), clipped.d[:, :, c])
        beyond = np.mean(np.abs(free.d[:, :, c]) > bound)
        assert 5e-4 < beyond < 1e-2  # 3 sigma: 0.27 % for white Gaussian noise
        # The clip is an atom: the clipped noise sits exactly on the bound that often.
        assert np.mean(np.abs(clipped.d[:, :, c]) == bound) == beyond


def test_fault_shapes() -> None:
    t = np.arange(0, 5, 0.5)
    step = FaultSpec(agent=1, kind="step", onset=1.0, size=0.3, end=3.0).signal(t)
    np.testing.assert_array_equal(step, np.where((t >= 1) & (t < 3), 0.3, 0.0))
    ramp = FaultSpec(agent=1, kind="ramp", onset=1.0, size=0.4, ramp_time=2.0).signal(t)
    np.testing.assert_allclose(ramp, np.clip((t - 1) / 2, 0, 1) * 0.4 * (t >= 1))


def test_bad_scenarios() -> None:
    with pytest.raises(ConfigError, match="onset"):
        Scenario("s", duration=10.0, faults=(FaultSpec(1, "step", 20.0, 0.1),))
    with pytest.raises(ConfigError, match="kind"):
        FaultSpec(1, "spike", 1.0, 0.1)  # type: ignore[arg-type]


def test_paper_scenario_file() -> None:
    s = load_scenario()
    assert s.duration == 60.0
    assert s.fault_onsets() == {1: 30.0, 2: 40.0, 3: 40.0}


def _signals(
    system: SystemConfig, cycles: int, u: float, f: dict[int, float], d: bool = False
) -> Signals:
    ids = system.agent_ids
    shape = (cycles, 1, len(ids))
    uu = np.full(shape, u)
    ff = np.zeros(shape)
    for j, size in f.items():
        ff[cycles // 2 :, 0, ids.index(j)] = size
    dd = np.zeros(shape)
    if d:
        dd[:] = 0.5 * np.array([system.models[j].disturbance_bound for j in ids])
    t = np.arange(cycles) * system.frame_period
    return Signals(t=t, agent_ids=ids, u=uu, d=dd, f=ff, seeds=(0,))


def test_commands_do_not_reach_the_residuals(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    # T_ru = 0: a large command leaves only quantisation noise in the residuals.
    res = simulate(system, designs, _signals(system, 3000, u=0.9, f={}))
    for r in res.residuals.values():
        assert np.abs(r).max() < 2e-3  # thresholds are ~5e-2


def test_a_fault_is_tracked_on_its_own_component_only(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    res = simulate(system, designs, _signals(system, 4000, u=0.2, f={2: 0.25}))
    for i, r in res.residuals.items():
        members = designs[i].members
        q = members.index(2)
        k = designs[i].k[q]
        # Settled (M(z) has a 32 ms time constant): residual q reproduces k * f.
        np.testing.assert_allclose(r[-500:, 0, q], k * 0.25, atol=0.01)
        others = [c for c in range(len(members)) if c != q]
        assert np.abs(r[:, 0, others]).max() < 2e-3


def test_disturbance_effect_is_bounded_by_the_verified_gain(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    # A constant disturbance at half its bound: |r| at steady state <= γ2 * 0.5 (DC gain <= H∞).
    res = simulate(system, designs, _signals(system, 4000, u=0.0, f={}, d=True))
    for i, r in res.residuals.items():
        gamma_d = designs[i].verification.norms.disturbance
        assert np.abs(r[-200:, 0, :]).max() <= 0.5 * gamma_d * 1.05
