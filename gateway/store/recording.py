"""Rerun recordings: residuals, thresholds, decisions and positions on time and cycle axes.

Every process of one run logs into its own ``.rrd`` with the same recording id, so
``rerun <run dir>/*.rrd`` shows them as one recording. Series are sent as columns (one call per
entity for a whole batch of cycles), never one call per scalar.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from gateway.model.agents import FloatArray

if TYPE_CHECKING:
    from gateway.bus.health import FrameCounters
    from gateway.fdi.monitor import CycleReport, GatewayMonitor

APPLICATION_ID = "hil-fdi"


def blueprint(agent_ids: Sequence[int]) -> rrb.Blueprint:
    """One panel per gateway agent: its residuals against their thresholds."""
    panels = [
        rrb.TimeSeriesView(origin=f"/agent_{i}", name=f"Gateway {i}: residuals vs thresholds")
        for i in agent_ids
    ]
    return rrb.Blueprint(rrb.Vertical(*panels), collapse_panels=True)


def open_recording(path: Path, recording_id: str, agent_ids: Sequence[int]) -> rr.RecordingStream:
    """A recording stream that writes to ``path`` (and carries the layout)."""
    path.parent.mkdir(parents=True, exist_ok=True)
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


class GatewayRecorder:
    """Live recording of one gateway: buffered per cycle, sent as columns every ``batch``.

    Entities (under ``/agent_<i>``): ``positions``, ``z``, ``residual``, ``threshold_upper``,
    ``threshold_lower``, ``state`` (verdict codes, see the DBC), ``health/<source>`` (frames
    received, missing, late, invalid) and ``bad_frames``; timelines ``cycle`` and
    ``bus_time`` (the SYNC frame's bus timestamp).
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
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint([agent_id]))
        self.path = path
        self.batch = batch
        self.upper = np.asarray(upper, dtype=np.float64)
        self.lower = np.asarray(lower, dtype=np.float64)
        self._rows: dict[str, list[FloatArray]] = {}
        self._cycles: list[int] = []
        self._times: list[float] = []
        self.samples = 0
        base = f"/agent_{agent_id}"
        names = [f"agent {j}" for j in self.members]
        for entity in ("residual", "z", "positions", "state"):
            series_style(self.rec, f"{base}/{entity}", names)

    def add(self, report: CycleReport, monitor: GatewayMonitor, counters: FrameCounters) -> None:
        self._cycles.append(report.cycle)
        self._times.append(report.timestamp)
        row = self._rows
        row.setdefault("residual", []).append(report.residual)
        row.setdefault("z", []).append(report.z)
        row.setdefault("positions", []).append(report.positions)
        row.setdefault("state", []).append(np.array([float(s) for s in report.states]))
        row.setdefault("threshold_upper", []).append(self.upper)
        row.setdefault("threshold_lower", []).append(self.lower)
        for source, h in monitor.health.items():
            name = "command" if source == 0 else f"agent_{source}"
            row.setdefault(f"health/{name}", []).append(
                np.array([h.received, h.missing, h.late, h.invalid + h.counter_jumps], float)
            )
        row.setdefault("bad_frames", []).append(np.array([float(counters.bad_total())]))
        self.samples += 1
        if len(self._cycles) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if not self._cycles:
            return
        cycles = np.array(self._cycles, dtype=np.int64)
        times = np.array(self._times, dtype=np.float64)
        times = np.where(np.isfinite(times), times, 0.0)
        for entity, rows in self._rows.items():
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
        self._rows = {}
        self._cycles = []
        self._times = []

    def close(self) -> None:
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
