"""Diagnosis-quality metrics from alarm states: pure functions, no I/O.

Definitions (the campaign report repeats them):

* A run with a fault of agent ``j`` active on ``[onset, end)`` is *detected* when agent
  ``j``'s alarm is up on some cycle of that window; the *delay* is the first such cycle's time
  minus the onset.
* The agents *blamed* in a run are those whose alarm is up on some cycle of the fault window;
  the run is *isolated* when that set is exactly ``{j}``. The confusion matrix counts, for each
  true faulty agent, every blamed agent, and ``none`` when no agent was blamed; the campaign
  keeps one pooled over every fault kind and size and one per (kind, size). In percent, a cell
  is of the faulty agent's runs: a run that blames several agents counts in several cells, so a
  row can add up to more than 100 %.
* False alarms are alarm onsets (rising edges, any agent) in fault-free runs; their rate per
  hour of fault-free operation has an exact one-sided 95 % Poisson upper bound
  ``chi2.ppf(0.95, 2 (n + 1)) / 2 / hours``.
* The smallest size detected in 95 % of runs is the smallest size of the grid whose detection
  rate is at least 0.95 (``None`` when there is none).
* Lorden's bound (:func:`lorden_bounds`) is the least mean delay any test held to the
  false-alarm target can have for a step of the residual, given that residual's own noise
  (its whitening); a method's mean delay over the bound is how far it is from the optimum.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.fdi.sequential import lorden_delay, signature_delay
from gateway.model.agents import FloatArray
from gateway.sim.outcome import rising_edges

NONE = "none"

Cell = TypeVar("Cell", bound=Hashable)


@dataclass(frozen=True, slots=True)
class RunOutcome:
    """One fault run of one method: when the fault was found, whom the method blamed."""

    detected_at: float | None
    delay: float | None
    blamed: tuple[int, ...]
    isolated: bool


def fault_outcomes(
    t: FloatArray,
    alarm: NDArray[np.bool_],
    agent_ids: Sequence[int],
    faulty_agent: int,
    onset: float,
    end: float | None = None,
) -> list[RunOutcome]:
    """Outcome of every run of ``alarm`` ``(cycles, runs, agents)``."""
    if alarm.ndim != 3 or alarm.shape[2] != len(agent_ids) or alarm.shape[0] != t.shape[0]:
        raise ConfigError(
            f"alarm: expected shape ({t.shape[0]}, runs, {len(agent_ids)}), got {alarm.shape}"
        )
    ids = tuple(agent_ids)
    window = (t >= onset) & (t < (np.inf if end is None else end))
    c = ids.index(faulty_agent)
    rows: list[RunOutcome] = []
    for run in range(alarm.shape[1]):
        during = alarm[window, run, :]
        hits = np.nonzero(during[:, c])[0]
        detected = float(t[window][hits[0]]) if hits.size else None
        blamed = tuple(j for q, j in enumerate(ids) if bool(during[:, q].any()))
        rows.append(
            RunOutcome(
                detected_at=detected,
                delay=None if detected is None else detected - onset,
                blamed=blamed,
                isolated=blamed == (faulty_agent,),
            )
        )
    return rows


def alarm_onsets(alarm: NDArray[np.bool_]) -> int:
    """Number of rising edges of ``alarm`` along axis 0 (an alarm up at cycle 0 counts)."""
    return int(np.sum(rising_edges(alarm)))


@dataclass(frozen=True, slots=True)
class FalseAlarmRate:
    count: int
    hours: float

    @property
    def per_hour(self) -> float:
        return self.count / self.hours

    @property
    def upper95(self) -> float:
        """Exact one-sided 95 % Poisson upper bound of the rate."""
        from scipy.stats import chi2  # noqa: PLC0415 (slow import; only here)

        return float(chi2.ppf(0.95, 2 * (self.count + 1)) / 2.0 / self.hours)

    def to_dict(self) -> dict[str, float]:
        """What the summary keeps: count, hours, per hour and its 95 % bound."""
        return {
            "count": self.count,
            "hours": self.hours,
            "per_hour": self.per_hour,
            "upper95_per_hour": self.upper95,
        }


def detection_rate(rows: Sequence[RunOutcome]) -> float:
    return sum(r.detected_at is not None for r in rows) / len(rows) if rows else float("nan")


def isolation_accuracy(rows: Sequence[RunOutcome]) -> float:
    return sum(r.isolated for r in rows) / len(rows) if rows else float("nan")


def delay_stats(rows: Sequence[RunOutcome]) -> tuple[float | None, float | None]:
    """Mean and 95th percentile (linear interpolation) of the delays of detected runs."""
    delays = [r.delay for r in rows if r.delay is not None]
    if not delays:
        return None, None
    return float(np.mean(delays)), float(np.percentile(delays, 95))


def confusion(
    rows_by_agent: Mapping[int, Sequence[RunOutcome]], agent_ids: Sequence[int]
) -> dict[int, dict[str, int]]:
    """``matrix[true agent][blamed agent or 'none']``: counts over runs."""
    matrix: dict[int, dict[str, int]] = {}
    for j, rows in rows_by_agent.items():
        counts = {str(b): 0 for b in agent_ids} | {NONE: 0}
        for r in rows:
            for b in r.blamed:
                counts[str(b)] += 1
            if not r.blamed:
                counts[NONE] += 1
        matrix[j] = counts
    return matrix


def confusion_by_cell(
    rows_by_cell: Mapping[Cell, Mapping[int, Sequence[RunOutcome]]], agent_ids: Sequence[int]
) -> dict[Cell, dict[int, dict[str, int]]]:
    """One :func:`confusion` matrix per cell (a fault kind and size, say), in the same order."""
    return {cell: confusion(by_agent, agent_ids) for cell, by_agent in rows_by_cell.items()}


def percent_of_runs(counts: Mapping[str, int], runs: int) -> dict[str, float]:
    """A confusion row in percent of the faulty agent's ``runs`` (NaN when it had none)."""
    return {b: 100.0 * n / runs if runs else float("nan") for b, n in counts.items()}


