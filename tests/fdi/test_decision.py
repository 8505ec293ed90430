"""Threshold decisions: hand-made cases and live/offline equivalence."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.fdi.decision import AlarmLatch, Persistence, alarms, exceedances


def test_k_of_n_raise_and_clear_by_hand() -> None:
    p = Persistence(k=2, n=3)
    ex = np.array([0, 1, 0, 1, 1, 0, 0, 0, 1, 0, 0, 0], dtype=bool)[:, None]
    # window sums:   0 1 1 2 2 2 1 0 1 1 1 0
    expected = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)[:, None]
    np.testing.assert_array_equal(alarms(ex, p), expected)


def test_single_spike_never_alarms_with_persistence() -> None:
    ex = np.zeros((50, 1), dtype=bool)
    ex[10] = True
    assert not alarms(ex, Persistence(2, 5)).any()
    assert alarms(ex, Persistence(1, 5)).sum() == 5  # raised at 10, cleared after 5 clean cycles


def test_live_latch_equals_the_vectorised_decision() -> None:
    rng = np.random.default_rng(3)
    ex = rng.random((3000, 3)) < 0.25
    p = Persistence(3, 5)
    latch = AlarmLatch(3, p)
    live = np.array([latch.step(ex[k]) for k in range(ex.shape[0])])
    np.testing.assert_array_equal(live, alarms(ex, p))


def test_exceedances_two_sided() -> None:
    r = np.array([[0.0, 2.0, -3.0]])
    np.testing.assert_array_equal(
        exceedances(r, np.array([1.0, 1.0, 1.0]), np.array([-1.0, -1.0, -2.0])),
        [[False, True, True]],
    )


def test_bad_persistence() -> None:
    with pytest.raises(ConfigError, match="1 <= k <= n"):
        Persistence(4, 3)
