"""Integration on python-can's virtual bus: FCC, three ECUs and three gateways.

Verdicts are read off the bus and decoded with cantools from the DBC (not with the project's
codec, and not from the gateways' internals).
"""

from __future__ import annotations

import itertools
import threading
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from status_tap import StatusTap

from gateway.fdi.monitor import MonitorConfig
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuFaults


def _first(history: list[tuple[int, str]], state: str, after: int = 0) -> int | None:
    return next((c for c, s in history if s == state and c >= after), None)


def _run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    **kwargs: object,
) -> tuple[object, StatusTap]:
    tap = StatusTap()
    run = build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        listeners=[tap],
        channel=f"test-{threading.get_ident()}-{id(tap)}",
        **kwargs,
    )  # type: ignore[arg-type]
    return run, tap


SHORT = Scenario(
    "short",
    duration=6.0,
    seed=77,
    faults=(
        FaultSpec(agent=1, kind="step", onset=3.0, size=0.3),
        FaultSpec(agent=3, kind="step", onset=4.5, size=-0.3),
    ),
)


def test_status_frames_show_faults_detected_and_isolated(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    _, tap = _run(system, designs, thresholds, SHORT, record_dir=tmp_path, recording_id="test-rec")
    for gateway in (1, 2, 3):
        a1 = tap.states(gateway, 1)
        a2 = tap.states(gateway, 2)
        a3 = tap.states(gateway, 3)
        # Start-up: NOT_READY during the warm-up, then OK.
        assert a1[0][1] == "NOT_READY"
        assert _first(a1, "OK") == 200
        # Agent 1's fault at cycle 3000 is reported within 20 ms, agent 3's at 4500 too.
        detected1 = _first(a1, "FAULT")
        detected3 = _first(a3, "FAULT")
        assert detected1 is not None and 3000 <= detected1 < 3020
        assert detected3 is not None and 4500 <= detected3 < 4520
        # Isolation: nothing before the onsets, agent 2 never blamed.
        assert all(s != "FAULT" for c, s in a1 if c < 3000)
        assert all(s != "FAULT" for c, s in a3 if c < 4500)
        assert all(s in ("OK", "NOT_READY") for _, s in a2)
        # Cycle time: one status frame every 10 cycles, plus one at each change.
        cycles = [c for c, _ in a1]
        assert all(b - a <= 10 for a, b in itertools.pairwise(cycles))
        assert len(cycles) >= 600
    # Recordings read back: one residual sample per cycle, vectors of three.
    for i in (1, 2, 3):
        reader = RrdReader(tmp_path / f"gateway_{i}.rrd")
        assert [r.recording_id for r in reader.recordings()] == ["test-rec"]
        rows = 0
        values = []
        for chunk in reader.stream():
            if chunk.entity_path == f"/agent_{i}/residual" and not chunk.is_static:
                rows += chunk.num_rows
                batch = chunk.to_record_batch()
                column = batch.column(batch.schema.get_field_index("Scalars:scalars"))
                values.extend(column.to_pylist())
        assert rows == 6000
        assert all(len(v) == 3 for v in values)
        residual = np.array(values)
        q = designs[i].members.index(1)
        assert residual[3100:, q].mean() == pytest.approx(0.3, abs=0.02)  # agent 1 faulty


def test_silent_ecu_is_comm_lost_never_fault_and_recovers(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
) -> None:
    silent = set(range(2000, 2500))
    scenario = Scenario("silence", duration=4.0, seed=5)
    run, tap = _run(
        system,
        designs,
        thresholds,
        scenario,
        ecu_faults={2: EcuFaults(silent=silent)},
        monitor=MonitorConfig(deadline_cycles=2, warmup_cycles=200),
    )
    for gateway in (1, 2, 3):
        h = tap.states(gateway, 2)
        lost = _first(h, "COMM_LOST")
        assert lost is not None and 2000 <= lost <= 2002  # within the 2-cycle deadline
        back = _first(h, "OK", after=2500)
        # Frames resume at 2500 (the first one is a counter jump: the ECU's alive counter
        # stopped while it was silent), then 200 cycles of NOT_READY.
        assert back is not None and 2500 <= back <= 2500 + 1 + 200 + 1
        assert all(s != "FAULT" for _, s in h)
        between = [s for c, s in h if lost <= c < 2500]
        assert set(between) == {"COMM_LOST"}
        # The other agents stay evaluated where they do not need agent 2's frames.
        if gateway != 2:
            other = 1 if gateway == 3 else 3
            assert all(s == "OK" for c, s in tap.states(gateway, other) if c > 300)
        else:
            # Gateway 2 forms z_2j = y_2 - y_j: without its own position nothing is evaluable.
            assert _first(tap.states(2, 1), "COMM_LOST") == lost
        assert run.gateways[gateway].monitor.health[2].missing == 500


def test_corrupted_frames_are_counted_flagged_and_survived(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
) -> None:
    corrupt = {1000: "crc", 1500: "length", 2000: "counter"}
    scenario = Scenario("corrupt", duration=3.0, seed=9)
    run, tap = _run(
        system, designs, thresholds, scenario, ecu_faults={3: EcuFaults(corrupt=corrupt)}
    )
    for gateway in (1, 2, 3):
        node = run.gateways[gateway]
        assert node.reports == 3000  # every cycle processed: nothing stopped the gateway
        assert node.counters.bad == {"crc": 1, "length": 1}
        health = node.monitor.health[3]
        assert health.invalid == 2
        assert health.counter_jumps >= 1
        h = tap.states(gateway, 3)
        for cycle in corrupt:
            invalid = _first(h, "DATA_INVALID", after=cycle)
            assert invalid is not None and invalid - cycle <= 2
        assert all(s != "FAULT" for _, s in h)
        assert h[-1][1] == "OK"
    # And the tap decoded exactly the frames that were on the bus: the bad ones fail.
    db = tap.db
    position3 = db.get_message_by_name("ECU_Position_3").frame_id
    assert sum(1 for m in tap.frames if m.arbitration_id == position3 and m.dlc != 8) == 1
