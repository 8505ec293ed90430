"""Detection outcome of a simulated run: what each gateway decided about each agent."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gateway.fdi.decision import alarms, exceedances
from gateway.fdi.thresholds import Thresholds
from gateway.model.agents import FloatArray
from gateway.sim.simulate import SimulationResult


@dataclass(frozen=True, slots=True)
class Outcome:
    """One row of the summary table: gateway ``agent`` about monitored agent ``monitored``.

    Judged per fault interval of ``monitored`` (each maximal stretch of cycles where its fault
    is present; a fault that ends and comes back is two): an alarm on an agent while it is
    faulty is right, while it is healthy is wrong.

    * ``onset``, ``detected_at``: the first interval's start and the first alarm inside it
      (``None``: no fault, or that interval not detected).
    * ``missed``: intervals of ``monitored`` with no alarm on it inside them.
    * ``isolated``: every interval detected, and inside none of them an alarm on another
      component that rose while that agent was healthy (``None``: ``monitored`` had no fault).
    * ``false_alarms``: alarm onsets on this component while ``monitored`` was healthy. An
      alarm that rose during a fault is that fault's until it drops, also after the fault
      ended (the filter's residual decays; fault confirmation holds a verdict on purpose).
    """

    agent: int
    monitored: int
    run: int
    onset: float | None
    detected_at: float | None
    false_alarms: int
    isolated: bool | None
    missed: int = 0

    @property
    def delay(self) -> float | None:
        if self.onset is None or self.detected_at is None:
            return None
        return self.detected_at - self.onset


def rising_edges(alarm: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Where an alarm rises, along axis 0 (an alarm up at cycle 0 rises there)."""
    before = np.concatenate([np.zeros_like(alarm[:1]), alarm[:-1]], axis=0)
    return np.asarray(alarm & ~before)


def false_alarm_cycles(alarm: NDArray[np.bool_], healthy: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The cycles of the alarm episodes (maximal runs of a 1-D ``alarm``) that rose while the
    agent was ``healthy``; an episode that rose during a fault is that fault's until it drops."""
    rising = rising_edges(alarm)
    episode = np.cumsum(rising)  # 0 before the first episode
    rose_healthy = np.concatenate([[False], healthy[rising]])
    return np.asarray(alarm & rose_healthy[episode])


def fault_intervals(faulty: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[start, end)`` cycle ranges of each maximal run of ``True`` in a 1-D mask."""
    edges = np.diff(np.concatenate([[0], faulty.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def alarm_series(result: SimulationResult, thresholds: Thresholds) -> dict[int, NDArray[np.bool_]]:
    """Alarm state per gateway, ``(cycles, runs, m)``."""
    out: dict[int, NDArray[np.bool_]] = {}
    for i, r in result.residuals.items():
        th = thresholds.gateways[i]
        exceed = exceedances(r, th.upper, th.lower)
        warm = round(thresholds.warmup / _dt(result))
        exceed[:warm] = False
        out[i] = alarms(exceed, thresholds.persistence)
    return out


def _dt(result: SimulationResult) -> float:
    t = result.signals.t
    return float(t[1] - t[0])


def evaluate(result: SimulationResult, thresholds: Thresholds) -> list[Outcome]:
    """Rows for every gateway, monitored agent and run of an offline simulation."""
    return outcomes(
        result.signals.t,
        alarm_series(result, thresholds),
        result.members,
        result.signals.faulty,
        result.signals.agent_ids,
    )


def outcomes(
    t: FloatArray,
    alarm: Mapping[int, NDArray[np.bool_]],
    members: Mapping[int, tuple[int, ...]],
    faulty: NDArray[np.bool_],
    agent_ids: tuple[int, ...],
) -> list[Outcome]:
    """Outcome rows (:class:`Outcome`) from alarm states ``(cycles, runs, m)`` per gateway.

    ``faulty`` is ``(cycles, runs, agents)``: where each agent's fault is present
    (:attr:`gateway.sim.scenario.Signals.faulty`). The one judge of the offline simulation,
    the HIL run and its replay (alarms read off the bus).
    """
    rows: list[Outcome] = []
    for i, gateway_alarm in alarm.items():
        gateway_members = members[i]
        columns = [agent_ids.index(j) for j in gateway_members]
        for run in range(gateway_alarm.shape[1]):
            healthy = ~faulty[:, run, columns]  # (cycles, m), in the gateway's member order
            wrong = np.stack(
                [
                    false_alarm_cycles(gateway_alarm[:, run, q], healthy[:, q])
                    for q in range(len(gateway_members))
                ],
                axis=-1,
            )
            for q, j in enumerate(gateway_members):
                a = gateway_alarm[:, run, q]
                false_alarms = int(np.sum(rising_edges(a) & healthy[:, q]))
                intervals = fault_intervals(~healthy[:, q])
                onset: float | None = None
                detected: float | None = None
                isolated: bool | None = None
                missed = 0
                if intervals:
                    hits = [np.nonzero(a[start:end])[0] for start, end in intervals]
                    missed = sum(h.size == 0 for h in hits)
                    first, first_hits = intervals[0][0], hits[0]
                    onset = float(t[first])
                    detected = float(t[first + first_hits[0]]) if first_hits.size else None
                    blamed_wrongly = any(
                        bool(np.any(np.delete(wrong[start:end], q, axis=1)))
                        for start, end in intervals
                    )
                    isolated = missed == 0 and not blamed_wrongly
                rows.append(Outcome(i, j, run, onset, detected, false_alarms, isolated, missed))
    return rows


def summary_ok(rows: list[Outcome]) -> bool:
    """Every fault detected and isolated, no false alarm anywhere."""
    return all(r.false_alarms == 0 and (r.onset is None or bool(r.isolated)) for r in rows)


def false_alarm_count(rows: list[Outcome]) -> int:
    return sum(r.false_alarms for r in rows)


def by_gateway(rows: list[Outcome]) -> Mapping[int, list[Outcome]]:
    grouped: dict[int, list[Outcome]] = {}
    for r in rows:
        grouped.setdefault(r.agent, []).append(r)
    return grouped
