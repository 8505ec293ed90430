"""What the commands show: the progress line, fixed-width tables, the detection table."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from gateway.fdi.telemetry import FaultEpisode, LatencyStats, SyncSummary, TimingSummary
from gateway.model.system import SystemConfig
from gateway.runtime.node import StatusObserver
from gateway.runtime.rig import bus_outcomes
from gateway.sim.bus_faults import BusFaultRule, RuleCounts
from gateway.sim.outcome import Outcome
from gateway.sim.scenario import Scenario, Signals
from gateway.workflows import Reporter

# --- progress ----------------------------------------------------------------------------------


class ProgressLine:
    """``update(done, total)`` redraws ``label [#####.....] 50% 1.2 s`` in place on a TTY; in
    a log (CI) it writes a line at every 10 % so the log stays readable."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.started = time.perf_counter()
        self._last_decile = -1

    def update(self, done: int, total: int, note: str = "") -> None:
        fraction = done / total if total else 1.0
        elapsed = time.perf_counter() - self.started
        if self.tty:
            width = 30
            bar = "#" * int(width * fraction) + "." * (width - int(width * fraction))
            self.stream.write(
                f"\r{self.label} [{bar}] {fraction:4.0%} {elapsed:6.1f} s {note}"[:120].ljust(80)
            )
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()
            return
        decile = int(fraction * 10)
        if decile != self._last_decile:
            self._last_decile = decile
            self.stream.write(f"{self.label}: {fraction:4.0%} ({elapsed:.1f} s) {note}\n")
            self.stream.flush()

    def message(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r" + f"{self.label}: {text}"[:120].ljust(80))
        else:
            self.stream.write(f"{self.label}: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _note(text: str) -> None:
    print(text, file=sys.stderr)


REPORTER = Reporter(progress=ProgressLine, note=_note)
"""What the use cases (:mod:`gateway.workflows`) report goes to stderr: progress and notes."""


def note_bus_faults_not_applied(node: str, scenario: Scenario, path: Path | None) -> None:
    """A node on a real bus cannot apply a scenario's ``bus_faults:`` (they act on the bus,
    between the nodes): say so, and what applies them, instead of ignoring them silently."""
    if scenario.bus_faults:
        where = path or "the scenario"
        _note(
            f"{node}: note: {where} has {len(scenario.bus_faults)} bus_faults rules; a node does"
            f" not apply them (they act on the bus): run hil-fdi inject --faults {where} on the"
            " bus, or hil-fdi demo on the embedded bus"
        )


# --- tables ------------------------------------------------------------------------------------


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A plain fixed-width table."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in row] for row in rows]
    widths = [max(len(r[c]) for r in cells) for c in range(len(headers))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cell(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not np.isfinite(v):
            return str(v)
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
    return str(v)


BUS_FAULT_HEADERS = [
    "rule",
    "matched",
    "applied",
    "dropped",
    "delayed",
    "duplicated",
    "modified",
    "flooded",
    "never sent",
]


def bus_fault_table(counts: Sequence[RuleCounts]) -> str:
    """What each bus fault did (``never sent``: held at the end, due after the run)."""
    rows: list[list[object]] = []
    for c in counts:
        name = c.rule.describe() if isinstance(c.rule, BusFaultRule) else "jitter"
        rows.append(
            [
                name,
                c.matched,
                c.applied,
                c.dropped,
                c.delayed,
                c.duplicated,
                c.modified,
                c.flooded,
                c.undelivered,
            ]
        )
    return table(BUS_FAULT_HEADERS, rows)


OUTCOME_HEADERS = [
    "gateway",
    "monitors",
    "fault onset s",
    "detected at s",
    "delay s",
    "faults missed",
    "isolated",
    "false alarms",
]


def outcome_rows(rows: Sequence[Outcome]) -> list[list[object]]:
    return [
        [
            r.agent,
            r.monitored,
            r.onset,
            r.detected_at,
            r.delay,
            r.missed if r.onset is not None else None,
            r.isolated,
            r.false_alarms,
        ]
        for r in rows
    ]


def bus_diagnosis(
    system: SystemConfig,
    observer: StatusObserver,
    signals: Signals,
    cycles: int,
) -> tuple[str, str, int]:
    """The detection table read off the status frames, its verdict line and exit code."""
    rows = bus_outcomes(observer, signals, cycles, system)
    missed = [r for r in rows if r.onset is not None and not r.isolated]
    false_alarms = sum(r.false_alarms for r in rows)
    if missed or false_alarms:
        verdict = (
            f"DIAGNOSIS FAILED: {len(missed)} faults missed or not isolated,"
            f" {false_alarms} false alarms"
        )
        return table(OUTCOME_HEADERS, outcome_rows(rows)), verdict, 1
    verdict = "every fault detected and isolated by every gateway that monitors it; no false alarm"
    return table(OUTCOME_HEADERS, outcome_rows(rows)), verdict, 0


# --- timing ------------------------------------------------------------------------------------


def _ms(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x * 1e3:.3f}"


def _spread(s: LatencyStats) -> str:
    return f"p50 {_ms(s.p50)} p99 {_ms(s.p99)} max {_ms(s.max)} ms"


def timing_lines(name: str, timing: TimingSummary, episodes: int = 10) -> list[str]:
    """One line per source (each position source, the SYNC), then the latest fault episodes."""
    lines = []
    for src in timing.sync.sources:
        lines.append(
            f"{name}: agent {src.source} SYNC->position {_spread(src.latency)}"
            f" ({src.latency.count} frames, {src.latency.later_than(0.002)} >= 2 ms);"
            f" deadline misses: {src.missing} missing, {src.late} late"
        )
    sync = timing.sync
    lines.append(
        f"{name}: SYNC period {_spread(sync.sync_period)}, up to {_ms(sync.deviation)} ms"
        f" from the nominal {sync.period * 1e3:g} ms ({sync.sync_period.count} intervals)"
    )
    shown = timing.faults[-episodes:]
    if timing.faults_raised > len(shown):
        lines.append(f"{name}: {timing.faults_raised} faults raised, the latest {len(shown)}:")
    for e in shown:
        lines.append(
            f"{name}: agent {e.agent} FAULT: {e.cycles} cycles from the first crossing"
            f" (cycle {e.crossing_cycle}) to the status frame (cycle {e.status_cycle}),"
            f" {_ms(e.seconds)} ms from that cycle's SYNC to its send"
        )
    return lines


def timing_table(
    watcher: SyncSummary,
    faults: Mapping[int, Sequence[FaultEpisode] | str],
    clock: str,
) -> str:
    """The demo's timing table: the bus watcher's figures per ECU, then each gateway's
    fault-to-status latency (``faults``: its episodes, or why there are none to show).

    ``clock`` says what the timestamps are (receive times, or the embedded bus's own clock).
    """
    rows: list[list[object]] = [
        [
            f"ECU {s.source}",
            s.latency.count,
            _ms(s.latency.p50),
            _ms(s.latency.p99),
            _ms(s.latency.max),
            s.latency.later_than(0.002),
            s.latency.later_than(0.005),
        ]
        for s in watcher.sources
    ]
    p = watcher.sync_period
    lines = [
        f"timing as the bus watcher saw it ({clock}):",
        table(
            ["SYNC->position", "frames", "p50 ms", "p99 ms", "max ms", ">= 2 ms", ">= 5 ms"], rows
        ),
        f"SYNC period: p50 {_ms(p.p50)} p99 {_ms(p.p99)} max {_ms(p.max)} ms, min"
        f" {_ms(p.min)} ms ({p.count} intervals; nominal {watcher.period * 1e3:g} ms,"
        f" largest deviation {_ms(watcher.deviation)} ms)",
        "",
        "fault-to-status latency (cycles from the first threshold crossing to the status frame"
        " carrying FAULT; ms from that cycle's SYNC to the frame's send):",
    ]
    fault_rows: list[list[object]] = []
    for gateway, episodes in faults.items():
        if isinstance(episodes, str):
            fault_rows.append([gateway, episodes, "", "", "", ""])
            continue
        if not episodes:
            fault_rows.append([gateway, "no fault raised", "", "", "", ""])
        for e in episodes:
            fault_rows.append(
                [gateway, e.agent, e.crossing_cycle, e.status_cycle, e.cycles, _ms(e.seconds)]
            )
    lines.append(
        table(
            ["gateway", "agent", "crossing", "status cycle", "cycles", "SYNC->sent ms"], fault_rows
        )
    )
    return "\n".join(lines)
