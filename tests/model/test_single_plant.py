"""The ECU's plant (one run in Python floats) against the array plant of the simulation."""

from __future__ import annotations

import numpy as np

from gateway.model.plant import ActuatorPlant, SinglePlant
from gateway.model.system import SystemConfig


def test_the_single_plant_steps_as_the_array_plant(system: SystemConfig) -> None:
    for j, model in system.models.items():
        array, single = (
            ActuatorPlant(model, system.frame_period),
            SinglePlant(model, system.frame_period),
        )
        rng = np.random.default_rng(j)
        ya, yb, jams = [], [], 0
        for k in range(5_000):
            u, d, f = rng.normal(size=3) * (0.3, model.disturbance_bound, 0.01)
            jam = k % 997 < 20  # lock-in-place now and then: the state is held
            jams += jam
            ya.append(
                float(array.step(np.array([u]), np.array([d]), np.array([f]), np.array([jam]))[0])
            )
            yb.append(single.step(float(u), float(d), float(f), jam))
        ya_, yb_ = np.array(ya), np.array(yb)
        assert jams > 0 and np.ptp(ya_) > 0, j  # the run moved, and was jammed
        # numpy's matrix product may sum in another order: equal to rounding only
        np.testing.assert_allclose(
            yb_, ya_, rtol=1e-9, atol=1e-15 * np.abs(ya_).max(), err_msg=str(j)
        )
        np.testing.assert_allclose(single.x, array.x[0], rtol=1e-9, err_msg=str(j))
        # and as the bus carries it, the same position counts
        counts = np.round(yb_ / model.position_resolution)
        assert np.array_equal(counts, np.round(ya_ / model.position_resolution)), j
