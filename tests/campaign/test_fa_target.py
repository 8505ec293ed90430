"""Calibration to a false-alarm target: the exact alarm count, the kept exceedances, the level.

The cluster count of :class:`gateway.campaign.fa_target.Exceedances` is checked against the alarm
latch it stands for (:func:`gateway.fdi.decision.alarms` then rising edges), on random
heavy-tailed residuals and on hand-made sequences; batches merged give the count of the whole;
a budget raises the floor and keeps every cycle above it. The campaign's target rule is checked
by re-running its calibration seeds through the ordinary validation path (``test_campaign``).
"""

from __future__ import annotations

import numpy as np
import pytest

from gateway.campaign.fa_target import (
    Exceedances,
    Scale,
    allowed_alarms,
    latch_onsets,
    level_for,
)
from gateway.campaign.metrics import alarm_onsets
from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence, alarms, exceedances


def _latch_count(
    chunks: list[np.ndarray], upper: np.ndarray, lower: np.ndarray, p: Persistence
) -> int:
    return sum(alarm_onsets(alarms(exceedances(c, upper, lower), p)) for c in chunks)


def _kept(
    chunks: list[np.ndarray], scale: Scale, p: Persistence, agent: int, **kw: float
) -> Exceedances:
    return Exceedances.merge(
        [Exceedances.of(scale.normalise(c)[:, :, agent], p, **kw) for c in chunks]  # type: ignore[arg-type]
    )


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
        scale = Scale.of(chunks[0], one_sided=one_sided)
        kept = [_kept(chunks, scale, p, a, floor=0.0) for a in range(agents)]
        for level in rng.uniform(0.02, 1.0, 4):
            levels = np.full(agents, float(level))
            upper, lower = scale.bands(levels)
            counted = sum(ex.alarms(float(level), p) for ex in kept)
            assert counted == _latch_count(chunks, upper, lower, p)
            checked += 1
    assert checked == 800


def test_latch_onsets_count_the_latch_from_the_exceeding_cycles_alone() -> None:
    rng = np.random.default_rng(13)
    for _ in range(100):
        n = int(rng.integers(1, 7))
        p = Persistence(int(rng.integers(1, n + 1)), n)
        exceed = rng.random((int(rng.integers(1, 200)), int(rng.integers(1, 5)))) < 0.2
        expected = sum(alarm_onsets(alarms(exceed[:, [run]], p)) for run in range(exceed.shape[1]))
        assert latch_onsets(exceed, p) == expected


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
        ([22, 23], Persistence(2, 5), 1),  # at the end of a run
    ],
)
def test_hand_made_sequences(exceeding: list[int], persistence: Persistence, expected: int) -> None:
    r = np.zeros((24, 1, 1))
    r[exceeding, 0, 0] = 1.0
    r[0, 0, 0] = max(r[0, 0, 0], 1e-3)  # a sup > 0 when nothing is marked
    scale = Scale.of(r, one_sided=True)  # e = r / sup
    ex = Exceedances.of(scale.normalise(r)[:, :, 0], persistence, floor=0.0)
    assert ex.stride == 24 + persistence.n
    assert ex.alarms(0.5, persistence) == expected
    upper, lower = scale.bands(np.array([0.5]))
    assert _latch_count([r], upper, lower, persistence) == expected


def test_no_cluster_spans_two_runs_or_two_batches() -> None:
    p = Persistence(2, 5)
    r = np.zeros((10, 2, 1))
    r[9, 0, 0] = r[0, 1, 0] = 1.0  # the last cycle of run 0, the first of run 1
    one = Exceedances.of(r[:, :, 0], p, floor=0.0)
    assert one.alarms(0.5, p) == 0
    halves = Exceedances.merge(
        [Exceedances.of(r[:, :1, 0], p, floor=0.0), Exceedances.of(r[:, 1:, 0], p, floor=0.0)]
    )
    assert halves.runs == 2 and np.array_equal(halves.index, one.index)
    r[8, 0, 0] = 1.0
    assert Exceedances.of(r[:, :, 0], p, floor=0.0).alarms(0.5, p) == 1


