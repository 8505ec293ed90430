"""Rerun recordings: residuals, thresholds, decisions and positions on time and cycle axes.

Every process of one run logs into its own ``.rrd`` with the same recording id, so
``rerun <run dir>/*.rrd`` shows them as one recording, and sends the same layout of the whole
run (:func:`run_layout`: per gateway its residuals against their thresholds and its verdict
timelines, then positions, frame health, timing and the verdict changes as events). Series
are sent as columns (one call per entity for a whole batch of cycles), never one call per
scalar.

A gateway's recording is pushed to its file at least once per second of bus time (10 times a
second with a viewer connected), so a node
killed with SIGKILL (or a host that loses power) leaves all but its last second readable;
a node started again never overwrites a recording (:func:`unused_path`). A viewer that cannot
be reached (``--connect``) costs the loop at most ``VIEWER_WAIT`` per push and the shutdown
a few seconds, then its data is dropped with one line said; the file is complete all the same.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from gateway.model.agents import FloatArray
from gateway.sim.scenario import FaultSpec
from gateway.store.artifacts import output_dir

if TYPE_CHECKING:
    from gateway.bus.health import FrameCounters
    from gateway.fdi.monitor import CycleReport, GatewayMonitor
    from gateway.fdi.telemetry import TimingSummary

APPLICATION_ID = "hil-fdi"

Rows = list[FloatArray] | FloatArray  # an entity's rows in a batch: one per cycle, equal lengths


PUSH_SECONDS = 1.0  # bus time between two pushes of a gateway's recording to its file
VIEWER_PUSH_SECONDS = 0.1  # the same with a viewer connected: it is updated 10 times a second
VIEWER_WAIT = 0.01  # s a push waits for a viewer (--connect) before it goes on without it
CLOSE_WAIT = 2.0  # s the last push waits for a viewer


def unused_path(path: Path) -> Path:
    """``path``, or when a file is there already, the first ``<stem>.<n><suffix>`` (n = 1, 2,
    ...) that is not: a restarted node never overwrites the recording of its earlier run. The
    file is created here (empty), so two processes never take the same one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    candidate, n = path, 0
    while True:
        try:
            os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except FileExistsError:
            n += 1
            candidate = path.with_name(f"{path.stem}.{n}{path.suffix}")
            continue
        return candidate


# Verdict codes as the DBC names them (GW_Status State_A<q>), and their colours in the verdict
# timelines: OK green, FAULT red, the states without a judgement grey, amber and violet.
VERDICTS: Final = {
    0: ("OK", 0x4CAF50FF),
    1: ("FAULT", 0xE53935FF),
    2: ("COMM_LOST", 0x9E9E9EFF),
    3: ("NOT_READY", 0xFFB300FF),
    4: ("DATA_INVALID", 0x8E24AAFF),
    7: ("NOT_MONITORED", 0x616161FF),
}
# A colour per agent (by its id, the same in every gateway's view), the same for its residual and
# its two thresholds.
SERIES_COLOURS: Final = (0x1E88E5FF, 0xF4511EFF, 0x43A047FF, 0x8E24AAFF, 0xFDD835FF, 0x00ACC1FF)


DIAGNOSIS_ENTITIES: Final = ("residual", "threshold_upper", "threshold_lower")
# A gateway that decides by the sequential test: its statistic and limit, in their own view.
SEQUENTIAL_ENTITIES: Final = ("cusum", "cusum_limit")


@dataclass(frozen=True, slots=True)
class ViewSpec:
    """One view of the run's layout: a Rerun view class (``TimeSeries``, ``StateTimeline``,
    ``TextLog``), its title, and the entities it shows (a path, or ``<path>/**`` for a path and
    everything under it)."""

    kind: str
    name: str
    contents: tuple[str, ...]
    share: float = 1.0  # of its column's height, relative to the other views'


