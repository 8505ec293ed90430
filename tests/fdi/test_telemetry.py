"""The timing telemetry: histogram quantiles against numpy's exact ones, bounded memory, empty
sources, SYNC matching by counter, and fault episodes from hand-made cycle reports."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from gateway.bus.protocol import AgentState
from gateway.errors import ConfigError
from gateway.fdi.monitor import CycleReport
from gateway.fdi.telemetry import FaultEpisode, FaultLatency, LatencyHistogram, SyncTiming

OK, FAULT, LOST, READY = (
    AgentState.OK,
    AgentState.FAULT,
    AgentState.COMM_LOST,
    AgentState.NOT_READY,
)


def test_quantiles_of_known_data_within_one_bin() -> None:
    rng = np.random.default_rng(3)
    values = rng.gamma(2.0, 150e-6, size=20_000) + 50e-6  # a skewed latency, 0.05 to ~3 ms
    h = LatencyHistogram(resolution=1e-6, bins=50_000)
    h.extend(values)
    for q in (0.01, 0.5, 0.9, 0.99, 0.999, 1.0):
        exact = float(np.quantile(values, q, method="inverted_cdf"))
        got = h.quantile(q)
        assert exact - 1e-12 <= got <= exact + 1e-6 + 1e-12, (q, exact, got)
    s = h.stats()
    assert s.count == 20_000
    assert s.max == values.max() and s.min == values.min()  # exact
    assert s.later_than(0.002) == int(np.sum(values >= 0.002))
    assert s.overflow == 0


def test_small_exact_sets_and_the_nearest_rank() -> None:
    h = LatencyHistogram(resolution=1e-6, bins=100)
    h.extend([10.5e-6, 20.5e-6, 30.5e-6, 40.5e-6])
    assert h.quantile(0.5) == pytest.approx(21e-6)  # upper edge of the 2nd value's bin
    assert h.quantile(0.99) == 40.5e-6  # the bin's edge is above the exact max: the max
    assert h.quantile(0.25) == pytest.approx(11e-6)


def test_overflow_and_negative_values() -> None:
    h = LatencyHistogram(resolution=1e-3, bins=10)  # cap 10 ms
    h.extend([1.5e-3, 2.5e-3, 0.5, 0.7, -1e-3])
    s = h.stats()
    assert s.overflow == 2 and h.negative == 1 and s.count == 5
    assert s.max == 0.7 and s.min == -1e-3
    assert s.p99 == 0.7  # falls beyond the cap: reported as the exact maximum
    assert s.later_than(0.005) == 2
    h.add(math.nan)
    assert h.invalid == 1 and h.count == 5
    # Infinite differences (a frame stamped +-inf, found by tests/robustness/test_fuzz.py:
    # they raised OverflowError out of the receive loop) are not latencies either.
    h.extend([math.inf, -math.inf])
    assert h.invalid == 3 and h.count == 5
    assert s.max == 0.7 and h.stats().min == -1e-3


def test_memory_is_bounded_by_the_bins() -> None:
    h = LatencyHistogram(resolution=1e-6, bins=50_000)
    size = sys.getsizeof(h._counts)
    h.extend(np.linspace(0.0, 1.0, 200_000))  # far beyond the cap too
    assert sys.getsizeof(h._counts) == size
    assert h._counts.itemsize * len(h._counts) == 8 * 50_001
    assert h.count == 200_000


def test_empty_source() -> None:
    s = LatencyHistogram().stats()
    assert s.count == 0
    assert all(math.isnan(v) for v in (s.p50, s.p99, s.max, s.min))
    assert s.later_than(0.002) == 0
    sync = SyncTiming([1, 2], 1e-3, 4096)
    summary = sync.summary()
    assert [t.latency.count for t in summary.sources] == [0, 0]
    assert math.isnan(summary.deviation)


def test_bad_parameters_say_what_was_expected() -> None:
    with pytest.raises(ConfigError, match="resolution: expected a positive number, got 0"):
        LatencyHistogram(resolution=0)
    with pytest.raises(ConfigError, match="bins: expected an integer >= 1, got 0"):
        LatencyHistogram(bins=0)
    with pytest.raises(ConfigError, match="period: expected a positive number"):
        SyncTiming([1], -1.0, 4096)


def test_sync_matching_by_counter_across_the_wrap() -> None:
    sync = SyncTiming([1, 2], 1e-3, 16)
    t = 100.0
    for k in range(40):  # wraps the 16-value counter twice
        sync.on_sync(k % 16, t + k * 1e-3 + (2e-6 if k % 2 else 0.0))
        sync.on_position(1, k % 16, t + k * 1e-3 + 300e-6)
        sync.on_position(3, k % 16, t + k * 1e-3)  # not a monitored source: ignored
    sync.on_position(2, 39 % 16, t + 39e-3 + 1.5e-3)  # cycle 39, 1.5 ms after its SYNC
    s = sync.summary()
    a1, a2 = s.sources
    assert a1.latency.count == 40 and a2.latency.count == 1
    assert a1.latency.max == pytest.approx(300e-6)
    assert a1.latency.min == pytest.approx(298e-6)
    assert a2.latency.max == pytest.approx(1.5e-3 - 2e-6)
    assert s.sync_period.count == 39
    assert s.deviation == pytest.approx(2e-6)
    # A repeated SYNC is not a new cycle; a frame whose SYNC is over half the range back is
    # unmatched, not matched one wrap early.
    sync.on_sync(39 % 16, t + 1.0)
    assert sync.sync_period.count == 39
    for k in range(40, 49):
        sync.on_sync(k % 16, t + k * 1e-3)
    sync.on_position(1, 39 % 16, t + 49e-3)
    assert sync.unmatched[1] == 1


def _report(cycle: int, residual: list[float], states: list[AgentState]) -> CycleReport:
    r = np.array(residual)
    return CycleReport(cycle, cycle % 4096, 1.0 + cycle * 1e-3, r, r, r, tuple(states), True, ())


class _Frame:
    def __init__(self) -> None:
        self.timestamp = 0.0


def test_fault_episode_from_the_first_crossing_in_the_window() -> None:
    faults = FaultLatency((1, 2), np.array([1.0, 1.0]), np.array([-1.0, -1.0]), n=5)
    rows = [
        # cycle: residuals, states (agent 1 exceeds at 10, 12, 13 -> FAULT at 13: 3 of 5)
        (8, [2.0, 0.0], [READY, OK]),  # not evaluated: not a crossing
        (9, [0.0, 0.0], [OK, OK]),
        (10, [2.0, 0.0], [OK, OK]),
        (11, [0.0, 0.0], [OK, OK]),
        (12, [-2.0, 0.0], [OK, OK]),
    ]
    for cycle, r, states in rows:
        assert not faults.on_report(_report(cycle, r, states))
    assert faults.on_report(_report(13, [2.0, 0.0], [FAULT, OK]))
    frame = _Frame()
    faults.status_frame(frame)
    assert faults.summary()[0].sent_timestamp != faults.summary()[0].sent_timestamp  # NaN
    frame.timestamp = 1.0 + 13e-3 + 25e-6  # the sender stamps it
    assert not faults.on_report(_report(14, [2.0, 0.0], [FAULT, OK]))  # held: no new episode
    (episode,) = faults.summary()
    assert (episode.agent, episode.crossing_cycle, episode.status_cycle) == (1, 10, 13)
    assert episode.cycles == 3
    assert episode.seconds == pytest.approx(25e-6)
    assert FaultEpisode.from_dict(episode.to_dict()) == episode


def test_an_unavailable_cycle_forgets_the_crossings() -> None:
    faults = FaultLatency((1,), np.array([1.0]), np.array([-1.0]), n=5)
    faults.on_report(_report(20, [2.0], [OK]))
    faults.on_report(_report(21, [math.nan], [LOST]))  # the latch is reset too
    for cycle in (22, 23):
        faults.on_report(_report(cycle, [2.0], [OK]))
    assert faults.on_report(_report(24, [2.0], [FAULT]))
    faults.resolve()  # no status frame was given: the send time is unknown
    (episode,) = faults.summary()
    assert episode.crossing_cycle == 22 and episode.cycles == 2
    assert math.isnan(episode.seconds)
    assert faults.total == 1


def test_fault_episode_is_validated() -> None:
    with pytest.raises(ConfigError, match="crossing_cycle <= status_cycle, got 5 and 4"):
        FaultEpisode(1, 5, 4, 0.0)
    with pytest.raises(ConfigError, match="missing \\['sent_timestamp'\\]"):
        FaultEpisode.from_dict(
            {"agent": 1, "crossing_cycle": 1, "status_cycle": 2, "sync_timestamp": 0.0}
        )
