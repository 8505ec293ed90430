"""How the nodes end: a signal, a killed process, a restart, a viewer that is not there.

Each runs the real command in a child process (``python -m gateway``), sends it the signal and
reads what it left: its output, its recordings (Rerun's own reader) and its log.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from conftest import RecordedRun
from rerun.chunk import RrdReader

from gateway.store.recording import GatewayRecorder

REPO = Path(__file__).resolve().parents[2]
WAIT = 120.0  # s: a bound on a child that hangs (no timing goal)


def _start(*argv: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gateway", *argv],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(condition: Callable[[], bool], seconds: float = WAIT) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.05)
    return False


def _cycles(path: Path, entity: str) -> list[int]:
    """The ``cycle`` index of every row of ``entity`` in the recording at ``path``."""
    cycles: list[int] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a killed writer leaves no footer: said, then scanned
        for chunk in RrdReader(path).stream():
            if chunk.entity_path == entity and not chunk.is_static:
                batch = chunk.to_record_batch()
                cycles += batch.column(batch.schema.get_field_index("cycle")).to_pylist()
    return sorted(cycles)


def test_the_embedded_demo_stopped_by_sigterm_judges_what_ran(
    recorded: RecordedRun, tmp_path: Path
) -> None:
    """It used to die at once: no summary, and the recordings of its gateways cut short."""
    scenario = tmp_path / "long.yaml"
    scenario.write_text(
        "name: long\nduration: 40.0\nseed: 5\n"
        "faults:\n  - {agent: 2, kind: step, onset: 35.0, size: 0.3}\n"
    )
    out = tmp_path / "run"
    demo = _start(
        "demo",
        "--scenario",
        str(scenario),
        "--design",
        str(recorded.design),
        "--thresholds",
        str(recorded.thresholds),
        "--out-dir",
        str(out),
    )
    try:
        started = _wait_for(lambda: (out / "bus.log").exists() and (out / "bus.log").stat().st_size)
        assert started, demo.communicate(timeout=WAIT)
        time.sleep(2.0)
        demo.send_signal(signal.SIGTERM)
        stdout, stderr = demo.communicate(timeout=WAIT)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    assert demo.returncode == 0, (stdout, stderr)
    found = re.search(r"stopped by a signal after ([\d,]+) of 40,000 cycles", stdout)
    assert found, stdout
    ran = int(found[1].replace(",", ""))
    assert 0 < ran < 35_000  # stopped before the fault: it is not judged, so not missed
    assert "no false alarm" in stdout and "Traceback" not in stderr, (stdout, stderr)
    for i in (1, 2, 3):  # closed as at the end: every cycle the gateway decided is there
        cycles = _cycles(out / f"gateway_{i}.rrd", f"/agent_{i}/residual")
        assert cycles[-1] >= ran - 2, (i, cycles[-1], ran)


def test_a_gateway_stops_on_sigint_when_its_viewer_is_not_there(
    recorded: RecordedRun, tmp_path: Path
) -> None:
    """``--connect`` to an address where no viewer listens: it used to block ~60 s on SIGINT,
    then end in a traceback with rc 1, its log not closed and its bus not shut down."""
    log = tmp_path / "gateway.log"
    gateway = _start(
        "gateway",
        "--agent",
        "1",
        "--interface",
        "virtual",
        "--channel",
        f"stops-{os.getpid()}",
        "--design",
        str(recorded.design),
        "--thresholds",
        str(recorded.thresholds),
        "--connect",
        "rerun+http://127.0.0.1:9/proxy",  # the discard port: nothing listens there
        "--record",
        str(tmp_path),
        "--log",
        str(log),
    )
    try:
        assert _wait_for(log.exists), gateway.communicate(timeout=WAIT)
        time.sleep(1.0)
        gateway.send_signal(signal.SIGINT)
        _, stderr = gateway.communicate(timeout=30)  # ~7 s: 2 s for the viewer, 5 in rerun
    finally:
        if gateway.poll() is None:
            gateway.kill()
            gateway.wait()
    assert gateway.returncode == 0, stderr
    assert "Traceback" not in stderr, stderr
    assert "the viewer at rerun+http://127.0.0.1:9/proxy did not take the recording" in stderr
    assert f"the file {tmp_path / 'gateway_1.rrd'} is complete" in stderr
    assert "0 frames in" in stderr  # the log was closed (its writer says so)
    assert (tmp_path / "gateway_1_timing.json").exists()


def test_a_killed_gateway_leaves_all_but_its_last_second(
    recorded: RecordedRun, tmp_path: Path
) -> None:
    """SIGKILL mid-run (a replay at recorded speed): the recording is pushed to its file once
    per second of bus time, so it holds the cycles up to the last push. It used to hold none
    (everything was still in the SDK's buffers)."""
    replay = _start(
        "replay",
        str(recorded.log),
        "--agent",
        "1",
        "--realtime",
        "--thresholds",
        str(recorded.thresholds),
        "--design",
        str(recorded.design),
        "--record",
        str(tmp_path),
        "--out",
        str(tmp_path / "status.log"),
    )
    path = tmp_path / "gateway_1.rrd"
    try:
        # The file is made empty at the start and written at the first cycle: from then on the
        # replay runs at recorded speed, so 2.5 s later it is ~2.5 s into the 4 s log.
        assert _wait_for(lambda: path.exists() and path.stat().st_size > 0, 30.0)
        time.sleep(2.5)
        running = replay.poll() is None
        replay.kill()
        replay.communicate(timeout=WAIT)
    finally:
        if replay.poll() is None:
            replay.kill()
            replay.wait()
    assert running, "the replay ended before it was killed"
    cycles = _cycles(path, "/agent_1/residual")
    print(f"recording of the killed replay: cycles {cycles[0]}..{cycles[-1]}")
    assert 900 <= len(cycles) < 3_500, len(cycles)  # ~1 s of 4 s: killed mid-run
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))  # none lost before it


def test_a_restarted_gateway_writes_a_new_recording(tmp_path: Path) -> None:
    """The restarted gateway used to truncate the recording of its first run."""
    path = tmp_path / "gateway_1.rrd"
    first = GatewayRecorder(1, (1, 2, 3), np.ones(3), -np.ones(3), "r", path=path)
    assert first.path == path
    second = GatewayRecorder(1, (1, 2, 3), np.ones(3), -np.ones(3), "r", path=path)
    assert second.path == tmp_path / "gateway_1.1.rrd"
    assert first.close() is None and second.close() is None
    third = GatewayRecorder(1, (1, 2, 3), np.ones(3), -np.ones(3), "r", path=path)
    assert third.path == tmp_path / "gateway_1.2.rrd"
    third.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "gateway_1.1.rrd",
        "gateway_1.2.rrd",
        "gateway_1.rrd",
    ]