def run_layout(
    gateways: Mapping[int, Sequence[int]], *, live: bool, sequential: bool = False
) -> dict[str, list[list[ViewSpec]]]:
    """The views of a whole run, by tab, a column per gateway (``gateways``: each gateway's
    monitored agents).

    ``Diagnosis``: per gateway its residuals against their thresholds (nothing else in that
    view), with ``sequential`` (gateways that decide by the sequential test) its CUSUM
    statistic against its limit below, over its verdict timeline per agent, with (where the
    scenario is known) a timeline per faulty agent it monitors of when its fault is injected
    (``/scenario/agent_<j>``).
    Live (``demo``, the rig, ``replay``) also: ``Positions and bus`` (per gateway the
    commands and positions it received over its frame health: received, missing, late,
    invalid per source, and bad frames) and ``Timing`` (SYNC-to-
    position latency, deadline misses, SYNC period, fault-to-status). Offline (``simulate``):
    ``Positions and faults``. ``Events``: every verdict change of every gateway, one line each.
    """
    diagnosis = [
        [
            ViewSpec(
                "TimeSeries",
                f"Gateway {i}: residuals vs thresholds",
                tuple(f"/agent_{i}/{e}" for e in DIAGNOSIS_ENTITIES),
                share=1.25,  # its verdict view below holds up to two timelines per agent
            ),
            *(
                [
                    ViewSpec(
                        "TimeSeries",
                        f"Gateway {i}: CUSUM statistic vs limit",
                        tuple(f"/agent_{i}/{e}" for e in SEQUENTIAL_ENTITIES),
                    )
                ]
                if sequential
                else []
            ),
            ViewSpec(
                "StateTimeline",
                f"Gateway {i}: verdicts",
                (*[f"/scenario/agent_{j}" for j in gateways[i]], f"/agent_{i}/verdict/**"),
            ),
        ]
        for i in sorted(gateways)
    ]
    tabs = {"Diagnosis": diagnosis}
    if live:
        tabs["Positions and bus"] = [
            [
                ViewSpec(
                    "TimeSeries",
                    f"Gateway {i}: commands and positions received",
                    (f"/agent_{i}/commands", f"/agent_{i}/positions"),
                ),
                ViewSpec(
                    "TimeSeries",
                    f"Gateway {i}: frame health (received, missing, late, invalid)",
                    (f"/agent_{i}/health/**", f"/agent_{i}/bad_frames"),
                ),
            ]
            for i in sorted(gateways)
        ]
        tabs["Timing"] = [
            [ViewSpec("TimeSeries", f"Gateway {i}: timing (ms)", (f"/timing/agent_{i}/**",))]
            for i in sorted(gateways)
        ]
    else:
        tabs["Positions and faults"] = [
            [
                ViewSpec("TimeSeries", "Positions", ("/positions",)),
                ViewSpec("TimeSeries", "Injected faults", ("/faults",)),
            ]
        ]
    tabs["Events"] = [[ViewSpec("TextLog", "Verdict changes", ("/events/**",))]]
    return tabs


# The whole timeline on every view's time axis, wherever the time cursor is. (Linking the views'
# time axes to the global one, "LinkToGlobal", would make them follow the cursor instead, in a
# window of ~1,500 cycles: seen in the viewer of rerun-sdk 0.47.)
_WHOLE_RUN: Final = rrb.TimeAxis(
    view_range=rrb.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
)


def _view(v: ViewSpec) -> rrb.View:
    """The Rerun view of one :class:`ViewSpec`, the whole run on its time axis."""
    contents = list(v.contents)
    if v.kind == "TimeSeries":
        return rrb.TimeSeriesView(
            origin="/",
            contents=contents,
            name=v.name,
            axis_x=_WHOLE_RUN,
            plot_legend=rrb.PlotLegend("LeftTop"),  # above a healthy residual's band
        )
    if v.kind == "StateTimeline":
        return rrb.StateTimelineView(
            origin="/", contents=contents, name=v.name, time_view=_WHOLE_RUN
        )
    return rrb.TextLogView(origin="/", contents=contents, name=v.name)


