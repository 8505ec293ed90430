"""The command line: help, errors and the design command end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gateway.cli import main


def test_help_lists_the_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in ("design", "sweep", "calibrate", "simulate"):
        assert command in out


def test_python_dash_m_gateway_is_the_same_command() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "gateway", "--version"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0 and "hil-fdi" in done.stdout


def test_bad_config_gives_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "c.yaml"
    bad.write_text("frame_period: 0.001\nagents: all\n")
    assert main(["design", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "agents: expected a non-empty list of agents, got 'all'" in err


def test_design_writes_a_verified_artifact(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "accepted" in text and "REJECTED" not in text
    data = json.loads(out.read_text())
    assert data["format"] == "hil-fdi-design/2"
    assert [g["agent_id"] for g in data["gateways"]] == [1, 2, 3]
    assert all(g["verification"]["accepted"] for g in data["gateways"])
