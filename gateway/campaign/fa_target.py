"""Thresholds calibrated to a false-alarm target, on as many fault-free hours as wanted.

The sup/inf rule (equation (41), :mod:`gateway.fdi.thresholds`) puts each method's band where its
own fault-free residual happened to peak; methods whose peaks vary more from run to run then
alarm more on fresh seeds, and their detection rates are not comparable. Here each agent's
band of each method is instead placed so that, on the fault-free calibration runs, it raises
at most its share ``allowed = floor(target · hours / agents)`` of the alarms:

1. Each agent's statistic is normalised by a :class:`Scale` taken from a reference batch of
   calibration runs: two-sided methods by the centre ``c = (sup + inf) / 2`` and half-width
   ``h = (sup - inf) / 2`` of that batch, ``e = |r - c| / h``; one-sided ones (a chi-square
   statistic or a CUSUM, ``r >= 0``) by ``e = r / sup``.
2. Each batch of calibration runs keeps, per agent, only its :class:`Exceedances`: the cycles
   whose ``e`` is above a floor, at most ``budget`` of them (the floor is raised to keep
   within it). Memory and result files are then bounded by the budget, not by the hours.
3. One *level* ``κ`` per agent gives its band ``c ± κ h`` (two-sided) or ``[-κ sup, κ sup]``
   (one-sided). ``κ`` is the smallest level at which, and at every level above which (scanned
   down in 1 % steps, then bisected), the merged exceedances raise at most ``allowed``
   alarms. The scan never goes below the highest floor of the batches: below it the kept
   cycles no longer hold every exceedance (the level is then *at the floor*, and raises fewer
   alarms than allowed).

The alarm count at a level is exact, not a histogram estimate: with the ``k``-of-``n``
persistence and hysteresis of :func:`gateway.fdi.decision.alarms`, an alarm is raised once per
*cluster* of exceedances (exceeding cycles less than ``n + 1`` apart: no clearing ``n``-cycle
quiet window between them) that holds ``k`` exceedances within ``n`` cycles. Counting clusters
needs only the exceeding cycles, which are few near the chosen level.

No I/O: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.model.agents import FloatArray

Index = NDArray[np.int64]

TARGET_RATIOS = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""The false-alarm targets the level is swept over, as multiples of the campaign's target:
the detection-against-false-alarm curves. The campaign's own target is the ratio 1."""
FLOOR = 0.25
"""Exceedances are kept above this normalised level at least (1 = the reference batch's peak)."""
BUDGET = 2000
"""Most exceedances a batch keeps per agent and method."""