def blueprint(
    gateways: Mapping[int, Sequence[int]], *, live: bool, sequential: bool = False
) -> rrb.Blueprint:
    """The Rerun blueprint of :func:`run_layout`. Every process of a run sends the same one, so
    whichever of the run's files the viewer takes its layout from, it shows every gateway; on
    the ``cycle`` timeline, the whole run on every plot's time axis (with the files compacted,
    :func:`compact_recording`, the viewer has it all to show on open)."""
    tabs = []
    for tab, columns in run_layout(gateways, live=live, sequential=sequential).items():
        views = [
            rrb.Vertical(*[_view(v) for v in column], row_shares=[v.share for v in column])
            for column in columns
        ]
        tabs.append(rrb.Horizontal(*views, name=tab))
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0), rrb.TimePanel(timeline="cycle"), collapse_panels=False
    )


def open_recording(
    path: Path,
    recording_id: str,
    gateways: Mapping[int, Sequence[int]],
    connect: str | None = None,
) -> rr.RecordingStream:
    """A recording stream that writes to ``path``, and to the viewer at ``connect`` when given
    (and carries the offline layout)."""
    output_dir(path.parent, "recording directory")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    sinks: list[rr.FileSink | rr.GrpcSink] = [rr.FileSink(str(path))]
    if connect is not None:
        sinks.append(rr.GrpcSink(connect))
    rec.set_sinks(*sinks, default_blueprint=blueprint(gateways, live=False))
    return rec


def send_series(
    rec: rr.RecordingStream,
    entity: str,
    t: FloatArray,
    cycles: NDArray[np.integer[Any]],
    values: FloatArray,
) -> None:
    """A ``(samples, width)`` series as one column batch on the ``time`` and ``cycle`` axes."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    width = values.shape[1]
    rr.send_columns(
        entity,
        indexes=[
            rr.TimeColumn("time", duration=np.asarray(t, dtype=np.float64)),
            rr.TimeColumn("cycle", sequence=np.asarray(cycles, dtype=np.int64)),
        ],
        columns=rr.Scalars.columns(scalars=values.ravel()).partition([width] * values.shape[0]),
        recording=rec,
    )


def series_style(rec: rr.RecordingStream, entity: str, names: Sequence[str]) -> None:
    rr.log(entity, rr.SeriesLines(names=list(names)), static=True, recording=rec)


def agent_lines(
    rec: rr.RecordingStream, entity: str, members: Sequence[int], what: str, width: float
) -> None:
    """Name each series of ``entity`` (one per member) ``"<what>, agent <j>"`` and draw it in
    agent ``j``'s colour (the same in every gateway's views), ``width`` points wide."""
    colours = np.array(
        [SERIES_COLOURS[(j - 1) % len(SERIES_COLOURS)] for j in members], dtype=np.uint32
    )
    rr.log(
        entity,
        rr.SeriesLines(
            names=[f"{what}, agent {j}" for j in members],
            colors=colours,
            widths=[width] * len(members),
        ),
        static=True,
        recording=rec,
    )


def diagnosis_style(rec: rr.RecordingStream, gateway: int, members: Sequence[int]) -> None:
    """Names and colours of a gateway's residuals and thresholds (each agent's residual and
    its two thresholds in one colour, the thresholds thinner; Rerun's series lines have no
    dashes) and the named, coloured states of its verdict timelines."""
    base = f"/agent_{gateway}"
    for entity, what, width in (
        ("residual", "r", 2.0),
        ("threshold_upper", "upper threshold", 1.0),
        ("threshold_lower", "lower threshold", 1.0),
    ):
        agent_lines(rec, f"{base}/{entity}", members, what, width)
    configuration = rr.StateConfiguration(
        values=[name for name, _ in VERDICTS.values()],
        labels=[name for name, _ in VERDICTS.values()],
        colors=np.array([colour for _, colour in VERDICTS.values()], dtype=np.uint32),
    )
    for j in members:
        rr.log(f"{base}/verdict/agent_{j}", configuration, static=True, recording=rec)


Indexes = Callable[[NDArray[np.int64]], list[rr.TimeColumn]]
"""The time columns of some rows of a batch (their positions in it)."""


def send_verdicts(
    rec: rr.RecordingStream,
    gateway: int,
    members: Sequence[int],
    states: NDArray[np.int64],
    before: NDArray[np.int64] | None,
    indexes: Indexes,
) -> NDArray[np.int64]:
    """A batch of a gateway's verdict codes (``(rows, members)``) as state changes: per agent
    its timeline ``/agent_<i>/verdict/agent_<j>`` gets a row where the verdict differs from the
    row before (``before``: the last row of the batch before; None: the first batch), and
    ``/events/gateway_<i>`` a line per change. Returns the batch's last row."""
    if states.shape[0] == 0:
        assert before is not None
        return before
    first = np.full(states.shape[1], -1) if before is None else before  # -1: none yet
    previous = np.vstack([first, states[:-1]])
    changed = states != previous
    names = {code: name for code, (name, _) in VERDICTS.items()}
    base = f"/agent_{gateway}"
    for m, j in enumerate(members):
        rows = np.flatnonzero(changed[:, m])
        if rows.size:
            rr.send_columns(
                f"{base}/verdict/agent_{j}",
                indexes=indexes(rows),
                columns=rr.StateChange.columns(
                    state=[names.get(int(c), str(int(c))) for c in states[rows, m]]
                ),
                recording=rec,
            )
    changes, slots = np.nonzero(changed)
    if changes.size:
        lines = [
            f"gateway {gateway}: agent {members[int(m)]}"
            f" {names.get(int(previous[r, m]), '-')} -> {names.get(int(states[r, m]))}"
            for r, m in zip(changes, slots, strict=True)
        ]
        rr.send_columns(
            f"/events/gateway_{gateway}",
            indexes=indexes(changes.astype(np.int64)),
            columns=rr.TextLog.columns(text=lines, level=["INFO"] * len(lines)),
            recording=rec,
        )
    return np.asarray(states[-1])


