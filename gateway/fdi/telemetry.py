"""Timing telemetry of a gateway, sans I/O: timestamps and cycle reports in, statistics out.

What is measured (``docs/timing.md``, "Telemetry"):

* **SYNC-to-frame latency** per source: the receive timestamp of the position frame of cycle
  ``k`` minus the receive timestamp of the SYNC (``FCC_Command``) of cycle ``k``, matched by
  the cycle counter (:class:`SyncTiming`).
* **SYNC period**: the interval between consecutive SYNCs of new cycles, and its deviation
  from the nominal frame period.
* **Fault-to-status latency** per ``FAULT`` raised (:class:`FaultLatency`): the cycles from
  the first threshold crossing of the episode (the first exceeding cycle in the k-of-n window
  that raised the alarm) to the cycle whose ``GW_Status`` frame carries ``FAULT``, and the
  time from that cycle's SYNC to the status frame's send.

Deadline misses are not counted here: they are the monitor's ``health[source].missing`` and
``.late`` (:class:`gateway.fdi.monitor.SourceHealth`), copied into the summary.

Memory is bounded whatever the run's length: fixed-bin histograms (:class:`LatencyHistogram`),
one timestamp per cycle-counter value, the last ``n`` exceeding cycles per component and the
latest :data:`KEEP_EPISODES` fault episodes. Nothing here reads a clock, a bus or a file: the
timestamps are the frames' own, given by the caller.
"""

from __future__ import annotations

import math
from array import array
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gateway.bus.protocol import AgentState
from gateway.errors import ConfigError

if TYPE_CHECKING:
    from gateway.fdi.monitor import CycleReport, GatewayMonitor, SourceHealth
    from gateway.model.agents import FloatArray

BINS = 50_000  # histogram bins: 1 µs up to 50 ms at the 1 ms frame period
_INF = math.inf  # a module constant: cheaper than math.inf on the per-frame path
LATE_LIMITS = (0.002, 0.005)  # the "later than" counts of the summary, in seconds
KEEP_EPISODES = 1000  # fault episodes kept (the latest); older ones are only counted


def resolution_for(period: float) -> float:
    """Histogram bin width for a frame period: 1 µs, or ``period / 1000`` for slower loops.

    With :data:`BINS` bins the histograms then reach 50 periods (50 ms at 1 ms, 4 s at the
    VM's 80 ms) at the same memory.
    """
    if not (isinstance(period, float | int) and period > 0 and math.isfinite(period)):
        raise ConfigError(f"period: expected a positive number of seconds, got {period!r}")
    return max(1e-6, period / 1000)


@dataclass(frozen=True, slots=True)
class LatencyStats:
    """Summary of one :class:`LatencyHistogram` (seconds; NaN when ``count`` is 0).

    ``p50``/``p99`` are the upper edges of their bins (at most one resolution above the exact
    quantile, never above ``max``); ``min``/``max`` are exact. ``later`` gives, for each limit
    of :data:`LATE_LIMITS`, the samples at or beyond it (to the bin).
    """

    count: int
    p50: float
    p99: float
    max: float
    min: float
    later: tuple[tuple[float, int], ...]
    resolution: float
    cap: float
    overflow: int  # samples at or beyond ``cap``

    def later_than(self, limit: float) -> int:
        for value, n in self.later:
            if value == limit:
                return n
        raise KeyError(f"later_than: expected one of {[v for v, _ in self.later]}, got {limit}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "p50": _json_float(self.p50),
            "p99": _json_float(self.p99),
            "max": _json_float(self.max),
            "min": _json_float(self.min),
            "later": [[value, n] for value, n in self.later],
            "resolution": self.resolution,
            "cap": self.cap,
            "overflow": self.overflow,
        }