def test_a_budget_raises_the_floor_and_keeps_every_cycle_above_it() -> None:
    rng = np.random.default_rng(11)
    p = Persistence(3, 5)
    e = np.abs(rng.standard_normal((5000, 4)))
    full = Exceedances.of(e, p, floor=0.0)
    small = Exceedances.of(e, p, floor=0.0, budget=300)
    assert small.e.size <= 300 and small.floor > 0
    assert np.all(small.e > small.floor)
    assert np.array_equal(np.sort(small.e), np.sort(full.e[full.e > small.floor]))
    for level in (small.floor, small.floor * 1.1, float(e.max()) * 0.99):
        assert small.alarms(level, p) == full.alarms(level, p)
    with pytest.raises(ConfigError, match="a level >= the floor"):
        small.alarms(small.floor * 0.9, p)
    merged = Exceedances.merge([small, Exceedances.of(e, p, floor=0.0, budget=100)])
    assert merged.floor == max(small.floor, merged.floor) and merged.runs == 8


def test_level_meets_the_allowance_and_just_below_does_not() -> None:
    rng = np.random.default_rng(3)
    p = Persistence(3, 5)
    chunks = [rng.standard_t(4, size=(4000, 6, 2)) for _ in range(3)]
    scale = Scale.of(chunks[0], one_sided=False)
    for agent in (0, 1):
        ex = _kept(chunks, scale, p, agent, floor=0.0)
        previous = np.inf
        for allowed in (0, 1, 5, 30):
            found = level_for(ex, allowed, p)
            assert not found.at_floor and found.alarms <= allowed
            levels = np.full(2, found.level)
            upper, lower = scale.bands(levels)
            only = [c[:, :, agent : agent + 1] for c in chunks]
            assert _latch_count(only, upper[agent : agent + 1], lower[agent : agent + 1], p) == (
                found.alarms
            )
            assert ex.alarms(found.level * (1 - 2e-4), p) > allowed
            assert found.level <= previous  # more alarms allowed: a level no higher
            previous = found.level


def test_a_level_that_would_go_below_the_floor_stops_there() -> None:
    p = Persistence(1, 1)
    e = np.zeros((100, 1))
    e[[10, 50], 0] = [2.0, 3.0]
    ex = Exceedances.of(e, p, floor=1.0)
    found = level_for(ex, allowed=5, persistence=p)
    assert found.at_floor and found.level == 1.0 and found.alarms == 2
    nothing = Exceedances.of(np.zeros((10, 1)), p, floor=1.0)
    assert level_for(nothing, 0, p).at_floor


def test_one_sided_needs_a_nonnegative_statistic() -> None:
    with pytest.raises(ConfigError, match="one-sided statistic must be >= 0"):
        Scale.of(np.full((5, 1, 1), -1.0), one_sided=True)


def test_scales_and_exceedances_read_back_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    r = rng.standard_normal((300, 3, 2))
    scale = Scale.of(r, one_sided=False)
    back = Scale.from_dict(scale.to_dict())
    assert np.array_equal(back.centre, scale.centre) and np.array_equal(back.half, scale.half)
    ex = Exceedances.of(scale.normalise(r)[:, :, 1], Persistence(), floor=0.5)
    again = Exceedances.from_dict(ex.to_dict())
    assert np.array_equal(again.index, ex.index) and np.array_equal(again.e, ex.e)
    assert (again.floor, again.runs, again.stride) == (ex.floor, ex.runs, ex.stride)


def test_allowed_alarms_is_each_agents_share_of_target_times_hours() -> None:
    assert allowed_alarms(1.0, 4.0) == 4
    assert allowed_alarms(1.0, 3.9999) == 3
    assert allowed_alarms(2.5, 0.1) == 0
    assert allowed_alarms(1.0, 0.3 * 10) == 3  # 2.9999999999999996 h is 3 h
    assert allowed_alarms(1.0, 24.0, agents=3) == 8
    assert allowed_alarms(1.0, 24.0, agents=6) == 4
    with pytest.raises(ConfigError, match="at least one agent"):
        allowed_alarms(1.0, 24.0, agents=0)
