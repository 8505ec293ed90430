"""The discretisation is computed once per model and period, and only for the same matrices."""

from __future__ import annotations

import dataclasses

import numpy as np

from gateway.model import lti
from gateway.model.lti import discretize
from gateway.model.system import SystemConfig


def test_the_same_model_and_period_are_discretised_once(system: SystemConfig) -> None:
    model = system.models[1]
    first = discretize(model, system.frame_period)
    # An equal model built anew (other array objects, equal values) finds the same result.
    copy = dataclasses.replace(model, A=np.array(model.A), C=np.array(model.C))
    assert discretize(copy, system.frame_period) is first
    assert first.A.flags.writeable is False


def test_other_matrices_or_another_period_are_discretised_again(system: SystemConfig) -> None:
    model = system.models[1]
    first = discretize(model, system.frame_period)
    other_period = discretize(model, 2 * system.frame_period)
    assert other_period is not first
    assert not np.array_equal(other_period.A, first.A)
    a = np.array(model.A)
    a[0, 0] *= 1.5
    changed = discretize(dataclasses.replace(model, A=a), system.frame_period)
    assert not np.array_equal(changed.A, first.A)
    # Equal to what the computation gives without the cache, to the last bit.
    fresh = lti._discretize(model, system.frame_period)
    for name in ("A", "B_u", "B_d", "B_f", "C"):
        assert np.array_equal(getattr(fresh, name), getattr(first, name)), name