@dataclass(frozen=True, slots=True)
class Scale:
    """How one method's statistic is normalised, per agent (``agent_ids`` order)."""

    centre: FloatArray
    half: FloatArray
    one_sided: bool

    @classmethod
    def of(cls, residuals: FloatArray, *, one_sided: bool) -> Scale:
        """The scale of fault-free ``residuals`` ``(cycles, runs, agents)`` (warm-up removed)."""
        if residuals.ndim != 3 or residuals.shape[0] == 0 or residuals.shape[1] == 0:
            raise ConfigError(
                f"calibration: expected residuals of shape (cycles, runs, agents), got"
                f" {residuals.shape}"
            )
        sup = residuals.max(axis=(0, 1)).astype(float)
        inf = residuals.min(axis=(0, 1)).astype(float)
        tiny = np.finfo(float).tiny
        if one_sided and np.any(inf < 0):
            raise ConfigError(
                f"calibration: a one-sided statistic must be >= 0, got minima {inf.tolist()}"
            )
        if one_sided:
            return cls(np.zeros(sup.shape), np.maximum(sup, tiny), True)
        return cls((sup + inf) / 2.0, np.maximum((sup - inf) / 2.0, tiny), False)

    def normalise(self, residuals: FloatArray) -> FloatArray:
        """``e`` ``(cycles, runs, agents)`` of ``residuals`` (see the module docstring)."""
        if self.one_sided:
            return (residuals - self.centre) / self.half
        return np.abs(residuals - self.centre) / self.half

    def bands(self, levels: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(upper, lower)`` per agent for per-agent ``levels``."""
        if self.one_sided:
            return levels * self.half, -levels * self.half
        return self.centre + levels * self.half, self.centre - levels * self.half

    def to_dict(self) -> dict[str, Any]:
        return {
            "centre": self.centre.tolist(),
            "half": self.half.tolist(),
            "one_sided": self.one_sided,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scale:
        return cls(np.array(data["centre"]), np.array(data["half"]), bool(data["one_sided"]))


@dataclass(frozen=True, slots=True)
class Exceedances:
    """The cycles of one agent's normalised statistic above ``floor``, over ``runs`` runs.

    A cycle is at ``index = run · stride + cycle``, with ``stride`` the run's cycles plus the
    persistence window ``n``: no cluster of exceedances spans two runs.
    """

    index: Index  # increasing
    e: FloatArray
    floor: float
    runs: int
    stride: int

    @classmethod
    def of(
        cls, e: FloatArray, persistence: Persistence, *, floor: float = FLOOR, budget: int = BUDGET
    ) -> Exceedances:
        """The exceedances of ``e`` ``(cycles, runs)`` above ``floor``, at most ``budget`` of them
        (the floor raised to the next value below the kept ones when there are more)."""
        if e.ndim != 2:
            raise ConfigError(f"exceedances: expected e of shape (cycles, runs), got {e.shape}")
        if budget < 1:
            raise ConfigError(f"exceedances: expected a budget >= 1, got {budget}")
        cycles, runs = e.shape
        flat = np.ascontiguousarray(e.T).reshape(-1)  # run-major
        where = np.flatnonzero(flat > floor)
        values = flat[where]
        if where.size > budget:
            floor = float(np.partition(values, where.size - budget - 1)[where.size - budget - 1])
            keep = values > floor
            where, values = where[keep], values[keep]
        run, cycle = np.divmod(where, cycles)
        stride = cycles + persistence.n
        return cls((run * stride + cycle).astype(np.int64), values, float(floor), runs, stride)

    @classmethod
    def merge(cls, parts: Sequence[Exceedances]) -> Exceedances:
        """One set over the runs of ``parts``, in order; its floor is their highest."""
        if not parts:
            raise ConfigError("exceedances: expected at least one batch to merge, got none")
        strides = {p.stride for p in parts}
        if len(strides) != 1:
            raise ConfigError(
                f"exceedances: expected batches of runs of one length, got strides {strides}"
            )
        stride = strides.pop()
        offsets = np.cumsum([0] + [p.runs for p in parts[:-1]]) * stride
        return cls(
            np.concatenate([p.index + o for p, o in zip(parts, offsets, strict=True)]),
            np.concatenate([p.e for p in parts]),
            max(p.floor for p in parts),
            sum(p.runs for p in parts),
            stride,
        )

    def alarms(self, level: float, persistence: Persistence) -> int:
        """Alarm onsets of :func:`gateway.fdi.decision.alarms` on ``e > level`` (``level`` at or
        above the floor: below it, cycles that exceed it may not be kept)."""
        if level < self.floor:
            raise ConfigError(
                f"alarm count: expected a level >= the floor {self.floor:.6g} of the kept"
                f" exceedances, got {level:.6g}"
            )
        return cluster_count(self.index[self.e > level], persistence)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index.tolist(),
            "e": self.e.tolist(),
            "floor": self.floor,
            "runs": self.runs,
            "stride": self.stride,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Exceedances:
        return cls(
            np.array(data["index"], dtype=np.int64),
            np.array(data["e"], dtype=float),
            float(data["floor"]),
            int(data["runs"]),
            int(data["stride"]),
        )


def cluster_count(idx: Index, persistence: Persistence) -> int:
    """Alarm onsets of the ``k``-of-``n`` latch whose exceeding cycles are ``idx`` (increasing)."""
    k, n = persistence.k, persistence.n
    if idx.size < k:
        return 0
    cluster = np.cumsum(np.concatenate([[True], np.diff(idx) > n])) - 1
    dense = idx[k - 1 :] - idx[: idx.size - k + 1] <= n - 1
    return int(np.unique(cluster[: idx.size - k + 1][dense]).size)


def latch_onsets(exceed: NDArray[np.bool_], persistence: Persistence) -> int:
    """Alarm onsets of :func:`gateway.fdi.decision.alarms` on ``exceed`` ``(cycles, runs)``,
    summed over the runs, from the exceeding cycles alone (what the validation runs count at
    every swept level, without running the latch)."""
    cycles = exceed.shape[0]
    run, cycle = np.nonzero(exceed.T)  # run-major, increasing
    return cluster_count((run * (cycles + persistence.n) + cycle).astype(np.int64), persistence)


@dataclass(frozen=True, slots=True)
class Level:
    """One agent's level for an allowed number of alarms, and what it raises there."""

    level: float
    alarms: int
    allowed: int
    at_floor: bool  # no lower level could be judged: fewer alarms than allowed, maybe


def level_for(
    ex: Exceedances,
    allowed: int,
    persistence: Persistence,
    *,
    step: float = 0.01,
    rtol: float = 1e-4,
) -> Level:
    """Smallest level, not below the floor, with at most ``allowed`` alarms there and at every
    scanned level above."""
    if allowed < 0:
        raise ConfigError(f"allowed alarms: expected >= 0, got {allowed}")
    floor = ex.floor
    top = float(ex.e.max()) if ex.e.size else floor
    if top <= floor:
        return Level(max(floor, 0.0), 0, allowed, at_floor=True)
    passing = top  # nothing exceeds the peak
    level = top
    while True:
        level *= 1.0 - step
        if level <= floor:
            level = floor
            count = ex.alarms(floor, persistence)
            if count <= allowed:
                return Level(floor, count, allowed, at_floor=True)
            break
        if ex.alarms(level, persistence) > allowed:
            break
        passing = level
    failing = level
    while passing / failing - 1.0 > rtol:
        mid = math.sqrt(passing * failing)
        if ex.alarms(mid, persistence) > allowed:
            failing = mid
        else:
            passing = mid
    # e and the bands round differently: keep clear of a statistic sitting exactly on the level.
    passing *= 1.0 + 1e-9
    return Level(passing, ex.alarms(passing, persistence), allowed, at_floor=False)


def allowed_alarms(target_per_hour: float, hours: float, agents: int = 1) -> int:
    """``floor(target · hours / agents)``: the alarms each agent's calibration runs may raise
    (the target is for all agents together; each agent gets an equal share)."""
    if agents < 1:
        raise ConfigError(f"allowed alarms: expected at least one agent, got {agents}")
    return math.floor(target_per_hour * hours / agents + 1e-9)
