"""Rerun recordings: residuals, thresholds, decisions and positions on time and cycle axes.

Every process of one run logs into its own ``.rrd`` with the same recording id, so
``rerun <run dir>/*.rrd`` shows them as one recording. Series are sent as columns (one call per
entity for a whole batch of cycles), never one call per scalar.

A gateway's recording is pushed to its file at least once per second of bus time, so a node
killed with SIGKILL (or a host that loses power) leaves all but its last second readable;
a node started again never overwrites a recording (:func:`unused_path`). A viewer that cannot
be reached (``--connect``) costs the loop at most ``VIEWER_WAIT`` per push and the shutdown
a few seconds, then its data is dropped with one line said; the file is complete all the same.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from gateway.model.agents import FloatArray
from gateway.store.artifacts import output_dir

if TYPE_CHECKING:
    from gateway.bus.health import FrameCounters
    from gateway.fdi.monitor import CycleReport, GatewayMonitor
    from gateway.fdi.telemetry import TimingSummary

APPLICATION_ID = "hil-fdi"


PUSH_SECONDS = 1.0  # bus time between two pushes of a gateway's recording to its file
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


def blueprint(agent_ids: Sequence[int], *, timing: bool = False) -> rrb.Blueprint:
    """One panel per gateway agent: its residuals against their thresholds (and, with
    ``timing``, a second one with its timing figures, ``/timing/agent_<i>``)."""
    panels = [
        rrb.TimeSeriesView(origin=f"/agent_{i}", name=f"Gateway {i}: residuals vs thresholds")
        for i in agent_ids
    ]
    if timing:
        panels += [
            rrb.TimeSeriesView(origin=f"/timing/agent_{i}", name=f"Gateway {i}: timing (ms)")
            for i in agent_ids
        ]
    return rrb.Blueprint(rrb.Vertical(*panels), collapse_panels=True)


def open_recording(path: Path, recording_id: str, agent_ids: Sequence[int]) -> rr.RecordingStream:
    """A recording stream that writes to ``path`` (and carries the layout)."""
    output_dir(path.parent, "recording directory")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.save(path, default_blueprint=blueprint(agent_ids))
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
) -> Path:
    """An offline run as a recording (arrays are ``(cycles, width)`` for one run)."""
    rec = open_recording(path, recording_id, sorted(residuals))
    cycles = np.arange(t.shape[0])
    agent_count = positions.shape[1]
    send_series(rec, "/positions", t, cycles, positions)
    send_series(rec, "/faults", t, cycles, faults)
    series_style(rec, "/positions", [f"y_{j + 1}" for j in range(agent_count)])
    ends = np.array([t[0], t[-1]])
    end_cycles = np.array([0, t.shape[0] - 1])
    for i, r in residuals.items():
        names = [f"agent {j}" for j in members[i]]
        send_series(rec, f"/agent_{i}/residual", t, cycles, r)
        series_style(rec, f"/agent_{i}/residual", [f"r ({n})" for n in names])
        send_series(
            rec, f"/agent_{i}/threshold_upper", ends, end_cycles, np.vstack([upper[i], upper[i]])
        )
        send_series(
            rec, f"/agent_{i}/threshold_lower", ends, end_cycles, np.vstack([lower[i], lower[i]])
        )
        send_series(rec, f"/decisions/agent_{i}/alarm", t, cycles, alarms[i].astype(np.float64))
    rec.flush()
    return path


SLOW_EVERY = 10  # cycles between two rows of the slowly changing entities (the status period)


class GatewayRecorder:
    """Live recording of one gateway: buffered per cycle, sent as columns every ``batch``.

    Entities (under ``/agent_<i>``): ``positions``, ``z``, ``residual``, ``threshold_upper``,
    ``threshold_lower``, ``state`` (verdict codes, see the DBC; ``FAULT`` is the confirmed
    state), ``test_failed`` (1 where the per-cycle decision failed), ``health/<source>`` (frames
    received, missing, late, invalid) and ``bad_frames``; timelines ``cycle`` and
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
    ) -> None:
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
        self.rec.set_sinks(*sinks, default_blueprint=blueprint([agent_id], timing=True))
        self.path = path  # the file written (a new one per start)
        self.connect = connect
        self.viewer_behind = 0  # pushes that did not reach the viewer in VIEWER_WAIT
        self.batch = batch
        self._pushed_at = -np.inf  # bus time of the last push
        self.upper = np.asarray(upper, dtype=np.float64)
        self.lower = np.asarray(lower, dtype=np.float64)
        self._rows: dict[str, list[FloatArray]] = {}
        self._cycles: list[int] = []
        self._times: list[float] = []
        self._failed: list[int] = []  # CycleReport.test_failed per buffered cycle
        self._bit_index = np.arange(len(self.members), dtype=np.int64)
        # Thresholds, health counters and bad frames change slowly: every SLOW_EVERY cycles.
        self._slow: dict[str, list[FloatArray]] = {}
        self._slow_cycles: list[int] = []
        self._slow_times: list[float] = []
        self.samples = 0
        base = f"/agent_{agent_id}"
        names = [f"agent {j}" for j in self.members]
        for entity in ("residual", "z", "positions", "state", "test_failed"):
            series_style(self.rec, f"{base}/{entity}", names)
        timing = f"/timing/agent_{agent_id}"
        for j in self.members:
            series_style(self.rec, f"{timing}/sync_to_position/agent_{j}", ["p50", "p99", "max"])
            series_style(self.rec, f"{timing}/deadline/agent_{j}", ["missing", "late"])
            series_style(self.rec, f"{timing}/fault_to_status/agent_{j}", ["cycles", "ms"])
        series_style(self.rec, f"{timing}/sync_period", ["p50", "p99", "max", "deviation"])

    def add(self, report: CycleReport, monitor: GatewayMonitor, counters: FrameCounters) -> None:
        self._cycles.append(report.cycle)
        self._times.append(report.timestamp)
        row = self._rows
        row.setdefault("residual", []).append(report.residual)
        row.setdefault("z", []).append(report.z)
        row.setdefault("positions", []).append(report.positions)
        row.setdefault("state", []).append(np.array([float(s) for s in report.states]))
        self._failed.append(report.test_failed)
        if report.cycle % SLOW_EVERY == 0:
            self._slow_cycles.append(report.cycle)
            self._slow_times.append(report.timestamp)
            slow = self._slow
            slow.setdefault("threshold_upper", []).append(self.upper)
            slow.setdefault("threshold_lower", []).append(self.lower)
            for source, h in monitor.health.items():
                name = "command" if source == 0 else f"agent_{source}"
                slow.setdefault(f"health/{name}", []).append(
                    np.array([h.received, h.missing, h.late, h.invalid + h.counter_jumps], float)
                )
            slow.setdefault("bad_frames", []).append(np.array([float(counters.bad_total())]))
        self.samples += 1
        if len(self._cycles) >= self.batch or report.timestamp >= self._pushed_at + PUSH_SECONDS:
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
        if self._failed:  # the per-cycle decision's bits, unpacked once per batch
            bits = np.array(self._failed, dtype=np.int64)[:, None] >> self._bit_index & 1
            self._rows["test_failed"] = list(bits.astype(np.float64))
            self._failed = []
        self._send(self._cycles, self._times, self._rows)
        self._send(self._slow_cycles, self._slow_times, self._slow)
        self._rows, self._cycles, self._times = {}, [], []
        self._slow, self._slow_cycles, self._slow_times = {}, [], []

    def _send(
        self, cycles_: list[int], times_: list[float], rows_: dict[str, list[FloatArray]]
    ) -> None:
        if not cycles_:
            return
        cycles = np.array(cycles_, dtype=np.int64)
        times = np.array(times_, dtype=np.float64)
        times = np.where(np.isfinite(times), times, 0.0)
        for entity, rows in rows_.items():
            rr.send_columns(
                f"/agent_{self.agent}/{entity}",
                indexes=[
                    rr.TimeColumn("cycle", sequence=cycles),
                    rr.TimeColumn("bus_time", timestamp=times),
                ],
                columns=rr.Scalars.columns(scalars=np.concatenate(rows)).partition(
                    [len(r) for r in rows]
                ),
                recording=self.rec,
            )

    def _push(self, viewer_wait: float) -> bool:
        """What was sent, to the file (complete) and the viewer (as far as it takes in
        ``viewer_wait``); False when the viewer did not take it all."""
        try:
            self.rec.flush(timeout_sec=viewer_wait if self.connect is not None else 1e9)
        except RuntimeError:  # the SDK's "Flush timed out": the viewer is slow or absent
            self.viewer_behind += 1
            return False
        return True

    def close(self) -> str | None:
        """Send what is buffered, close the sinks; what went wrong with the viewer, if any."""
        self.flush()
        note = None
        if not self._push(CLOSE_WAIT):
            note = (
                f"the viewer at {self.connect} did not take the recording"
                f" ({self.viewer_behind} pushes behind); what it lacks is dropped"
                + (f", the file {self.path} is complete" if self.path is not None else "")
            )
        self.rec.disconnect()
        return note
