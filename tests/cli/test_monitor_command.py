"""``hil-fdi monitor`` from the command line: on the demo's bus log, printed once (as in a log
or a pipe) and drawn live in a terminal (tmux), read back with ``tmux capture-pane``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import RecordedRun

from gateway.cli import main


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
