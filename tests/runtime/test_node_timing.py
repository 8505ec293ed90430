"""The gateway's timing telemetry: a node fed frames with known timestamps, and the
fault-to-status latency of a short embedded run checked against the bus and the recording."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from rerun.chunk import RrdReader

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run, make_gateway_node, scenario_signals
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import FccNode, ecu_for

T = 1e-3
CYCLES = 500
LATE = {100, 300}  # cycles whose agent 3 frame comes 2.5 ms after its SYNC: past the deadline


def _sync_time(k: int) -> float:
    return 10.0 + k * T + (30e-6 if k % 5 == 0 else 0.0)


def _delay(agent: int, k: int) -> float:
    if agent == 1:
        return 100e-6 + (k % 10) * 10e-6  # 100, 110, ..., 190 µs, 50 frames each
    if agent == 2:
        return 400e-6
    return 2.5e-3 if k in LATE else 200e-6


def test_node_fed_frames_with_known_timestamps(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    node = make_gateway_node(1, designs, thresholds, codec)
    signals = scenario_signals(system, Scenario("timing", duration=CYCLES * T, seed=4))
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = {j: ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids}
    frames: list[can.Message] = []
    for k in range(CYCLES):
        command = fcc.command(k)
        command.timestamp = _sync_time(k)
        frames.append(command)
        for j, ecu in ecus.items():
            for msg in ecu.on_message(command):
                msg.timestamp = _sync_time(k) + _delay(j, k)
                frames.append(msg)
    frames.sort(key=lambda m: m.timestamp)  # bus order
    for msg in frames:
        node.on_message(msg)
    timing = node.timing()
    by_source = {s.source: s for s in timing.sync.sources}
    a1, a2, a3 = by_source[1], by_source[2], by_source[3]
    assert a1.latency.count == a2.latency.count == a3.latency.count == CYCLES
    # Nearest rank: the 250th of 500 sorted values is 140 µs, the 495th 190 µs; a quantile is
    # the upper edge of its 1 µs bin, the maximum is exact.
    assert a1.latency.p50 == pytest.approx(140e-6, abs=1.01e-6)
    assert a1.latency.p99 == pytest.approx(190e-6, abs=1.01e-6)
    assert a1.latency.max == pytest.approx(190e-6, abs=1e-9)
    assert a1.latency.min == pytest.approx(100e-6, abs=1e-9)
    assert a2.latency.max == pytest.approx(400e-6, abs=1e-9)
    assert a3.latency.max == pytest.approx(2.5e-3, abs=1e-9)
    assert a3.latency.later_than(0.002) == len(LATE)
    assert a3.latency.later_than(0.005) == 0
    # The deadline misses are the monitor's: the two frames past the 2-cycle deadline were
    # decided missing, then dropped as late.
    assert (a3.missing, a3.late) == (len(LATE), len(LATE))
    assert (a1.missing, a1.late, a2.missing, a2.late) == (0, 0, 0, 0)
    period = timing.sync.sync_period
    assert period.count == CYCLES - 1
    assert period.p50 == pytest.approx(T, abs=1.01e-6)
    assert period.max == pytest.approx(T + 30e-6, abs=1e-9)
    assert period.min == pytest.approx(T - 30e-6, abs=1e-9)
    assert timing.sync.deviation == pytest.approx(30e-6, abs=1e-9)
    assert timing.faults == () and timing.faults_raised == 0
    node.close()


class _Tap:
    """Every frame on the bus, as it was sent (timestamps set by the embedded bus)."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message(self, msg: can.Message) -> list[can.Message]:
        self.frames.append(msg)
        return []


FAULT_RUN = Scenario(
    "fault", duration=3.3, seed=77, faults=(FaultSpec(agent=1, kind="step", onset=3.0, size=0.3),)
)


def test_fault_to_status_latency_on_an_embedded_run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    tap = _Tap()
    run = build_and_run(
        system,
        designs,
        thresholds,
        FAULT_RUN,
        listeners=[tap],
        record_dir=tmp_path,
        recording_id="timing",
        channel=f"test-{threading.get_ident()}-{id(tap)}",
    )
    db = cantools.database.load_file(str(default_dbc_path()), strict=True)
    command = db.get_message_by_name("FCC_Command")
    sync_at: dict[int, float] = {}  # cycle counter -> SYNC timestamp (the run is < 4096 cycles)
    for msg in tap.frames:
        if msg.arbitration_id == command.frame_id:
            sync_at[int(command.decode(msg.data)["Cycle"])] = msg.timestamp
    n = thresholds.persistence.n
    for i in system.agent_ids:
        # The bus: the first GW_Status_i frame with agent 1 FAULT, and when it was sent.
        status = db.get_message_by_name(f"GW_Status_{i}")
        first = next(
            (msg, int(sig["Cycle"]))
            for msg in tap.frames
            if msg.arbitration_id == status.frame_id
            and (sig := status.decode(msg.data, decode_choices=False))["State_A1"] == 1
        )
        # The recording: the residual of agent 1's component against its thresholds.
        q = designs[i].members.index(1)
        residual = _recorded(tmp_path / f"gateway_{i}.rrd", f"/agent_{i}/residual")[:, q]
        th = thresholds.gateways[i]
        exceed = (residual > th.upper[q]) | (residual < th.lower[q])
        window = np.flatnonzero(exceed[first[1] - n + 1 : first[1] + 1])
        crossing = first[1] - n + 1 + int(window[0])

        timing = run.gateways[i].timing()
        (episode,) = timing.faults
        assert timing.faults_raised == 1
        assert episode.agent == 1
        assert episode.status_cycle == first[1]
        assert episode.crossing_cycle == crossing
        assert 3000 <= crossing < episode.status_cycle
        assert episode.cycles >= thresholds.persistence.k - 1
        assert episode.sent_timestamp == first[0].timestamp
        assert episode.seconds == pytest.approx(first[0].timestamp - sync_at[first[1]], abs=1e-9)
        assert 0 < episode.seconds < T  # the embedded bus: within its cycle
        # The timing panel: one row every 1000 cycles and one at the end.
        rows = _recorded(
            tmp_path / f"gateway_{i}.rrd", f"/timing/agent_{i}/sync_to_position/agent_1"
        )
        assert rows.shape == (4, 3)
        assert np.all(np.isfinite(rows)) and np.all(rows[:, 2] < 0.1)  # ms: µs on this bus
        fault = _recorded(
            tmp_path / f"gateway_{i}.rrd", f"/timing/agent_{i}/fault_to_status/agent_1"
        )
        assert fault.shape == (1, 2) and fault[0, 0] == episode.cycles
        assert math.isclose(fault[0, 1], episode.seconds * 1e3, rel_tol=1e-9)


def _recorded(path: Path, entity: str) -> np.ndarray:
    """The scalar rows of ``entity`` in a recording, in cycle order."""
    rows: list[tuple[int, list[float]]] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        values = batch.column(batch.schema.get_field_index("Scalars:scalars")).to_pylist()
        cycles = batch.column(batch.schema.get_field_index("cycle")).to_pylist()
        rows.extend(zip(cycles, values, strict=True))
    rows.sort(key=lambda r: r[0])
    return np.array([v for _, v in rows], dtype=np.float64)