class LatencyHistogram:
    """Latencies in fixed bins: bounded memory, quantiles to within one bin, exact extremes.

    Values in ``[0, bins * resolution)`` fall into ``bins`` bins of ``resolution`` seconds
    (default 1 µs, so up to 50 ms); a quantile is reported as the upper edge of the bin that
    holds it (nearest-rank definition), so it is at most ``resolution`` above the exact one.
    Values at or beyond the cap go into one overflow bin: a quantile that falls there is
    reported as the exact maximum, an upper bound. Negative values (a frame stamped before its
    SYNC: clocks that disagree) are counted in ``negative`` and in the first bin. ``min`` and
    ``max`` are exact. NaN and infinities are not latencies: counted in ``invalid`` and left
    out. Memory is
    ``bins + 1`` 64-bit counters whatever the number of samples.
    """

    __slots__ = (
        "_counts",
        "_inverse",
        "bins",
        "count",
        "invalid",
        "max",
        "min",
        "negative",
        "resolution",
    )

    def __init__(self, resolution: float = 1e-6, bins: int = BINS) -> None:
        if not (isinstance(resolution, float | int) and 0 < resolution < math.inf):
            raise ConfigError(f"resolution: expected a positive number, got {resolution!r}")
        if not (isinstance(bins, int) and bins >= 1):
            raise ConfigError(f"bins: expected an integer >= 1, got {bins!r}")
        self.resolution = float(resolution)
        self.bins = bins
        self._inverse = 1.0 / self.resolution
        # array.array: a compact C array of int64, and a Python-level increment is several
        # times cheaper than on a numpy array (the per-frame path); numpy reads it in place.
        self._counts = array("q", bytes(8 * (bins + 1)))
        self.count = 0
        self.negative = 0
        self.invalid = 0
        self.max = -math.inf
        self.min = math.inf

    @property
    def cap(self) -> float:
        return self.bins * self.resolution

    def add(self, value: float) -> None:
        if 0 <= value < _INF:
            i = int(value * self._inverse)
            self._counts[i if i < self.bins else self.bins] += 1
        elif -_INF < value < 0:
            self.negative += 1
            self._counts[0] += 1
        else:  # NaN or infinite: a time stamp no clock gives (found by the fuzz test)
            self.invalid += 1
            return
        self.count += 1
        if value > self.max:  # noqa: PLR1730 (cheaper than the builtin, per frame)
            self.max = value
        if value < self.min:  # noqa: PLR1730
            self.min = value

    def extend(self, values: Iterable[float]) -> None:
        for v in values:
            self.add(v)

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (``0 < q <= 1``, nearest rank) to within one bin; NaN if empty."""
        if not 0 < q <= 1:
            raise ValueError(f"quantile: expected 0 < q <= 1, got {q}")
        return self._quantiles(np.cumsum(self._view()), (q,))[0]

    def _view(self) -> np.ndarray[Any, np.dtype[np.int64]]:
        return np.frombuffer(self._counts, dtype=np.int64)

    def _quantiles(self, cumulative: np.ndarray[Any, Any], qs: Sequence[float]) -> list[float]:
        if self.count == 0:
            return [math.nan for _ in qs]
        out = []
        for q in qs:
            rank = max(math.ceil(q * self.count - 1e-9), 1)
            i = int(np.searchsorted(cumulative, rank))
            out.append(self.max if i >= self.bins else min((i + 1) * self.resolution, self.max))
        return out

    def later_than(self, limit: float) -> int:
        """Samples at or beyond ``limit`` (to the bin: the bins from ``limit`` on)."""
        start = min(max(round(limit * self._inverse), 0), self.bins)
        return int(self._view()[start:].sum())

    def stats(self, limits: Sequence[float] = LATE_LIMITS) -> LatencyStats:
        p50, p99 = self._quantiles(np.cumsum(self._view()), (0.5, 0.99))
        empty = self.count == 0
        return LatencyStats(
            count=self.count,
            p50=p50,
            p99=p99,
            max=math.nan if empty else self.max,
            min=math.nan if empty else self.min,
            later=tuple((limit, self.later_than(limit)) for limit in limits),
            resolution=self.resolution,
            cap=self.cap,
            overflow=int(self._counts[self.bins]),
        )


# --- SYNC-to-frame latency and the SYNC period --------------------------------------------------


@dataclass(frozen=True, slots=True)
class SourceTiming:
    """One position source: its SYNC-to-frame latency and the monitor's deadline counts.

    ``unmatched`` are frames whose SYNC this node did not see (or saw more than half the
    counter range earlier). ``missing``/``late`` come from the monitor's ``health`` (-1 where
    there is no monitor, as for a bus watcher).
    """

    source: int
    latency: LatencyStats
    unmatched: int
    missing: int = -1
    late: int = -1

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "latency": self.latency.to_dict(),
            "unmatched": self.unmatched,
            "missing": self.missing,
            "late": self.late,
        }


@dataclass(frozen=True, slots=True)
class SyncSummary:
    """SYNC-to-frame latency per source and the SYNC period, at one moment of a run.

    ``deviation`` is the largest ``|interval - period|`` seen (exact, from the exact extremes).
    """

    period: float
    sync_period: LatencyStats
    deviation: float
    sources: tuple[SourceTiming, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "period": self.period,
            "sync_period": self.sync_period.to_dict(),
            "deviation": _json_float(self.deviation),
            "sources": [s.to_dict() for s in self.sources],
        }


class SyncTiming:
    """SYNC-to-frame latencies per source and SYNC intervals, matched by cycle counter.

    ``on_sync`` keeps the SYNC's timestamp under its counter; ``on_position`` subtracts the one
    of its own counter. Entries are forgotten half the counter range after their SYNC (the
    monitor's unwrap range), so a frame whose SYNC was lost is ``unmatched``, never matched to
    the SYNC one wrap earlier. A repeated or older SYNC counter (less than half the range
    behind) is not a new cycle and is ignored; a lost SYNC shows as a long interval.
    """

    def __init__(
        self,
        sources: Sequence[int],
        period: float,
        modulo: int,
        *,
        bins: int = BINS,
    ) -> None:
        if not (isinstance(modulo, int) and modulo >= 2):
            raise ConfigError(f"modulo: expected an integer >= 2, got {modulo!r}")
        resolution = resolution_for(period)
        self.period = float(period)
        self.modulo = modulo
        self.latency = {j: LatencyHistogram(resolution, bins) for j in sources}
        self.unmatched = dict.fromkeys(sources, 0)
        self.sync_period = LatencyHistogram(resolution, bins)
        self._sync_time = [math.nan] * modulo
        self._last_counter: int | None = None
        self._last_time = math.nan

    def on_sync(self, counter: int, timestamp: float) -> None:
        last = self._last_counter
        if last is not None:
            gap = (counter - last) % self.modulo
            half = self.modulo // 2
            if gap == 0 or gap >= half:
                return
            self.sync_period.add(timestamp - self._last_time)
            for c in range(last + 1, last + gap + 1):
                self._sync_time[(c + half) % self.modulo] = math.nan
        self._sync_time[counter % self.modulo] = timestamp
        self._last_counter, self._last_time = counter, timestamp

    def on_position(self, source: int, counter: int, timestamp: float) -> None:
        histogram = self.latency.get(source)
        if histogram is None:
            return
        t0 = self._sync_time[counter % self.modulo]
        if math.isnan(t0):
            self.unmatched[source] += 1
            return
        histogram.add(timestamp - t0)

    def summary(self, health: Mapping[int, SourceHealth] | None = None) -> SyncSummary:
        period = self.sync_period.stats()
        deviation = (
            math.nan
            if period.count == 0
            else max(period.max - self.period, self.period - period.min)
        )
        sources = []
        for j, histogram in self.latency.items():
            h = None if health is None else health.get(j)
            sources.append(
                SourceTiming(
                    j,
                    histogram.stats(),
                    self.unmatched[j],
                    -1 if h is None else h.missing,
                    -1 if h is None else h.late,
                )
            )
        return SyncSummary(self.period, period, deviation, tuple(sources))


# --- fault-to-status latency -------------------------------------------------------------------


class Stamped(Protocol):
    """A frame whose ``timestamp`` its sender sets when it goes out (a ``can.Message``)."""

    timestamp: float


@dataclass(frozen=True, slots=True)
class FaultEpisode:
    """One ``FAULT`` raised: from the first crossing to the status frame that carries it.

    ``sync_timestamp`` is the status cycle's SYNC (receive time), ``sent_timestamp`` the status
    frame's send time as its sender stamped it (NaN while it is not known).
    """

    agent: int
    crossing_cycle: int
    status_cycle: int
    sync_timestamp: float
    sent_timestamp: float = math.nan

    def __post_init__(self) -> None:
        if not (isinstance(self.agent, int) and self.agent >= 1):
            raise ConfigError(f"agent: expected an agent id >= 1, got {self.agent!r}")
        if not (
            isinstance(self.crossing_cycle, int)
            and isinstance(self.status_cycle, int)
            and self.crossing_cycle <= self.status_cycle
        ):
            raise ConfigError(
                "fault episode: expected integer cycles with crossing_cycle <= status_cycle,"
                f" got {self.crossing_cycle!r} and {self.status_cycle!r}"
            )

    @property
    def cycles(self) -> int:
        return self.status_cycle - self.crossing_cycle

    @property
    def seconds(self) -> float:
        """From the status cycle's SYNC to the status frame's send (NaN if not known)."""
        return self.sent_timestamp - self.sync_timestamp

    def to_dict(self) -> dict[str, Any]:
        return {
            "agent": self.agent,
            "crossing_cycle": self.crossing_cycle,
            "status_cycle": self.status_cycle,
            "cycles": self.cycles,
            "sync_timestamp": _json_float(self.sync_timestamp),
            "sent_timestamp": _json_float(self.sent_timestamp),
            "seconds": _json_float(self.seconds),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "fault episode") -> FaultEpisode:
        keys = ("agent", "crossing_cycle", "status_cycle", "sync_timestamp", "sent_timestamp")
        missing = [k for k in keys if k not in data]
        if missing:
            raise ConfigError(f"{where}: expected the keys {list(keys)}, missing {missing}")
        try:
            return cls(
                int(data["agent"]),
                int(data["crossing_cycle"]),
                int(data["status_cycle"]),
                _unjson_float(data["sync_timestamp"]),
                _unjson_float(data["sent_timestamp"]),
            )
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from exc


class FaultLatency:
    """Fault episodes derived from the :class:`CycleReport` stream, as the monitor decides.

    A component *exceeds* in a cycle it evaluated (state ``OK`` or ``FAULT``) when its residual
    leaves ``[lower, upper]``, which is what the monitor's k-of-n latch counts. The latch
    forgets a component's history when it is unavailable (``COMM_LOST``, ``DATA_INVALID``), so
    that clears the exceeding cycles kept here too; ``NOT_READY`` cycles count as not
    exceeding. When a component turns ``FAULT``, its first exceeding cycle among the last
    ``n`` is the episode's crossing.
    """

    def __init__(
        self,
        members: Sequence[int],
        upper: FloatArray,
        lower: FloatArray,
        n: int,
        *,
        keep: int = KEEP_EPISODES,
    ) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ConfigError(f"n: expected an integer >= 1, got {n!r}")
        self.members = tuple(members)
        up = np.asarray(upper, dtype=np.float64)
        lo = np.asarray(lower, dtype=np.float64)
        if up.shape != (len(self.members),) or lo.shape != up.shape:
            raise ConfigError(
                f"thresholds: expected {len(self.members)} upper and lower values,"
                f" got {up.shape} and {lo.shape}"
            )
        # Python floats: three comparisons per cycle are cheaper than numpy's on 3-vectors.
        self._bands = list(zip(up.tolist(), lo.tolist(), strict=True))
        self.n = n
        self._exceeding: list[deque[int]] = [deque(maxlen=n) for _ in self.members]
        self._fault = [False] * len(self.members)
        self.episodes: deque[FaultEpisode] = deque(maxlen=keep)
        self.raised = 0
        self._raised_now: list[FaultEpisode] = []
        self._unsent: list[tuple[Stamped, float, list[FaultEpisode]]] = []

    def on_report(self, report: CycleReport) -> bool:
        """Take one cycle's report; True when a ``FAULT`` was raised in it."""
        residual = report.residual.tolist()
        raised = False
        for q, state in enumerate(report.states):
            if state is AgentState.OK or state is AgentState.FAULT:
                up, lo = self._bands[q]
                r = residual[q]
                if r > up or r < lo:
                    self._exceeding[q].append(report.cycle)
                if state is AgentState.FAULT and not self._fault[q]:
                    window = [c for c in self._exceeding[q] if c > report.cycle - self.n]
                    crossing = window[0] if window else report.cycle
                    self._raised_now.append(
                        FaultEpisode(self.members[q], crossing, report.cycle, report.timestamp)
                    )
                    raised = True
            elif state is not AgentState.NOT_READY:
                self._exceeding[q].clear()
            self._fault[q] = state is AgentState.FAULT
        return raised

    def status_frame(self, frame: Stamped) -> None:
        """The status frame of the cycle just given to :meth:`on_report` that raised a fault.

        Its send time is read (:meth:`resolve`) once the sender has stamped it.
        """
        if self._raised_now:
            self._unsent.append((frame, frame.timestamp, self._raised_now))
            self._raised_now = []

    def resolve(self) -> None:
        """Complete the episodes whose status frame was stamped since :meth:`status_frame`."""
        if not (self._raised_now or self._unsent):
            return
        if self._raised_now:  # raised but no status frame given: the send time is unknown
            self._record(self._raised_now, math.nan)
            self._raised_now = []
        still = []
        for frame, before, episodes in self._unsent:
            if frame.timestamp != before:
                self._record(episodes, float(frame.timestamp))
            else:
                still.append((frame, before, episodes))
        self._unsent = still

    def _record(self, episodes: Iterable[FaultEpisode], sent: float) -> None:
        for e in episodes:
            self.episodes.append(
                FaultEpisode(e.agent, e.crossing_cycle, e.status_cycle, e.sync_timestamp, sent)
            )
            self.raised += 1

    @property
    def total(self) -> int:
        """Every episode raised so far, kept or not, sent or not."""
        return self.raised + len(self._raised_now) + sum(len(e) for _, _, e in self._unsent)

    def summary(self) -> tuple[FaultEpisode, ...]:
        """The kept episodes, then those whose status frame is not stamped yet (NaN send)."""
        self.resolve()
        waiting = [e for _, _, episodes in self._unsent for e in episodes]
        return (*self.episodes, *waiting)


# --- the gateway's telemetry -----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TimingSummary:
    """Every timing figure of one gateway at one moment (what is printed, recorded, written).

    ``faults_raised`` counts every episode; ``faults`` holds the latest :data:`KEEP_EPISODES`
    (and any whose status frame was not sent yet).
    """

    agent: int
    sync: SyncSummary
    faults: tuple[FaultEpisode, ...]
    faults_raised: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "agent": self.agent,
            **self.sync.to_dict(),
            "faults_raised": self.faults_raised,
            "faults": [e.to_dict() for e in self.faults],
        }


