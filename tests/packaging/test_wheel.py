"""A non-editable install (``pip install .``) runs the demo: its DBC and presets are in the wheel.

The project is installed into a fresh virtual environment made here, from a copy of the files
git knows (pip builds in the source tree and would leave ``build/`` and ``*.egg-info`` in the
checkout; a stale ``build/lib`` could also put files into the wheel that the tree no longer
has). Every command then runs from a directory outside the repository with the environment's
own ``hil-fdi``, so nothing can be imported or read from the checkout. pip uses its cache and
the registry as configured on the machine; if it cannot install, the test fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

REPO = Path(__file__).resolve().parents[2]

# Agent 1's bias step at 1 s, 2 s before the end: every gateway monitors agent 1.
SCENARIO = """\
name: packaging-check
duration: 3.0
seed: 7
faults:
  - {agent: 1, kind: step, onset: 1.0, size: 0.3}
"""


def _run(args: list[str | Path], cwd: Path, env: dict[str, str]) -> str:
    done = subprocess.run(
        [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, (
        f"{' '.join(str(a) for a in args)}: exit {done.returncode}\n"
        f"stdout:\n{done.stdout[-4000:]}\nstderr:\n{done.stderr[-4000:]}"
    )
    return done.stdout


def _copy_project(dest: Path) -> None:
    """The files git tracks or would track (new, not ignored), as in a fresh clone."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.decode()
    for name in filter(None, listed.split("\0")):
        source = REPO / name
        if source.is_file():  # a tracked file deleted in the work tree is not copied
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)


@pytest.mark.slow
def test_installed_wheel_runs_the_demo(tmp_path: Path) -> None:
    source = tmp_path / "source"
    _copy_project(source)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python, hil_fdi = venv / "bin" / "python", venv / "bin" / "hil-fdi"
    _run([python, "-m", "pip", "install", "--quiet", "."], source, env)

    work = tmp_path / "work"
    work.mkdir()
    # The installed package, not the checkout, and the DBC from its package data.
    located = _run(
        [
            python,
            "-c",
            "import gateway; from gateway.bus.codec import default_dbc_path;"
            " print(gateway.__file__); print(default_dbc_path())",
        ],
        work,
        env,
    ).split()
    installed = Path(located[0]).parent
    assert installed.is_relative_to(venv), located
    assert Path(located[1]) == installed / "dbc" / "hil_fdi.dbc"
    assert Path(located[1]).read_bytes() == (REPO / "dbc" / "hil_fdi.dbc").read_bytes()

    (work / "scenario.yaml").write_text(SCENARIO)
    # demo would calibrate missing thresholds with 20 runs of 60 s: made small here instead.
    _run([hil_fdi, "design", "--out", "design.json"], work, env)
    _run(
        [
            hil_fdi,
            "calibrate",
            "--runs",
            "2",
            "--duration",
            "5",
            "--design",
            "design.json",
            "--out",
            "thresholds.json",
        ],
        work,
        env,
    )
    out = _run(
        [
            hil_fdi,
            "demo",
            "--scenario",
            "scenario.yaml",
            "--design",
            "design.json",
            "--thresholds",
            "thresholds.json",
            "--out-dir",
            "run",
        ],
        work,
        env,
    )
    # Exit 0 is the passing diagnosis; the three gateways isolate agent 1's fault.
    assert "no false alarm" in out, out
    assert out.count("yes") == 3, out
    log = work / "run" / "bus.log"
    assert log.stat().st_size > 0
    with can.LogReader(log) as reader:
        ids = {msg.arbitration_id for msg in reader}
    assert {0x100, 0x111, 0x121} <= ids, sorted(ids)
