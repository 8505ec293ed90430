"""What the commands show: the progress line, fixed-width tables, the detection table."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TextIO

import can
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import CommandFrame, StatusFrame
from gateway.bus.protocol import AgentState
from gateway.errors import FrameError
from gateway.fdi.telemetry import FaultEpisode, LatencyStats, SyncSummary, TimingSummary
from gateway.model.system import SystemConfig
from gateway.runtime.bus_monitor import VerdictTracker
from gateway.runtime.node import StatusObserver
from gateway.runtime.rig import bus_outcomes, status_history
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


# --- while a run goes on: its events, a status line; after a failure: why --------------------

_NO_JUDGEMENT = (AgentState.COMM_LOST, AgentState.NOT_READY, AgentState.DATA_INVALID)


class VerdictEvents:
    """Watches the bus (a listener: :meth:`on_message`) and says, as they happen, one line per
    verdict change of any gateway (``cycle 2,008 (2.008 s): gateway 1: agent 1 OK -> FAULT``)
    and every ``every`` seconds a status line: the cycle the SYNC has reached, bus time
    against wall time (the real-time factor) and the changes so far. Decodes only the SYNC
    and the status frames; never answers."""

    def __init__(
        self,
        codec: FrameCodec,
        period: float,
        label: str = "demo",
        stream: TextIO | None = None,
        every: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.codec = codec
        self.period = period
        self.label = label
        self.stream = stream or sys.stderr
        self.every = every
        self.clock = clock
        self.changes = 0
        self._sync = codec.frame_id("command")
        self._status = frozenset(codec.frame_id("status", g) for g in codec.agents)
        self.frame_ids: frozenset[int] | None = self._status | {self._sync}  # the bus's filter
        self._cycle: int | None = None  # the SYNC's, unwrapped
        # Each gateway's last status cycle, unwrapped: its frames come in order, but may come
        # seconds behind the SYNC (a gateway working off its queue), beyond the +-2,048 cycles
        # the SYNC could unwrap them to.
        self._status_cycle: dict[int, int] = {}
        self._verdicts = VerdictTracker()
        self._started = clock()
        self._said = self._started

    def on_message(self, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id != self._sync and msg.arbitration_id not in self._status:
            return []
        try:
            frame = self.codec.decode(msg)
        except FrameError:
            return []
        counter = self.codec.counters.cycle
        if isinstance(frame, CommandFrame):
            now = self.clock()
            if self._cycle is None:  # the loop starts: wall time counts from here
                self._started = self._said = now - frame.cycle * self.period
            self._cycle = counter.unwrap(frame.cycle, self._cycle)
            if now - self._said >= self.every:
                self._said = now
                self.say(self.status_line(now))
        elif isinstance(frame, StatusFrame):
            cycle = counter.unwrap(frame.cycle, self._status_cycle.get(frame.agent, self._cycle))
            self._status_cycle[frame.agent] = cycle
            for j, was, state in self._verdicts.update(frame, self.clock()):
                if was is None and state is AgentState.NOT_READY:
                    continue  # every gateway starts so: not news
                self.changes += 1
                self.say(
                    f"cycle {cycle:,} ({cycle * self.period:.3f} s): gateway {frame.agent}:"
                    f" agent {j} {'-' if was is None else was.name} -> {state.name}"
                )
        return []

    def status_line(self, now: float) -> str:
        wall = now - self._started
        bus = 0.0 if self._cycle is None else self._cycle * self.period
        factor = f"{bus / wall:.2f}x real time" if wall > 0 else "-"
        return (
            f"{self.label}: cycle {self._cycle or 0:,}, {bus:.1f} s of bus time in"
            f" {wall:.1f} s ({factor}), {self.changes} verdict changes"
        )

    def say(self, line: str) -> None:
        if self.stream.isatty():  # over a progress bar drawn in place
            line = "\r" + line.ljust(80)
        self.stream.write(line + "\n")
        self.stream.flush()


def failure_causes(
    system: SystemConfig, observer: StatusObserver, cycles: int, logs: Path | None = None
) -> list[str]:
    """Why a run's diagnosis may have failed, per gateway: the cycles each monitored agent
    spent in a state without a judgement (COMM_LOST: frames missing; NOT_READY: waiting after
    a gap or a join; DATA_INVALID: bad frames), from its status frames on the bus, and where
    its node's log is (``logs``: the directory of the node logs, None: no such log)."""
    lines = []
    for i in system.agent_ids:
        history = status_history(observer, i, cycles)
        parts = []
        for j in sorted(system.topology.monitored(i)):
            states = history[:, j - 1]
            if not (states >= 0).any():
                parts.append(f"agent {j}: no status frame")
                continue
            counts = [
                f"{s.name} {n:,} cycles ({n * system.frame_period:.2f} s)"
                for s in _NO_JUDGEMENT
                if (n := int(np.count_nonzero(states == s)))
            ]
            if counts:
                parts.append(f"agent {j}: " + ", ".join(counts))
        where = "" if logs is None else f"; its log: {logs / f'gateway_{i}.log'}"
        lines.append(f"gateway {i}: " + ("; ".join(parts) or "every verdict judged") + where)
    return lines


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