def smallest_detected(rates: Mapping[float, float], level: float = 0.95) -> float | None:
    """Smallest size whose detection rate is at least ``level``."""
    ok = [size for size, rate in rates.items() if rate >= level]
    return min(ok) if ok else None


def lorden_bounds(
    gain: Mapping[int, float],
    step_sizes: Sequence[float],
    signatures: Mapping[str, Mapping[str, Mapping[int, FloatArray]]],
    target_per_hour: float,
    frame_period: float,
) -> dict[str, Any]:
    """Lower bounds on the mean delay, in seconds, per agent, for a test held to
    ``target_per_hour`` false alarms per hour over all agents (so each agent's mean time to a
    false alarm is ``len(gain) / target`` hours):

    * ``steady[size][agent]``, for each step size: Lorden's, for a change of the whitened mean
      by the step's steady shift ``gain[j] * size``
      (:attr:`gateway.fdi.sequential.Whitening.gain`; the deployed filter's steady fault gain
      is 1): what a test for a change of unknown size is measured against;
    * ``signature[kind][size][agent]``: the same information count for the fault's actual
      whitened signature ``signatures[kind][size][j]``
      (:func:`gateway.fdi.sequential.fault_signature`): the filter's transient at a step's
      onset carries information a test matched to it could use, and an oscillation has no
      steady shift at all. ``None`` when the information does not reach the bound within the
      signature (the fault window).

    Sizes are keyed as the summary keys them (``repr``), agents as strings."""
    if not (target_per_hour > 0 and math.isfinite(target_per_hour)):
        raise ConfigError(f"Lorden bound: expected a target > 0 per hour, got {target_per_hour!r}")
    arl = len(gain) * 3600.0 / target_per_hour / frame_period
    agents = sorted(gain)

    def seconds(cycles: float) -> float | None:
        return None if math.isinf(cycles) else cycles * frame_period

    return {
        "arl_cycles": arl,
        "frame_period": frame_period,
        "gain": {str(j): gain[j] for j in agents},
        "steady": {
            repr(s): {str(j): lorden_delay(abs(gain[j]) * s, arl) * frame_period for j in agents}
            for s in step_sizes
        },
        "signature": {
            kind: {
                size: {str(j): seconds(signature_delay(theta, arl)) for j, theta in by.items()}
                for size, by in sizes.items()
            }
            for kind, sizes in signatures.items()
        },
    }