INJECTED_COLOUR: Final = 0xE8A33DFF  # a scenario timeline's fault: amber, not a verdict's red
HEALTHY: Final = "no fault injected"


def send_fault_marks(rec: rr.RecordingStream, faults: Sequence[FaultSpec], period: float) -> None:
    """The scenario's faults on the ``cycle`` timeline: under ``/events/scenario`` a line at
    each onset (``scenario: agent 1 step 0.3 begins``) and at each end, and per faulty agent a
    state timeline ``/scenario/agent_<j>`` (``step 0.3 injected`` from the onset to the end)
    that every gateway's verdict view shows above its verdicts."""
    marks: list[tuple[int, str]] = []
    spans: dict[int, list[tuple[int, str]]] = {}
    for f in faults:
        what = f"{f.kind} {f.size:g}"
        onset = round(f.onset / period)
        marks.append((onset, f"scenario: agent {f.agent} {what} begins"))
        span = spans.setdefault(f.agent, [(0, HEALTHY)])
        span.append((onset, f"{what} injected"))
        if f.end is not None:
            marks.append((round(f.end / period), f"scenario: agent {f.agent} {what} ends"))
            span.append((round(f.end / period), HEALTHY))
    if not marks:
        return
    for j, span in sorted(spans.items()):
        span.sort(key=lambda row: row[0])
        labels = list(dict.fromkeys(label for _, label in span))
        rr.log(
            f"/scenario/agent_{j}",
            rr.StateConfiguration(
                values=labels,
                labels=labels,
                colors=np.array(
                    [0x3A3A3AFF if v == HEALTHY else INJECTED_COLOUR for v in labels],
                    dtype=np.uint32,
                ),
            ),
            static=True,
            recording=rec,
        )
        rr.send_columns(
            f"/scenario/agent_{j}",
            indexes=[rr.TimeColumn("cycle", sequence=np.array([c for c, _ in span], np.int64))],
            columns=rr.StateChange.columns(state=[label for _, label in span]),
            recording=rec,
        )
    marks.sort()
    rr.send_columns(
        "/events/scenario",
        indexes=[rr.TimeColumn("cycle", sequence=np.array([c for c, _ in marks], dtype=np.int64))],
        columns=rr.TextLog.columns(text=[m for _, m in marks], level=["WARN"] * len(marks)),
        recording=rec,
    )


