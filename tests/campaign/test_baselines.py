"""The comparison methods, each against an independent computation."""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.signal as sps

from gateway.campaign.baselines import (
    BuiltInTest,
    KalmanInnovation,
    Record,
    kalman_gains,
    zoh_filter,
)
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.synthesis.design import FilterDesign


def _noise_free_record(system: SystemConfig, cycles: int = 400) -> Record:
    """Commands only (no disturbance, no fault), positions as the bus carries them."""
    t = np.arange(cycles) * system.frame_period
    ids = system.agent_ids
    u = np.zeros((cycles, 2, len(ids)))
    u[:, 0, :] = 0.5 * np.sin(2 * np.pi * 1.3 * t)[:, None]
    u[:, 1, :] = 0.2
    y = np.zeros_like(u)
    zero = np.zeros(2)
    for c, j in enumerate(ids):
        plant = ActuatorPlant(system.models[j], system.frame_period, runs=2)
        for k in range(cycles):
            y[k, :, c], _ = plant.quantise(plant.step(u[k, :, c], zero, zero))
    return Record(t, ids, u, y)


def test_bit_residual_is_only_quantisation_without_disturbance(system: SystemConfig) -> None:
    record = _noise_free_record(system)
    r = BuiltInTest(system).residuals(record)
    for c, j in enumerate(system.agent_ids):
        lsb = system.models[j].position_resolution
        assert np.abs(r[:, :, c]).max() <= 0.5 * lsb * (1 + 1e-9)


def test_kalman_innovation_without_disturbance_stays_near_quantisation(
    system: SystemConfig,
) -> None:
    record = _noise_free_record(system)
    kalman = KalmanInnovation.for_system(system)
    stat = kalman.residuals(record)
    for c, j in enumerate(system.agent_ids):
        g = kalman.gains[j]
        assert g.S >= 1.0 / 12.0  # at least the quantisation variance, in LSB²
        # |ν| <= |quantisation| + what the filter's own correction leaves: far below the
        # 3-sigma point when the model is exact and the disturbance is zero.
        assert stat[50:, :, c].max() < 9.0, (j, stat[50:, :, c].max(), g.S)
    assert np.all(np.isfinite(kalman_gains(system, 1).L))


def test_zoh_filter_matches_scipy_cont2discrete(designs: dict[int, FilterDesign]) -> None:
    d = designs[1]
    # A small stable continuous filter of the design's shape (states, z, u columns).
    n, m = d.A.shape[0], d.B_z.shape[1]
    rng = np.random.default_rng(3)
    a = -np.diag(rng.uniform(10.0, 500.0, n)) + 0.1 * rng.standard_normal((n, n))
    cont = dataclasses.replace(
        d, dt=None, A=a, B_z=rng.standard_normal((n, m)), B_u=rng.standard_normal((n, m))
    )
    disc = zoh_filter(cont, 1e-3)
    b = np.hstack([cont.B_z, cont.B_u])
    a_d, b_d, *_ = sps.cont2discrete((a, b, np.eye(n), np.zeros((n, 2 * m))), 1e-3, "zoh")
    np.testing.assert_allclose(disc.A, a_d, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.hstack([disc.B_z, disc.B_u]), b_d, rtol=1e-9, atol=1e-12)
    assert disc.dt == 1e-3
