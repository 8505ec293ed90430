"""Thresholds calibrated to a false-alarm target: every method at the same alarm rate.

The sup/inf rule (equation (41), :mod:`gateway.fdi.thresholds`) puts each method's band where its
own fault-free residual happened to peak; methods whose peaks vary more from run to run then
alarm more on fresh seeds, and their detection rates are not comparable. Here each method's
band is instead placed so that, on the same fault-free calibration runs, it raises at most
``allowed = floor(target · hours)`` alarms (any agent):

1. Each agent's residual is normalised by its calibration band: two-sided methods by its
   centre ``c = (sup + inf) / 2`` and half-width ``h = (sup - inf) / 2``, ``e = |r - c| / h``;
   one-sided ones (a chi-square statistic, ``r >= 0``) by ``e = r / sup``. So ``e <= 1``.
2. One *level* ``κ`` per method, common to its agents, gives the bands ``c ± κ h``
   (two-sided) or ``[-κ sup, κ sup]`` (one-sided: the lower bound is never reached as
   ``r >= 0``). ``κ`` is the smallest level at which, and at every level above which (scanned
   down in 1 % steps, then bisected), the calibration runs raise at most ``allowed`` alarms.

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

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.model.agents import FloatArray

Series = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Normalised:
    """Normalised residuals of one method, ``(agents, runs, cycles + n)``, zero-padded.

    Each row ends with ``n`` zero cycles so that no cluster spans two runs or two agents.
    """

    e: Series
    centre: FloatArray
    half: FloatArray
    one_sided: bool
    persistence: Persistence


def normalise(
    chunks: Sequence[FloatArray], persistence: Persistence, *, one_sided: bool
) -> Normalised:
    """Normalise fault-free residual chunks ``(cycles, runs_c, agents)`` (warm-up removed)."""
    if not chunks:
        raise ConfigError("calibration: expected at least one batch of residuals, got none")
    cycles, _, agents = chunks[0].shape
    if any(c.ndim != 3 or c.shape[0] != cycles or c.shape[2] != agents for c in chunks):
        raise ConfigError(
            f"calibration: expected residual batches of shape ({cycles}, runs, {agents}),"
            f" got {[c.shape for c in chunks]}"
        )
    sup = np.max([c.max(axis=(0, 1)) for c in chunks], axis=0).astype(float)
    inf = np.min([c.min(axis=(0, 1)) for c in chunks], axis=0).astype(float)
    tiny = np.finfo(float).tiny
    if one_sided and np.any(inf < 0):
        raise ConfigError(
            f"calibration: a one-sided statistic must be >= 0, got minima {inf.tolist()}"
        )
    if one_sided:
        centre = np.zeros(agents)
        half = np.maximum(sup, tiny)
    else:
        centre = (sup + inf) / 2.0
        half = np.maximum((sup - inf) / 2.0, tiny)
    runs = sum(c.shape[1] for c in chunks)
    e = np.zeros((agents, runs, cycles + persistence.n), dtype=float)
    start = 0
    for c in chunks:
        block = (c - centre) / half if one_sided else np.abs(c - centre) / half
        e[:, start : start + c.shape[1], :cycles] = np.transpose(block, (2, 1, 0))
        start += c.shape[1]
    for array in (e, centre, half):
        array.setflags(write=False)
    return Normalised(e, centre, half, one_sided, persistence)


def alarm_count(e: Series, level: float, persistence: Persistence) -> int:
    """Alarm onsets of :func:`gateway.fdi.decision.alarms` on ``e > level``, rows zero-padded."""
    idx = np.flatnonzero(e > level)
    if idx.size < persistence.k:
        return 0
    cluster = np.cumsum(np.concatenate([[True], np.diff(idx) > persistence.n])) - 1
    k = persistence.k
    dense = idx[k - 1 :] - idx[: idx.size - k + 1] <= persistence.n - 1
    return int(np.unique(cluster[: idx.size - k + 1][dense]).size)


def level_for(norm: Normalised, allowed: int, *, step: float = 0.01, rtol: float = 1e-4) -> float:
    """Smallest level with at most ``allowed`` alarms there and at every scanned level above."""
    if allowed < 0:
        raise ConfigError(f"allowed alarms: expected >= 0, got {allowed}")
    top = float(norm.e.max())
    if top <= 0.0:
        return 1.0
    passing = top  # nothing exceeds the peak
    level = top
    while True:
        level *= 1.0 - step
        if level < 1e-6 * top:
            return passing * (1.0 + 1e-9)  # every level down to 1e-6 of the peak is within
        if alarm_count(norm.e, level, norm.persistence) > allowed:
            break
        passing = level
    failing = level
    while passing / failing - 1.0 > rtol:
        mid = math.sqrt(passing * failing)
        if alarm_count(norm.e, mid, norm.persistence) > allowed:
            failing = mid
        else:
            passing = mid
    # e and the bands round differently: keep clear of a residual sitting exactly on the level.
    return passing * (1.0 + 1e-9)


def bands_at(norm: Normalised, level: float) -> tuple[FloatArray, FloatArray]:
    """``(upper, lower)`` per agent for ``level``."""
    if norm.one_sided:
        return level * norm.half, -level * norm.half
    return norm.centre + level * norm.half, norm.centre - level * norm.half


def allowed_alarms(target_per_hour: float, hours: float) -> int:
    """``floor(target · hours)``: the alarms the calibration runs may raise."""
    return math.floor(target_per_hour * hours + 1e-9)
