"""Metrics on small hand-made alarm arrays whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import poisson

from gateway.campaign.metrics import (
    FalseAlarmRate,
    alarm_onsets,
    confusion,
    confusion_by_cell,
    delay_stats,
    detection_rate,
    fault_outcomes,
    isolation_accuracy,
    percent_of_runs,
    smallest_detected,
)

T = np.arange(10) * 0.5  # 0, 0.5, ..., 4.5 s


def _alarms() -> np.ndarray:
    """4 runs, agents (1, 2, 3), fault of agent 2 from 2.0 s (cycle 4) to 4.0 s (cycle 8)."""
    a = np.zeros((10, 4, 3), dtype=bool)
    a[5:, 0, 1] = True  # run 0: agent 2 from 2.5 s, isolated
    a[4, 1, 1] = True  # run 1: agent 2 at 2.0 s, and agent 3 too: not isolated
    a[6, 1, 2] = True
    a[1:3, 2, 0] = True  # run 2: agent 1 before the onset only, nothing during: missed
    a[9, 3, 1] = True  # run 3: agent 2 at 4.5 s, after the end: missed
    return a


def test_detection_delay_and_isolation() -> None:
    rows = fault_outcomes(T, _alarms(), (1, 2, 3), faulty_agent=2, onset=2.0, end=4.0)
    assert [r.detected_at for r in rows] == [2.5, 2.0, None, None]
    assert [r.blamed for r in rows] == [(2,), (2, 3), (), ()]
    assert detection_rate(rows) == 0.5
    assert isolation_accuracy(rows) == 0.25
    mean, p95 = delay_stats(rows)
    assert mean == pytest.approx(0.25)
    assert p95 == pytest.approx(0.0 + 0.95 * 0.5)  # numpy's linear percentile of [0, 0.5]
    assert confusion({2: rows}, (1, 2, 3)) == {2: {"1": 0, "2": 2, "3": 1, "none": 2}}


def test_no_detection_gives_no_delay() -> None:
    rows = fault_outcomes(T, np.zeros((10, 2, 3), bool), (1, 2, 3), 1, onset=1.0)
    assert delay_stats(rows) == (None, None)
    assert detection_rate(rows) == 0.0


def test_false_alarm_rate_and_its_poisson_bound() -> None:
    a = np.zeros((6, 2, 1), dtype=bool)
    a[[0, 1, 3], 0, 0] = True  # rising at 0 and 3
    a[5, 1, 0] = True  # rising at 5
    assert alarm_onsets(a) == 3
    rate = FalseAlarmRate(count=3, hours=2.0)
    assert rate.per_hour == 1.5
    # The exact bound λ_u: P(N <= 3 | λ_u · hours) = 0.05.
    assert poisson.cdf(3, rate.upper95 * 2.0) == pytest.approx(0.05, rel=1e-9)
    assert FalseAlarmRate(0, 1.0).upper95 == pytest.approx(-np.log(0.05))  # ≈ 3.0 per hour


def test_smallest_size_detected_in_95_percent() -> None:
    assert smallest_detected({0.01: 0.2, 0.03: 0.95, 0.1: 1.0, 0.3: 1.0}) == 0.03
    assert smallest_detected({0.01: 0.5, 0.03: 0.9}) is None


def test_confusion_per_size_keeps_the_sizes_apart() -> None:
    """A small step nobody sees and a large one always isolated: pooled, each is half."""
    small = fault_outcomes(T, np.zeros((10, 4, 3), bool), (1, 2, 3), 2, onset=2.0)
    seen = np.zeros((10, 4, 3), bool)
    seen[6:, :, 1] = True
    large = fault_outcomes(T, seen, (1, 2, 3), 2, onset=2.0)
    cells = {("step", 0.003): {2: small}, ("step", 0.1): {2: large}}
    per_size = confusion_by_cell(cells, (1, 2, 3))
    assert list(per_size) == [("step", 0.003), ("step", 0.1)]
    assert per_size["step", 0.003] == {2: {"1": 0, "2": 0, "3": 0, "none": 4}}
    assert per_size["step", 0.1] == {2: {"1": 0, "2": 4, "3": 0, "none": 0}}
    assert confusion({2: small + large}, (1, 2, 3)) == {2: {"1": 0, "2": 4, "3": 0, "none": 4}}
    assert percent_of_runs(per_size["step", 0.003][2], 4)["none"] == 100.0
    assert percent_of_runs(per_size["step", 0.1][2], 4) == {
        "1": 0.0,
        "2": 100.0,
        "3": 0.0,
        "none": 0.0,
    }
    # A run that blames two agents counts in both cells: a row can exceed 100 %.
    assert percent_of_runs({"1": 1, "2": 1, "none": 0}, 1) == {"1": 100.0, "2": 100.0, "none": 0.0}
    assert np.isnan(percent_of_runs({"none": 0}, 0)["none"])
