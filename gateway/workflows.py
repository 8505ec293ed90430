"""The use cases of ``hil-fdi``, shared by the command line and the tests.

Each function does one thing a user asks for (design the filters when there are none,
calibrate the thresholds, simulate runs, build the rig's frame codec) on values and files, and
prints nothing: it tells its caller what it is doing through a :class:`Reporter`. The command
line (:mod:`gateway.cli`) parses the arguments, passes a reporter that writes to stderr and
prints the tables; the tests call these functions with the silent default.

This layer may use every layer below the CLI; none of them imports it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from gateway.bus.codec import FrameCodec
from gateway.bus.generate import system_codec
from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import CusumSettings
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import PaperParameters, SystemConfig
from gateway.runtime.rig import scenario_signals
from gateway.sim.calibration import calibrate
from gateway.sim.scenario import Scenario, Signals, generate
from gateway.sim.simulate import SimulationResult, simulate
from gateway.store.artifacts import load_designs, load_thresholds, make_design, save_thresholds
from gateway.store.config import load_scenario, preset_path
from gateway.synthesis.design import FilterDesign

if TYPE_CHECKING:
    from gateway.synthesis.methods import DesignOutcome

ARTIFACTS = Path("artifacts")
DEFAULT_DESIGN = ARTIFACTS / "design_discrete.json"
DEFAULT_THRESHOLDS = ARTIFACTS / "thresholds.json"
CALIBRATION_SEED_BASE = 1000
VALIDATION_SEED_BASE = 5000  # far from the calibration's seeds: validation runs are fresh
DEMO_SCENARIO = "scenario_demo.yaml"  # the HIL nodes' default scenario (a preset)


# --- telling the caller what is going on -------------------------------------------------------


class Progress(Protocol):
    """The progress display of one step (the CLI's is a live line on stderr)."""

    def update(self, done: int, total: int, note: str = "") -> None: ...

    def message(self, text: str) -> None: ...

    def close(self) -> None: ...


class _NoProgress:
    def __init__(self, label: str) -> None:
        pass

    def update(self, done: int, total: int, note: str = "") -> None:
        pass

    def message(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def _say_nothing(text: str) -> None:
    pass


@dataclass(frozen=True, slots=True)
class Reporter:
    """How a use case tells the user what it does.

    ``progress(label)`` opens the progress display of one labelled step; ``note(text)`` says
    what is done and why (e.g. that a missing design is being made). The default reports
    nothing.
    """

    progress: Callable[[str], Progress] = _NoProgress
    note: Callable[[str], None] = _say_nothing


SILENT = Reporter()


# --- design ------------------------------------------------------------------------------------


def run_design(
    system: SystemConfig,
    method: str,
    params: PaperParameters | None,
    reporter: Reporter = SILENT,
) -> list[DesignOutcome]:
    """Design (and verify) every gateway's filter by ``method``, ``discrete`` or ``paper``."""
    from gateway.synthesis.methods import synthesis  # noqa: PLC0415 (cvxpy: slow import)

    progress = reporter.progress(f"design ({method})")
    try:
        return synthesis("paper" if method == "paper" else "discrete", params).design(
            system, progress.message
        )
    finally:
        progress.close()


def ensure_design(
    system: SystemConfig, path: Path, reporter: Reporter = SILENT
) -> dict[int, FilterDesign]:
    """Load the deployed design, making it first when the file does not exist yet.

    Raises
    ------
    SynthesisError
        If the design had to be made and failed its verification.
    ConfigError
        If the file is not a deployable design for ``system``.
    """
    if not path.exists():
        reporter.note(f"no design at {path}: designing now (hil-fdi design)")
        progress = reporter.progress("design (discrete)")
        try:
            make_design(path, system, progress.message)
        finally:
            progress.close()
    return load_designs(path, system)


# --- simulation and calibration ----------------------------------------------------------------


def calibration_scenario(scenario: Scenario, duration: float) -> Scenario:
    """Fault-free runs with random admissible commands (the scenario's own are not used)."""
    return Scenario(
        name="calibration",
        duration=duration,
        admissible=scenario.admissible,
        description="fault-free Monte Carlo runs of admissible commands and disturbances",
    )


def run_simulation(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    scenario: Scenario,
    seeds: Sequence[int],
    label: str,
    *,
    with_faults: bool = True,
    reporter: Reporter = SILENT,
) -> SimulationResult:
    """Simulate one run of ``scenario`` per seed, every agent and gateway, offline."""
    signals = generate(
        scenario,
        system.agent_ids,
        system.frame_period,
        {j: m.disturbance_bound for j, m in system.models.items()},
        seeds,
        with_faults=with_faults,
    )
    progress = reporter.progress(label)
    return simulate(system, designs, signals, progress.update)


def parse_persistence(text: str) -> Persistence:
    """``K/N`` (e.g. ``3/5``): alarm when K of the last N cycles exceed."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError as exc:
        raise ConfigError(f"--persistence: expected K/N such as 3/5, got {text!r}") from exc
    return Persistence(k, n)


def calibrate_to(
    path: Path,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    scenario: Scenario,
    *,
    runs: int = 20,
    duration: float = 60.0,
    seed_base: int = CALIBRATION_SEED_BASE,
    warmup: float = 1.0,
    margin: float = 0.25,
    persistence: str = "3/5",
    cusum: CusumSettings | None = None,
    reporter: Reporter = SILENT,
) -> Thresholds:
    """Fault-free Monte Carlo runs, thresholds (41) and with ``cusum`` the sequential test,
    written to ``path`` (``hil-fdi calibrate``)."""
    seeds = list(range(seed_base, seed_base + runs))
    result = run_simulation(
        system,
        designs,
        calibration_scenario(scenario, duration),
        seeds,
        f"calibrate ({runs} runs x {duration:g} s)",
        reporter=reporter,
    )
    thresholds = calibrate(
        result,
        designs,
        warmup=warmup,
        margin=margin,
        persistence=parse_persistence(persistence),
        model_hash=system.model_hash,
        cusum=cusum,
    )
    save_thresholds(path, thresholds)
    return thresholds


def ensure_thresholds(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    path: Path,
    scenario: Scenario,
    reporter: Reporter = SILENT,
) -> Thresholds:
    """Load the thresholds of ``designs``, calibrating them first when the file does not exist."""
    if not path.exists():
        reporter.note(f"no thresholds at {path}: calibrating now (hil-fdi calibrate)")
        calibrate_to(path, system, designs, scenario, reporter=reporter)
    return load_thresholds(path, system, designs)


# --- the HIL rig -------------------------------------------------------------------------------


def hil_codec(system: SystemConfig, dbc: Path | None = None) -> FrameCodec:
    """The frame codec of the system's agents: from ``dbc`` (``--dbc``), or from the bus
    description generated from the system (:func:`gateway.bus.generate.system_codec`).
    Refuses, before any design work, a ``dbc`` that does not carry the system's agents (e.g.
    ``six.yaml`` with the paper's ``dbc/hil_fdi.dbc``)."""
    try:
        return system_codec(system, dbc)
    except ConfigError as exc:
        raise ConfigError(
            f"the HIL rig needs a frame layout for each of the"
            f" {len(system.agent_ids)} agents of this configuration: {exc}. Without --dbc the"
            " rig uses the bus description made from the configuration (hil-fdi dbc writes"
            " it)."
        ) from exc


def hil_scenario(system: SystemConfig, path: Path | None) -> tuple[Scenario, Signals]:
    """The scenario the HIL nodes run (default :data:`DEMO_SCENARIO`) and its signals."""
    scenario = load_scenario(path or preset_path(DEMO_SCENARIO))
    return scenario, scenario_signals(system, scenario)
