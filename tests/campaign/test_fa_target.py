"""Calibration to a false-alarm target: the exact alarm count and the level search.

The cluster count of :func:`gateway.campaign.fa_target.alarm_count` is checked against the alarm
latch it stands for (:func:`gateway.fdi.decision.alarms` then rising edges), on random
heavy-tailed residuals and on hand-made sequences; the campaign's target rule is checked by
re-running its calibration seeds through the ordinary validation path (``test_campaign``).
"""

from __future__ import annotations

import numpy as np
import pytest

from gateway.campaign.fa_target import alarm_count, allowed_alarms, bands_at, level_for, normalise
from gateway.campaign.metrics import alarm_onsets
from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence, alarms, exceedances


def _latch_count(
    chunks: list[np.ndarray], upper: np.ndarray, lower: np.ndarray, p: Persistence
) -> int:
    return sum(alarm_onsets(alarms(exceedances(c, upper, lower), p)) for c in chunks)


def test_cluster_count_equals_the_alarm_latch_on_random_residuals() -> None:
    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(200):
        n = int(rng.integers(1, 7))
        p = Persistence(int(rng.integers(1, n + 1)), n)
        cycles, agents = int(rng.integers(3, 150)), int(rng.integers(1, 4))
        chunks = [
            rng.standard_t(3, size=(cycles, int(rng.integers(1, 4)), agents))
            for _ in range(int(rng.integers(1, 3)))
        ]
        one_sided = trial % 2 == 0
        if one_sided:
            chunks = [c * c for c in chunks]
        norm = normalise(chunks, p, one_sided=one_sided)
        for level in rng.uniform(0.02, 1.0, 4):
            upper, lower = bands_at(norm, float(level))
            assert alarm_count(norm.e, float(level), p) == _latch_count(chunks, upper, lower, p)
            checked += 1
    assert checked == 800


@pytest.mark.parametrize(
    ("exceeding", "persistence", "expected"),
    [
        ([], Persistence(3, 5), 0),
        ([3, 4, 5], Persistence(3, 5), 1),
        ([3, 5, 7], Persistence(3, 5), 1),  # three within five cycles
        ([3, 6, 9], Persistence(3, 5), 0),  # never three within five
        ([3, 4, 5, 11, 12, 13], Persistence(3, 5), 2),  # five quiet cycles between: cleared
        ([3, 4, 5, 10, 11, 12], Persistence(3, 5), 1),  # four quiet: still up
        ([0, 9, 18], Persistence(1, 1), 3),
        ([0, 1], Persistence(1, 1), 1),
    ],
)
def test_hand_made_sequences(exceeding: list[int], persistence: Persistence, expected: int) -> None:
    r = np.zeros((24, 1, 1))
    r[exceeding, 0, 0] = 1.0
    r[23, 0, 0] = 1e-3  # a sup > 0 when nothing is marked
    norm = normalise([r], persistence, one_sided=True)  # e = r / sup
    assert norm.e.shape == (1, 1, 24 + persistence.n)
    level = 0.5 * float(norm.e.max())
    assert alarm_count(norm.e, level, persistence) == expected
    upper, lower = bands_at(norm, level)
    assert _latch_count([r], upper, lower, persistence) == expected


def test_level_meets_the_target_and_just_below_does_not() -> None:
    rng = np.random.default_rng(3)
    p = Persistence(3, 5)
    chunks = [rng.standard_t(4, size=(4000, 6, 2)) for _ in range(3)]
    norm = normalise(chunks, p, one_sided=False)
    for allowed in (0, 1, 5, 30):
        level = level_for(norm, allowed)
        upper, lower = bands_at(norm, level)
        assert _latch_count(chunks, upper, lower, p) <= allowed
        below = level * (1 - 2e-4)
        assert alarm_count(norm.e, below, p) > allowed
    # More alarms allowed: a lower level.
    assert level_for(norm, 30) < level_for(norm, 5) < level_for(norm, 0) <= 1 + 1e-8


def test_one_sided_needs_a_nonnegative_statistic() -> None:
    with pytest.raises(ConfigError, match="one-sided statistic must be >= 0"):
        normalise([np.full((5, 1, 1), -1.0)], Persistence(), one_sided=True)


def test_allowed_alarms_is_the_floor_of_target_times_hours() -> None:
    assert allowed_alarms(1.0, 4.0) == 4
    assert allowed_alarms(1.0, 3.9999) == 3
    assert allowed_alarms(2.5, 0.1) == 0
    assert allowed_alarms(1.0, 0.3 * 10) == 3  # 2.9999999999999996 h is 3 h
