"""Detection outcome of a simulated run: what each gateway decided about each agent."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gateway.fdi.decision import alarms, exceedances
from gateway.fdi.thresholds import Thresholds
from gateway.model.agents import FloatArray
from gateway.sim.scenario import Scenario
from gateway.sim.simulate import SimulationResult


@dataclass(frozen=True, slots=True)
class Outcome:
    """One row of the summary table: gateway ``agent`` about monitored agent ``monitored``.

    ``isolated`` is true when the fault was detected on its own component and no component of
    a fault-free agent alarmed from the onset to the end of the run. ``false_alarms`` counts
    alarm onsets on this component while agent ``monitored`` was fault-free.
    """

    agent: int
    monitored: int
    run: int
    onset: float | None
    detected_at: float | None
    false_alarms: int
    isolated: bool | None

    @property
    def delay(self) -> float | None:
        if self.onset is None or self.detected_at is None:
            return None
        return self.detected_at - self.onset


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


def evaluate(result: SimulationResult, thresholds: Thresholds, scenario: Scenario) -> list[Outcome]:
    """Rows for every gateway, monitored agent and run of an offline simulation."""
    return outcomes(
        result.signals.t,
        alarm_series(result, thresholds),
        result.members,
        result.signals.faulty,
        result.signals.agent_ids,
        scenario.fault_onsets(),
    )


def outcomes(
    t: FloatArray,
    alarm: Mapping[int, NDArray[np.bool_]],
    members: Mapping[int, tuple[int, ...]],
    faulty: NDArray[np.bool_],
    agent_ids: tuple[int, ...],
    onsets: Mapping[int, float],
) -> list[Outcome]:
    """Outcome rows from alarm states ``(cycles, runs, m)`` per gateway.

    ``faulty`` is ``(cycles, runs, agents)``: where each agent's fault is active. The same
    function rates the offline simulation and the HIL run (alarms read off the bus).
    """
    rows: list[Outcome] = []
    for i, gateway_alarm in alarm.items():
        gateway_members = members[i]
        for run in range(gateway_alarm.shape[1]):
            for q, j in enumerate(gateway_members):
                a = gateway_alarm[:, run, q]
                healthy = ~faulty[:, run, agent_ids.index(j)]
                rising = a & ~np.concatenate([[False], a[:-1]])
                # An alarm that is still up when the fault ends is the fault's, not a new one.
                false_alarms = int(np.sum(rising & healthy))
                onset = onsets.get(j)
                detected: float | None = None
                isolated: bool | None = None
                if onset is not None:
                    hits = np.nonzero(a & (t >= onset))[0]
                    detected = float(t[hits[0]]) if hits.size else None
                    start = int(np.searchsorted(t, onset))
                    others_ok = True
                    for q2, j2 in enumerate(gateway_members):
                        if j2 != j:
                            wrong = (
                                gateway_alarm[start:, run, q2]
                                & ~faulty[start:, run, agent_ids.index(j2)]
                            )
                            others_ok &= not bool(np.any(wrong))
                    isolated = detected is not None and others_ok
                rows.append(Outcome(i, j, run, onset, detected, false_alarms, isolated))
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
