"""The demo's timing table and the gateway's timing lines, on synthetic figures; the timing
file a gateway writes and the demo reads back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gateway.cli._output import timing_lines, timing_table
from gateway.errors import ConfigError
from gateway.fdi.telemetry import FaultEpisode, SyncTiming, TimingSummary
from gateway.store.artifacts import load_fault_episodes, save_timing, timing_path


def _watcher() -> SyncTiming:
    """ECU 1 always 0.2 ms after its SYNC; ECU 2 0.3 ms, but 3 ms every 100th cycle (1 %: its
    p99 is still 0.3 ms, to the 1 µs bin) and 6 ms every 500th; the SYNC every 1 ms with one
    interval of 1.5 ms."""
    sync = SyncTiming([1, 2], 1e-3, 4096)
    t = 50.0
    for k in range(1000):
        t += 1.5e-3 if k == 600 else 1e-3
        sync.on_sync(k % 4096, t)
        sync.on_position(1, k % 4096, t + 0.2e-3)
        late = 6e-3 if k % 500 == 0 else 3e-3 if k % 100 == 0 else 0.3e-3
        sync.on_position(2, k % 4096, t + late)
    return sync


def _row(text: str, start: str) -> list[str]:
    return next(line.split() for line in text.splitlines() if line.strip().startswith(start))


def test_demo_timing_table_on_synthetic_figures() -> None:
    episodes = (FaultEpisode(1, 3002, 3004, 53.004, 53.004 + 31e-6),)
    text = timing_table(
        _watcher().summary(), {1: episodes, 2: (), 3: "no gateway_3_timing.json"}, "test clock"
    )
    assert "(test clock)" in text
    # ECU, frames, p50, p99, max, >= 2 ms, >= 5 ms
    assert _row(text, "ECU 1") == ["ECU", "1", "1000", "0.200", "0.200", "0.200", "0", "0"]
    assert _row(text, "ECU 2") == ["ECU", "2", "1000", "0.301", "0.301", "6.000", "10", "2"]
    assert "SYNC period: p50 1.000 p99 1.000 max 1.500 ms, min 1.000 ms (999 intervals;" in text
    assert "largest deviation 0.500 ms" in text
    assert _row(text, "1  ") == ["1", "1", "3002", "3004", "2", "0.031"]
    assert _row(text, "2  ") == ["2", "no", "fault", "raised"]
    assert _row(text, "3  ") == ["3", "no", "gateway_3_timing.json"]


def test_gateway_timing_lines() -> None:
    sync = _watcher()
    timing = TimingSummary(1, sync.summary(), (FaultEpisode(2, 10, 13, 1.0, 1.0002),), 1)
    lines = timing_lines("gateway 1", timing)
    assert lines[0].startswith("gateway 1: agent 1 SYNC->position p50 0.200 p99 0.200 max 0.200")
    assert "(1000 frames, 10 >= 2 ms)" in lines[1]
    assert "deadline misses: -1 missing, -1 late" in lines[1]  # no monitor behind a watcher
    assert "SYNC period p50 1.000 p99 1.000 max 1.500 ms, up to 0.500 ms" in lines[2]
    assert lines[3] == (
        "gateway 1: agent 2 FAULT: 3 cycles from the first crossing (cycle 10) to the status"
        " frame (cycle 13), 0.200 ms from that cycle's SYNC to its send"
    )


def test_timing_file_round_trip_and_refusals(tmp_path: Path) -> None:
    e = FaultEpisode(1, 3002, 3004, 53.004, 53.004031)
    timing = TimingSummary(1, _watcher().summary(), (e,), 1)
    path = timing_path(tmp_path, 1)
    save_timing(path, timing, "gateway 1")
    data = json.loads(path.read_text())
    assert data["measured_by"] == "gateway 1" and data["sources"][1]["latency"]["count"] == 1000
    assert load_fault_episodes(path) == (e,)
    path.write_text(json.dumps({"format": "hil-fdi-timing/1", "faults": [{"agent": 1}]}))
    with pytest.raises(ConfigError, match=r"faults\.0: expected the keys"):
        load_fault_episodes(path)
    path.write_text(json.dumps({"format": "hil-fdi-design/2"}))
    with pytest.raises(ConfigError, match=r"expected a timing file of format .hil-fdi-timing/1."):
        load_fault_episodes(path)