class GatewayTelemetry:
    """The timing figures of one gateway: :class:`SyncTiming` and :class:`FaultLatency`.

    Fed by :class:`gateway.runtime.node.GatewayNode` with every SYNC and monitored position
    frame (counter and receive timestamp), every cycle report and the status frames that
    raise a fault.
    """

    def __init__(self, sync: SyncTiming, faults: FaultLatency, agent: int) -> None:
        self.sync = sync
        self.faults = faults
        self.agent = agent

    @classmethod
    def for_monitor(cls, monitor: GatewayMonitor) -> GatewayTelemetry:
        dt = monitor.filter.design.dt
        if dt is None:
            raise ConfigError(f"agent {monitor.agent_id}: expected a discrete design, got dt=None")
        return cls(
            SyncTiming(monitor.members, dt, monitor.counters.cycle.modulo),
            FaultLatency(
                monitor.members, monitor.upper, monitor.lower, monitor.latch.persistence.n
            ),
            monitor.agent_id,
        )

    def summary(self, health: Mapping[int, SourceHealth] | None = None) -> TimingSummary:
        faults = self.faults.summary()
        return TimingSummary(self.agent, self.sync.summary(health), faults, self.faults.total)


def _json_float(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _unjson_float(x: Any) -> float:
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ValueError(f"expected a number or null, got {x!r}")
    return float(x)
