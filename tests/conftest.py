"""Shared fixtures: the paper preset and its deployed design (computed once per session)."""

from __future__ import annotations

import gc
import logging
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import can.interfaces.virtual
import pytest

from gateway.bus.embedded import open_channels as embedded_channels
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import CusumSettings
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.sim.calibration import calibrate
from gateway.sim.scenario import generate
from gateway.sim.simulate import SimulationResult, simulate
from gateway.store.config import load_scenario, load_system
from gateway.synthesis.design import FilterDesign
from gateway.synthesis.methods import DiscreteSynthesis
from gateway.workflows import calibration_scenario


@pytest.fixture(scope="session")
def system() -> SystemConfig:
    return load_system()


@pytest.fixture(scope="session")
def designs(system: SystemConfig) -> dict[int, FilterDesign]:
    outcomes = DiscreteSynthesis().design(system)
    result = {}
    for o in outcomes:
        assert o.design is not None, o.status
        result[o.agent_id] = o.design
    return result


CALIBRATION_SEEDS = list(range(1000, 1020))


@pytest.fixture(scope="session")
def calibration_runs(system: SystemConfig, designs: dict[int, FilterDesign]) -> SimulationResult:
    """The fault-free runs ``hil-fdi calibrate`` makes: 20 of 60 s."""
    scenario = calibration_scenario(load_scenario(), 60.0)
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    signals = generate(scenario, system.agent_ids, system.frame_period, bounds, CALIBRATION_SEEDS)
    return simulate(system, designs, signals)


def _calibrated(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    runs: SimulationResult,
    cusum: CusumSettings | None,
) -> Thresholds:
    return calibrate(
        runs,
        designs,
        warmup=1.0,
        margin=0.25,
        persistence=Persistence(3, 5),
        model_hash=system.model_hash,
        cusum=cusum,
    )


@pytest.fixture(scope="session")
def thresholds(
    system: SystemConfig, designs: dict[int, FilterDesign], calibration_runs: SimulationResult
) -> Thresholds:
    """Thresholds as ``hil-fdi calibrate`` makes them."""
    return _calibrated(system, designs, calibration_runs, None)


@pytest.fixture(scope="session")
def cusum_thresholds(
    system: SystemConfig, designs: dict[int, FilterDesign], calibration_runs: SimulationResult
) -> Thresholds:
    """As ``hil-fdi calibrate --decision cusum`` makes them, on the same runs."""
    return _calibrated(system, designs, calibration_runs, CusumSettings())


def _children() -> set[int]:
    """Live child processes of this test process (from /proc, no extra dependency)."""
    me = str(os.getpid())
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me and fields[0] != "Z":
            found.add(int(stat.parent.name))
    return found


class _UnclosedBuses(logging.Handler):
    """python-can warns from ``BusABC.__del__`` when a bus was dropped without shutdown()."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.seen: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if "not properly shut down" in record.getMessage():
            self.seen.append(record.getMessage())


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fail a test that leaves a CAN bus, a thread or a child process behind."""
    threads = {t.ident for t in threading.enumerate()}
    children = _children()
    unclosed = _UnclosedBuses()
    logger = logging.getLogger("can")
    logger.addHandler(unclosed)
    try:
        yield
        gc.collect()
    finally:
        logger.removeHandler(unclosed)
    assert not unclosed.seen, f"buses not shut down: {unclosed.seen}"
    open_channels = dict(can.interfaces.virtual.channels)
    assert not open_channels, f"virtual CAN channels left open: {sorted(open_channels)}"
    embedded = embedded_channels()
    assert not embedded, f"embedded CAN channels left open: {embedded!r}"
    extra_threads = [t for t in threading.enumerate() if t.ident not in threads and t.is_alive()]
    assert not extra_threads, f"threads left running: {extra_threads}"
    extra_children = _children() - children
    assert not extra_children, f"child processes left running: {sorted(extra_children)}"


# --- a recorded demo run (record and replay tests) ---------------------------------------------

RECORDED_SCENARIO = """\
name: recorded
duration: 4.0
seed: 31
faults:
  - {agent: 1, kind: step, onset: 2.0, size: 0.3}
  - {agent: 3, kind: step, onset: 3.2, size: -0.3}
"""


@dataclass(frozen=True)
class RecordedRun:
    """``hil-fdi demo`` of a 4 s scenario with two faults, and the files it used and made."""

    out_dir: Path
    log: Path
    scenario: Path
    design: Path
    thresholds: Path
    stdout: str


@pytest.fixture(scope="session")
def recorded(
    tmp_path_factory: pytest.TempPathFactory,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
) -> RecordedRun:
    """The demo run through the CLI, which logs the bus to ``bus.log`` by default."""
    import contextlib
    import io

    from gateway.cli import main
    from gateway.store.artifacts import save_designs, save_thresholds

    root = tmp_path_factory.mktemp("recorded")
    scenario = root / "scenario.yaml"
    scenario.write_text(RECORDED_SCENARIO)
    design = root / "design.json"
    save_designs(design, designs, system)
    threshold_file = root / "thresholds.json"
    save_thresholds(threshold_file, thresholds)
    out_dir = root / "demo"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(
            [
                "demo",
                "--scenario",
                str(scenario),
                "--design",
                str(design),
                "--thresholds",
                str(threshold_file),
                "--out-dir",
                str(out_dir),
            ]
        )
    assert code == 0, stdout.getvalue()
    return RecordedRun(
        out_dir, out_dir / "bus.log", scenario, design, threshold_file, stdout.getvalue()
    )