def record_scenario(
    path: Path,
    recording_id: str,
    gateways: Mapping[int, Sequence[int]],
    faults: Sequence[FaultSpec],
    period: float,
    *,
    sequential: bool = False,
) -> Path:
    """The fault onsets and ends of a live run's scenario (:func:`send_fault_marks`), in a file
    of their own beside the gateways' (same recording id, same layout), so the run's events
    show when each fault came."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    output_dir(path.parent, "recording directory")
    path = unused_path(path)
    layout = blueprint(gateways, live=True, sequential=sequential)
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=layout)
    send_fault_marks(rec, faults, period)
    rec.flush(timeout_sec=1e9)
    rec.disconnect()
    return path


def record_simulation(
    path: Path,
    recording_id: str,
    t: FloatArray,
    positions: FloatArray,
    faults: FloatArray,
    residuals: dict[int, FloatArray],
    members: dict[int, tuple[int, ...]],
    upper: dict[int, FloatArray],
    lower: dict[int, FloatArray],
    alarms: dict[int, FloatArray],
    connect: str | None = None,
    scenario_faults: Sequence[FaultSpec] = (),
) -> str | None:
    """An offline run as a recording (arrays are ``(cycles, width)`` for one run) in ``path``,
    in the offline layout of :func:`run_layout`; the verdicts are the alarms (FAULT while
    raised). With ``connect``, also sent to that viewer: what went wrong with it, if anything
    (the file is complete all the same)."""
    rec = open_recording(path, recording_id, members, connect)
    cycles = np.arange(t.shape[0])
    agent_count = positions.shape[1]
    send_series(rec, "/positions", t, cycles, positions)
    send_series(rec, "/faults", t, cycles, faults)
    series_style(rec, "/positions", [f"y_{j + 1}" for j in range(agent_count)])
    series_style(rec, "/faults", [f"f_{j + 1}" for j in range(agent_count)])
    ends = np.array([t[0], t[-1]])
    end_cycles = np.array([0, t.shape[0] - 1])
    if t.shape[0] > 1:
        send_fault_marks(rec, scenario_faults, float(t[1] - t[0]))

    def indexes(rows: NDArray[np.int64]) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn("time", duration=np.asarray(t, dtype=np.float64)[rows]),
            rr.TimeColumn("cycle", sequence=cycles[rows]),
        ]

    for i, r in residuals.items():
        diagnosis_style(rec, i, members[i])
        send_series(rec, f"/agent_{i}/residual", t, cycles, r)
        send_series(
            rec, f"/agent_{i}/threshold_upper", ends, end_cycles, np.vstack([upper[i], upper[i]])
        )
        send_series(
            rec, f"/agent_{i}/threshold_lower", ends, end_cycles, np.vstack([lower[i], lower[i]])
        )
        send_verdicts(rec, i, members[i], np.asarray(alarms[i] > 0, dtype=np.int64), None, indexes)
    note = None
    try:
        rec.flush(timeout_sec=CLOSE_WAIT if connect is not None else 1e9)
    except RuntimeError:  # the SDK's "Flush timed out": the viewer is slow or absent
        note = f"the viewer at {connect} did not take the recording; the file {path} is complete"
    rec.disconnect()
    return note


def compact_recording(path: Path) -> str | None:
    """Rewrite a closed recording file in large chunks (``rerun rrd optimize``, the CLI that
    comes with rerun-sdk), in place; what went wrong, if anything (the file is then left as it
    was, complete, only slower to open).

    A live recording is written in pushes of at most a second of the run per entity, thousands
    of small chunks. Rerun's viewer fetches the chunks of a file on demand, around its time
    cursor: on open it showed ~2,000 cycles of a 44,000-cycle demo, and after a minute still
    less than two thirds. Rewritten in chunks of up to 65,536 rows (the CLI's default profile),
    the whole run is in view on open. About 0.2 s and 100 MB for a 9 MB file."""
    staged = path.with_name(f"{path.stem}.compacting{path.suffix}")
    command = [sys.executable, "-m", "rerun_cli", "rrd", "optimize", str(path), "-o", str(staged)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        staged.unlink(missing_ok=True)
        return f"{path} was not compacted ({err}); it is complete, but opens slowly"
    if done.returncode != 0 or not staged.is_file():
        staged.unlink(missing_ok=True)
        why = (done.stderr.strip().splitlines() or ["no message"])[-1]
        return f"{path} was not compacted (rerun rrd optimize: {why}); it is complete"
    os.replace(staged, path)
    return None


SLOW_EVERY = 10  # cycles between two rows of the slowly changing entities (the status period)


class GatewayRecorder:
    """Live recording of one gateway: buffered per cycle, sent as columns every ``batch``.

    Entities (under ``/agent_<i>``): ``positions``, ``commands`` (the SYNC's, NaN where it
    was missing or invalid), ``z``, ``residual``, ``threshold_upper``,
    ``threshold_lower``, with the sequential test ``cusum`` and ``cusum_limit``, ``state``
    (verdict codes, see the DBC; ``FAULT`` is the confirmed
    state), ``verdict/agent_<j>`` (the same as named state changes, a row per change, and a
    line per change under ``/events/gateway_<i>``), ``test_failed`` (1 where the per-cycle
    decision failed), ``health/<source>`` (frames received, missing, late, invalid) and
    ``bad_frames``; timelines ``cycle`` and
    ``bus_time`` (the SYNC frame's bus timestamp). Thresholds, health and bad frames are
    sampled every ``SLOW_EVERY`` cycles (they change slowly), the rest every cycle.

    Timing figures (:meth:`add_timing`, every 1000 cycles and at the end; their own panel)
    under ``/timing/agent_<i>``: ``sync_to_position/agent_<j>`` (p50, p99, max in ms),
    ``deadline/agent_<j>`` (the monitor's missing and late frames), ``sync_period`` (p50,
    p99, max and the largest deviation from the frame period, ms) and, once a fault was
    raised, ``fault_to_status/agent_<j>`` (cycles from the first crossing and ms from the SYNC
    to the status frame, of the latest episode).
    """

    def __init__(
        self,
        agent_id: int,
        members: Sequence[int],
        upper: FloatArray,
        lower: FloatArray,
        recording_id: str,
        path: Path | None = None,
        connect: str | None = None,
        batch: int = 1000,
        run: Mapping[int, Sequence[int]] | None = None,
        cusum_limit: FloatArray | None = None,
    ) -> None:
        """``run``: every gateway of the run and the agents it monitors, for the layout (which
        every process of the run sends alike); None: this gateway alone. ``cusum_limit``: the
        gateway decides by the sequential test, with these limits (its statistic is recorded
        as ``cusum``, the limits as ``cusum_limit``)."""
        if path is None and connect is None:
            raise ValueError("GatewayRecorder: expected a file path, a viewer URL or both")
        self.agent = agent_id
        self.members = tuple(members)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if path is not None:
            output_dir(path.parent, "recording directory")
            path = unused_path(path)
            sinks.append(rr.FileSink(str(path)))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        layout = run if run is not None else {agent_id: self.members}
        sequential = cusum_limit is not None
        self.rec.set_sinks(
            *sinks, default_blueprint=blueprint(layout, live=True, sequential=sequential)
        )
        self.path = path  # the file written (a new one per start)
        self.connect = connect
        self.viewer_behind = 0  # pushes that did not reach the viewer in VIEWER_WAIT
        self.pushes = 0  # pushes to the sinks (file, viewer) so far
        self.batch = batch
        self._pushed_at = -np.inf  # bus time of the last push
        self._push_every = PUSH_SECONDS if connect is None else VIEWER_PUSH_SECONDS
        self.upper = np.asarray(upper, dtype=np.float64)
        self.lower = np.asarray(lower, dtype=np.float64)
        self.cusum_limit = None if cusum_limit is None else np.asarray(cusum_limit, np.float64)
        self._cycles: list[int] = []
        self._times: list[float] = []
        self._new_rows()
        self._bit_index = np.arange(len(self.members), dtype=np.int64)
        # Thresholds, health counters and bad frames change slowly: every SLOW_EVERY cycles.
        self._slow: dict[str, list[FloatArray]] = {}
        self._slow_cycles: list[int] = []
        self._slow_times: list[float] = []
        self.samples = 0
        self._verdicts: NDArray[np.int64] | None = None  # the last row of verdicts sent
        base = f"/agent_{agent_id}"
        names = [f"agent {j}" for j in self.members]
        diagnosis_style(self.rec, agent_id, self.members)
        if sequential:
            agent_lines(self.rec, f"{base}/cusum", self.members, "CUSUM", 2.0)
            agent_lines(self.rec, f"{base}/cusum_limit", self.members, "CUSUM limit", 1.0)
        for entity in ("z", "state", "test_failed"):
            series_style(self.rec, f"{base}/{entity}", names)
        agent_lines(self.rec, f"{base}/positions", self.members, "y", 2.0)
        agent_lines(self.rec, f"{base}/commands", self.members, "u", 1.0)
        self._no_commands = np.full(len(self.members), np.nan)  # a cycle without a valid SYNC
        timing = f"/timing/agent_{agent_id}"
        for j in self.members:
            series_style(self.rec, f"{timing}/sync_to_position/agent_{j}", ["p50", "p99", "max"])
            series_style(self.rec, f"{timing}/deadline/agent_{j}", ["missing", "late"])
            series_style(self.rec, f"{timing}/fault_to_status/agent_{j}", ["cycles", "ms"])
        series_style(self.rec, f"{timing}/sync_period", ["p50", "p99", "max", "deviation"])

    def _new_rows(self) -> None:
        """Empty buffers of the per-cycle entities (a list each: an append per cycle)."""
        self._residual: list[FloatArray] = []
        self._z: list[FloatArray] = []
        self._positions: list[FloatArray] = []
        self._commands: list[FloatArray] = []
        self._states: list[tuple[int, ...]] = []  # CycleReport.states per cycle
        self._failed: list[int] = []  # CycleReport.test_failed per cycle
        self._statistic: list[FloatArray] = []  # CycleReport.statistic (sequential test)

    def add(self, report: CycleReport, monitor: GatewayMonitor, counters: FrameCounters) -> None:
        self._cycles.append(report.cycle)
        self._times.append(report.timestamp)
        self._residual.append(report.residual)
        self._z.append(report.z)
        self._positions.append(report.positions)
        commands = report.commands
        self._commands.append(self._no_commands if commands is None else commands)
        self._states.append(report.states)
        self._failed.append(report.test_failed)
        if self.cusum_limit is not None:
            statistic = report.statistic
            self._statistic.append(self._no_commands if statistic is None else statistic)
        if report.cycle % SLOW_EVERY == 0:
            self._slow_cycles.append(report.cycle)
            self._slow_times.append(report.timestamp)
            slow = self._slow
            slow.setdefault("threshold_upper", []).append(self.upper)
            slow.setdefault("threshold_lower", []).append(self.lower)
            if self.cusum_limit is not None:
                slow.setdefault("cusum_limit", []).append(self.cusum_limit)
            for source, h in monitor.health.items():
                name = "command" if source == 0 else f"agent_{source}"
                slow.setdefault(f"health/{name}", []).append(
                    np.array([h.received, h.missing, h.late, h.invalid + h.counter_jumps], float)
                )
            slow.setdefault("bad_frames", []).append(np.array([float(counters.bad_total())]))
        self.samples += 1
        if (
            len(self._cycles) >= self.batch
            or report.timestamp >= self._pushed_at + self._push_every
        ):
            self.flush()
            self._push(VIEWER_WAIT)
            if np.isfinite(report.timestamp):
                self._pushed_at = report.timestamp

    def add_timing(self, cycle: int, timestamp: float, timing: TimingSummary) -> None:
        """The timing figures so far, as one row per entity at ``cycle`` (NaN: no data yet)."""
        base = f"/timing/agent_{self.agent}"
        ms = 1e3
        rows: dict[str, list[float]] = {}
        for s in timing.sync.sources:
            lat = s.latency
            rows[f"sync_to_position/agent_{s.source}"] = [lat.p50 * ms, lat.p99 * ms, lat.max * ms]
            rows[f"deadline/agent_{s.source}"] = [float(s.missing), float(s.late)]
        p = timing.sync.sync_period
        rows["sync_period"] = [p.p50 * ms, p.p99 * ms, p.max * ms, timing.sync.deviation * ms]
        latest = {e.agent: e for e in timing.faults}
        for j, e in latest.items():
            rows[f"fault_to_status/agent_{j}"] = [float(e.cycles), e.seconds * ms]
        indexes = [
            rr.TimeColumn("cycle", sequence=np.array([cycle], dtype=np.int64)),
            rr.TimeColumn(
                "bus_time", timestamp=np.array([timestamp if np.isfinite(timestamp) else 0.0])
            ),
        ]
        for entity, values in rows.items():
            rr.send_columns(
                f"{base}/{entity}",
                indexes=indexes,
                columns=rr.Scalars.columns(scalars=np.array(values, dtype=np.float64)).partition(
                    [len(values)]
                ),
                recording=self.rec,
            )

    def flush(self) -> None:
        if self._cycles:
            # The verdict codes and the per-cycle decision's bits, made arrays once per batch.
            states = np.array(self._states, dtype=np.int64)
            bits = np.array(self._failed, dtype=np.int64)[:, None] >> self._bit_index & 1
            rows: dict[str, Rows] = {
                "residual": self._residual,
                "z": self._z,
                "positions": self._positions,
                "commands": self._commands,
                "state": states.astype(np.float64),
                "test_failed": bits.astype(np.float64),
            }
            if self.cusum_limit is not None:
                rows["cusum"] = self._statistic
            cycles = np.array(self._cycles, dtype=np.int64)
            times = np.array(self._times, dtype=np.float64)
            times = np.where(np.isfinite(times), times, 0.0)

            def indexes(rows: NDArray[np.int64]) -> list[rr.TimeColumn]:
                return [
                    rr.TimeColumn("cycle", sequence=cycles[rows]),
                    rr.TimeColumn("bus_time", timestamp=times[rows]),
                ]

            self._verdicts = send_verdicts(
                self.rec, self.agent, self.members, states, self._verdicts, indexes
            )
            self._send(cycles, times, rows)
            self._new_rows()
            self._cycles, self._times = [], []
        if self._slow_cycles:
            cycles = np.array(self._slow_cycles, dtype=np.int64)
            times = np.array(self._slow_times, dtype=np.float64)
            self._send(cycles, np.where(np.isfinite(times), times, 0.0), dict(self._slow))
            self._slow, self._slow_cycles, self._slow_times = {}, [], []

    def _send(self, cycles: NDArray[np.int64], times: FloatArray, rows_: dict[str, Rows]) -> None:
        """One column chunk per entity: its rows (equal lengths) at ``cycles`` and ``times``."""
        for entity, rows in rows_.items():
            values = np.asarray(rows, dtype=np.float64)  # (cycles, components)
            rr.send_columns(
                f"/agent_{self.agent}/{entity}",
                indexes=[
                    rr.TimeColumn("cycle", sequence=cycles),
                    rr.TimeColumn("bus_time", timestamp=times),
                ],
                columns=rr.Scalars.columns(scalars=values.ravel()).partition(
                    np.full(values.shape[0], values.shape[1])
                ),
                recording=self.rec,
            )

    def _push(self, viewer_wait: float) -> bool:
        """What was sent, to the file (complete) and the viewer (as far as it takes in
        ``viewer_wait``); False when the viewer did not take it all."""
        self.pushes += 1
        try:
            self.rec.flush(timeout_sec=viewer_wait if self.connect is not None else 1e9)
        except RuntimeError:  # the SDK's "Flush timed out": the viewer is slow or absent
            self.viewer_behind += 1
            return False
        return True

    def close(self, *, compact: bool = True) -> str | None:
        """Send what is buffered, close the sinks and (``compact``) rewrite the file in large
        chunks (:func:`compact_recording`); what went wrong, if anything."""
        self.flush()
        note = None
        if not self._push(CLOSE_WAIT):
            note = (
                f"the viewer at {self.connect} did not take the recording"
                f" ({self.viewer_behind} pushes behind); what it lacks is dropped"
                + (f", the file {self.path} is complete" if self.path is not None else "")
            )
        self.rec.disconnect()
        if (
            compact
            and self.path is not None
            and (compacted := compact_recording(self.path)) is not None
        ):
            note = compacted if note is None else f"{note}; {compacted}"
        return note
