"""Thresholds (41) and the artifacts that bind designs and thresholds to a configuration."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.model.system import SystemConfig
from gateway.sim.calibration import calibrate
from gateway.sim.scenario import Signals
from gateway.sim.simulate import SimulationResult
from gateway.store.artifacts import load_designs, load_thresholds, save_designs, save_thresholds
from gateway.store.config import system_from_mapping
from gateway.synthesis.design import FilterDesign


def _result(residual: np.ndarray, faults: bool = False) -> SimulationResult:
    cycles, runs, _ = residual.shape
    t = np.arange(cycles) * 1e-3
    f = np.zeros((cycles, runs, 3))
    if faults:
        f[-1] = 1.0
    signals = Signals(
        t=t,
        agent_ids=(1, 2, 3),
        u=np.zeros_like(f),
        d=np.zeros_like(f),
        f=f,
        seeds=tuple(range(runs)),
    )
    return SimulationResult(signals, np.zeros_like(f), 0, {1: residual}, {1: (1, 2, 3)})


def test_calibration_is_sup_and_inf_after_warmup_with_margin(
    designs: dict[int, FilterDesign],
) -> None:
    r = np.zeros((2000, 2, 3))
    r[10, 0, 0] = 99.0  # inside the warm-up: ignored
    r[500, 0, 0] = 0.04
    r[700, 1, 0] = -0.02
    r[900, 1, 1] = 0.01
    r[901, 0, 1] = -0.03
    r[:, :, 2] = 0.005  # constant offset: sup = inf = 0.005
    th = calibrate(
        _result(r),
        {1: designs[1]},
        warmup=0.1,
        margin=0.5,
        persistence=Persistence(3, 5),
        model_hash="h",
    ).gateways[1]
    np.testing.assert_allclose(th.observed_sup, [0.04, 0.01, 0.005])
    np.testing.assert_allclose(th.observed_inf, [-0.02, -0.03, 0.005])
    # Band widened by margin x max(|sup|, |inf|) on each side.
    np.testing.assert_allclose(th.upper, [0.04 + 0.02, 0.01 + 0.015, 0.005 + 0.0025])
    np.testing.assert_allclose(th.lower, [-0.02 - 0.02, -0.03 - 0.015, 0.005 - 0.0025])


def test_calibration_refuses_runs_with_faults(designs: dict[int, FilterDesign]) -> None:
    with pytest.raises(ConfigError, match="fault-free"):
        calibrate(
            _result(np.zeros((100, 1, 3)), faults=True),
            {1: designs[1]},
            warmup=0.0,
            margin=0.1,
            persistence=Persistence(),
            model_hash="h",
        )


def test_design_artifact_round_trip_and_refusals(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    path = tmp_path / "design.json"
    save_designs(path, designs, system)
    loaded = load_designs(path, system)
    for i, d in designs.items():
        np.testing.assert_array_equal(loaded[i].A, d.A)
        np.testing.assert_array_equal(loaded[i].D_z, d.D_z)
        assert loaded[i].certified == d.certified
    # Another model: refused with a message that says what to do.
    import yaml

    from gateway.store.config import preset_path

    data = yaml.safe_load(preset_path().read_text())
    data["agents"][0]["disturbance_bound"] = 0.07
    other = system_from_mapping(data)
    with pytest.raises(ConfigError, match="run 'hil-fdi design' again"):
        load_designs(path, other)
    # An edited matrix no longer matches its fingerprint.
    payload = json.loads(path.read_text())
    payload["gateways"][0]["matrices"]["A"][0][0] += 1e-3
    path.write_text(json.dumps(payload))
    with pytest.raises(ConfigError, match="fingerprint"):
        load_designs(path, system)


def test_rejected_design_cannot_be_deployed(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    bad = {
        i: replace(d, verification=replace(d.verification, accepted=False, reasons=("test",)))
        for i, d in designs.items()
    }
    path = tmp_path / "design.json"
    save_designs(path, bad, system)
    with pytest.raises(ConfigError, match="cannot be deployed"):
        load_designs(path, system)


def test_thresholds_are_bound_to_their_design(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    r = np.random.default_rng(0).normal(0, 0.01, (1000, 2, 3))
    result = _result(r)
    th = calibrate(
        result,
        {1: designs[1]},
        warmup=0.0,
        margin=0.25,
        persistence=Persistence(3, 5),
        model_hash=system.model_hash,
    )
    path = tmp_path / "th.json"
    save_thresholds(path, th)
    loaded = load_thresholds(path, system, {1: designs[1]})
    np.testing.assert_array_equal(loaded.gateways[1].upper, th.gateways[1].upper)
    assert loaded.persistence == Persistence(3, 5)
    with pytest.raises(ConfigError, match="another design"):
        load_thresholds(path, system, {1: designs[2]})
