"""``hil-fdi monitor`` from the command line: on the demo's bus log, printed once (as in a log
or a pipe) and drawn live in a terminal (tmux), read back with ``tmux capture-pane``."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from conftest import RecordedRun
from rich.console import Console

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import AgentState
from gateway.cli import main
from gateway.cli.monitor import CHANGE_GAP, follow, render
from gateway.logs.buslog import audit_for, read_log
from gateway.runtime.bus_monitor import BusMonitor
from gateway.store.config import load_system, preset_path
from gateway.workflows import hil_codec


def test_printed_once_it_shows_every_gateways_verdicts_and_every_sources_frames(
    recorded: RecordedRun, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["monitor", "--log-file", str(recorded.log), "--once", "--width", "120"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.startswith("SYNC cycle 3,999, 0 ms ago;")
    rows: dict[str, list[str]] = {}  # first column: the rows of both tables, in order
    for line in out.splitlines():
        if line.count("│") > 3:
            rows.setdefault(line.split("│")[1].strip(), []).append(line)
    for g in (1, 2, 3):
        row = [cell.strip() for cell in rows[f"gateway {g}"][0].split("│")[2:5]]
        # Agent 1 faulty from 2 s, agent 3 from 3.2 s (the demo's scenario), agent 2 healthy.
        assert [cell.split()[0] for cell in row] == ["FAULT", "OK", "FAULT"], row
    sync = [cell.strip() for cell in rows["SYNC"][0].split("│")[1:8]]
    assert sync == ["SYNC", "4,000", "1,000", "0", "0", "0", "0"]
    assert "cycle 2,009: gateway 1: agent 1 OK -> FAULT" in out


def test_drawn_live_in_a_terminal_it_redraws_in_place(
    recorded: RecordedRun, tmp_path: Path
) -> None:
    """In a tmux pane of 120 x 45 at the log's recorded speed: after 3 s the screen holds one
    view (drawn in place, not scrolled), its SYNC cycle between 2,000 and 4,000."""
    if shutil.which("tmux") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("tmux is needed for this test in CI (scripts/test installs it as root)")
        pytest.skip("no tmux here (scripts/test installs it as root)")
    socket = f"hil-fdi-test-{os.getpid()}"
    command = (
        f"{sys.executable} -m gateway monitor --log-file {recorded.log} --realtime"
        " --refresh 0.1; sleep 30"
    )
    tmux = ["tmux", "-L", socket]
    subprocess.run([*tmux, "new-session", "-d", "-x", "120", "-y", "45", command], check=True)
    try:
        time.sleep(4.0)
        screen = subprocess.run(
            [*tmux, "capture-pane", "-p", "-t", "0"], check=True, capture_output=True, text=True
        ).stdout
    finally:
        subprocess.run([*tmux, "kill-server"], check=False)
    (tmp_path / "screen.txt").write_text(screen)
    print(screen)
    assert screen.count("verdicts (how long held)") == 1, screen
    header = next(line for line in screen.splitlines() if line.startswith("SYNC cycle"))
    cycle = int(header.split()[2].rstrip(",").replace(",", ""))
    assert 2000 <= cycle <= 4000, header
    assert "gateway 3" in screen and "frames per source" in screen


def test_a_verdict_change_is_drawn_with_the_next_frame_not_at_the_next_refresh(
    recorded: RecordedRun,
) -> None:
    # The clock is the frames' own time, so the test is about the order of frames and draws,
    # not about this machine's speed. A refresh of 10 s would draw nothing between the first
    # view and the end of the 4 s log; every verdict change must be drawn all the same, with
    # the first frame taken after it once CHANGE_GAP has passed since the view before.
    codec = FrameCodec()
    monitor = BusMonitor(codec, 0.001)
    frames = list(read_log(recorded.log, audit_for(recorded.log, codec.frame_ids)))
    now = [0.0]

    def clock() -> float:
        return now[0]

    def timed() -> Iterator[can.Message]:
        for msg in frames:
            now[0] = float(msg.timestamp)
            yield msg

    draws: list[tuple[float, int, AgentState | None]] = []

    def draw() -> None:
        verdict = monitor.snapshot().verdicts.get((1, 1))
        draws.append((now[0], monitor.verdict_changes, None if verdict is None else verdict.state))

    follow(timed(), monitor, draw, refresh=10.0, clock=clock)
    assert draws[0][0] == float(frames[0].timestamp)  # at once
    assert draws[-1][1] == monitor.verdict_changes  # every change drawn
    # Gateway 1's FAULT about agent 1 (cycle 2,009): drawn within the gap of its frame.
    fault_at = next(
        float(m.timestamp)
        for m in frames
        if m.arbitration_id == 0x121 and codec.decode(m).states[1] is AgentState.FAULT  # type: ignore[union-attr]
    )
    shown = next(t for t, _, state in draws if state is AgentState.FAULT)
    assert fault_at <= shown <= fault_at + CHANGE_GAP + 0.001
    # Between changes nothing is drawn: fewer views than changes plus the first.
    assert len(draws) <= monitor.verdict_changes + 1


@pytest.mark.parametrize(
    ("preset", "rates"),
    [
        ("paper.yaml", "of 1,000,000 bit/s;"),
        ("six.yaml", "of CAN FD at 1,000,000 bit/s, data phase 5,000,000 bit/s;"),
    ],
)
def test_the_header_names_the_bit_rates_the_load_is_counted_at(preset: str, rates: str) -> None:
    system = load_system(preset_path(preset))
    codec = hil_codec(system)
    view = render(
        BusMonitor(codec, system.frame_period).snapshot(),
        system.agent_ids,
        1_000_000,
        codec.data_bitrate,
    )
    console = Console(file=io.StringIO(), width=200)
    console.print(view)
    header = console.file.getvalue().splitlines()[0]  # type: ignore[attr-defined]
    assert header.startswith("no SYNC yet; 0 frames/s, bus load 0.0%-0.0%"), header
    assert rates in header, header
