"""Synthesis: the deployed design is verified independently; wrong designs are rejected."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.integrate as spi

from gateway.model.lti import discretize
from gateway.model.system import SystemConfig
from gateway.synthesis.design import FilterDesign, frozen
from gateway.synthesis.hinf import frequency_response
from gateway.synthesis.paper import paper_design
from gateway.synthesis.verify import closed_loop, verify


def test_exact_discretisation_matches_an_ode_solver(system: SystemConfig) -> None:
    # Independent check of the ZOH model: integrate agent 2 over one period with a stiff solver.
    model = system.models[2]
    dt = system.frame_period
    plant = discretize(model, dt)
    x0 = np.array([1e-3, 0.2, 1e5, 1e-3])
    u = 0.7
    sol = spi.solve_ivp(
        lambda _t, x: model.A @ x + model.B_u[:, 0] * u,
        (0, dt),
        x0,
        method="Radau",
        rtol=1e-12,
        atol=1e-15 * np.abs(x0).max(),
    )
    expected = sol.y[:, -1]
    got = plant.A @ x0 + plant.B_u[:, 0] * u
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())


def test_deployed_design_accepted_within_one_percent(designs: dict[int, FilterDesign]) -> None:
    for d in designs.values():
        v = d.verification
        assert v.accepted, v.reasons
        # Tightness: the LMI's γ and the independently recomputed joint norm agree.
        assert v.norms.joint == pytest.approx(d.certified.joint, rel=0.01)
        assert v.norms.fault <= 1.01 * d.certified.fault
        assert v.norms.disturbance <= 1.01 * d.certified.disturbance
        # T_ru = 0 by construction: only rounding is left.
        assert v.norms.command < 1e-9
        # Beats r = 0, whose cost is ||K M||∞ = max k >= 1.
        assert v.margin_over_trivial > 0.5
        assert np.all(d.k >= 1.0 - 1e-6)
        assert 0 < v.stability_margin < 1


def test_isolation_structure_from_the_frequency_response(
    designs: dict[int, FilterDesign], system: SystemConfig
) -> None:
    # Off-diagonal fault gains are zero: residual q does not react to the other agents' faults.
    d = designs[1]
    loop = closed_loop(d, system.models)
    omega = np.array([0.0, 2 * np.pi * 1.0, 2 * np.pi * 10.0])
    g = frequency_response(loop.A, loop.B["f"], loop.C_r, loop.D_r["f"], omega, loop.dt)
    for w in range(len(omega)):
        diag = np.abs(np.diag(g[w]))
        off = np.abs(g[w] - np.diag(np.diag(g[w])))
        assert off.max() < 1e-9 * diag.max()
    # At DC each residual reproduces its fault with gain k (M(1) = 1).
    np.testing.assert_allclose(np.abs(np.diag(g[0])), d.k, rtol=0.05)


def test_a_deliberately_wrong_design_is_rejected(
    designs: dict[int, FilterDesign], system: SystemConfig
) -> None:
    good = designs[2]
    # Doubling the feedthrough from z changes the closed loop: its norms no longer match the
    # certificate, whatever the solver said about the original.
    wrong = replace(good, D_z=frozen(2.0 * good.D_z + 0.5 * np.eye(3) @ good.D_z))
    checked = verify(wrong, system.models)
    assert not checked.verification.accepted
    assert any("exceeds the certified bound" in r for r in checked.verification.reasons)
    # An unstable filter is rejected too.
    unstable = replace(good, A=frozen(good.A + 1.5 * np.eye(good.n_states)))
    checked = verify(unstable, system.models)
    assert not checked.verification.accepted
    assert any("not stable" in r for r in checked.verification.reasons)
    # The trivial filter r = 0 is "correct" but useless: rejected for not beating itself.
    zero = replace(
        good,
        C=frozen(0 * good.C),
        D_z=frozen(0 * good.D_z),
        certified=replace(good.certified, fault=1.0, joint=1.0),
    )
    checked = verify(zero, system.models)
    assert not checked.verification.accepted
    assert any("trivial filter" in r for r in checked.verification.reasons)


@pytest.mark.slow
def test_paper_theorem1_gives_an_honest_result(system: SystemConfig) -> None:
    result = paper_design(1, system)
    assert result.design is not None, result.status
    d = verify(result.design, system.models, system.paper.lambdas)
    v = d.verification
    # docs/paper.md, "γ1 ≥ 1 with a static K": with static K and strictly proper T_rf,
    # γ1 >= ||K|| >= 1 ...
    assert v.norms.fault >= 1.0 - 1e-6
    assert v.norms.fault <= 1.01 * d.certified.fault
    # ... so Theorem 1 cannot beat r = 0, and the verification says so.
    assert v.margin_over_trivial <= 1e-6
    assert not v.accepted
    # And at α = 0.1 the LMIs ask every closed-loop pole left of -0.05, the EHA's own pole at
    # -0.0093 rad/s included: the solver's "feasible" is tolerance, and verification says so.
    assert any("pole region" in r for r in v.reasons)
