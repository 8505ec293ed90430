"""What the commands show: the progress line, fixed-width tables, the detection table."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import TextIO

import numpy as np

from gateway.model.system import SystemConfig
from gateway.runtime.node import StatusObserver
from gateway.runtime.rig import bus_outcomes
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


OUTCOME_HEADERS = [
    "gateway",
    "monitors",
    "fault onset s",
    "detected at s",
    "delay s",
    "isolated",
    "false alarms",
]


def outcome_rows(rows: Sequence[Outcome]) -> list[list[object]]:
    return [
        [r.agent, r.monitored, r.onset, r.detected_at, r.delay, r.isolated, r.false_alarms]
        for r in rows
    ]


def bus_diagnosis(
    system: SystemConfig,
    scenario: Scenario,
    observer: StatusObserver,
    signals: Signals,
    cycles: int,
) -> tuple[str, str, int]:
    """The detection table read off the status frames, its verdict line and exit code."""
    rows = bus_outcomes(observer, signals, cycles, system, scenario)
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
