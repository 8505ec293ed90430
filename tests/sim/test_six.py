"""The six-actuator system (``six.yaml``): preset, topology, designs and diagnosis offline.

Designs and thresholds are made once for the module. To keep the suite fast the thresholds come
from 10 fault-free runs of 10 s (``hil-fdi calibrate`` uses 20 of 60 s) and the scenario is
``scenario_six.yaml`` with its onsets compressed to one second apart; the full-length numbers
are in the README.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.sim.calibration import calibrate
from gateway.sim.outcome import Outcome, alarm_series, evaluate, summary_ok
from gateway.sim.scenario import Scenario, generate
from gateway.sim.simulate import SimulationResult, simulate
from gateway.store.config import load_scenario, load_system, preset_path, read_yaml
from gateway.synthesis.design import FilterDesign
from gateway.synthesis.methods import DiscreteSynthesis
from gateway.workflows import calibration_scenario

SIX = preset_path("six.yaml")
AILERON = {1: 1, 2: 1, 3: 2, 4: 2, 5: 3, 6: 3}  # as the preset's comments say


@pytest.fixture(scope="module")
def six() -> SystemConfig:
    return load_system(SIX)


@pytest.fixture(scope="module")
def six_designs(six: SystemConfig) -> dict[int, FilterDesign]:
    outcomes = DiscreteSynthesis().design(six)
    assert all(o.design is not None for o in outcomes), [o.status for o in outcomes]
    return {o.agent_id: o.design for o in outcomes if o.design is not None}


def _run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    scenario: Scenario,
    seeds: list[int],
    *,
    with_faults: bool = True,
) -> SimulationResult:
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    signals = generate(
        scenario, system.agent_ids, system.frame_period, bounds, seeds, with_faults=with_faults
    )
    return simulate(system, designs, signals)


@pytest.fixture(scope="module")
def six_thresholds(six: SystemConfig, six_designs: dict[int, FilterDesign]) -> Thresholds:
    scenario = calibration_scenario(load_scenario(preset_path("scenario_six.yaml")), 10.0)
    return calibrate(
        _run(six, six_designs, scenario, list(range(1000, 1010))),
        six_designs,
        warmup=1.0,
        margin=0.25,
        persistence=Persistence(3, 5),
        model_hash=six.model_hash,
    )


def _compressed_scenario() -> Scenario:
    """``scenario_six.yaml`` with onsets 10, 15, ..., 35 s moved to 2, 3, ..., 7 s."""
    full = load_scenario(preset_path("scenario_six.yaml"))
    faults = tuple(dataclasses.replace(f, onset=2.0 + (f.onset - 10.0) / 5.0) for f in full.faults)
    return dataclasses.replace(full, duration=9.0, faults=faults)


@pytest.fixture(scope="module")
def scenario_run(
    six: SystemConfig, six_designs: dict[int, FilterDesign], six_thresholds: Thresholds
) -> tuple[Scenario, SimulationResult, list[Outcome]]:
    scenario = _compressed_scenario()
    result = _run(six, six_designs, scenario, [scenario.seed])
    return scenario, result, evaluate(result, six_thresholds)


# --- preset and topology ------------------------------------------------------------------------


def test_six_preset_loads_with_the_topology_its_yaml_states(six: SystemConfig) -> None:
    raw = read_yaml(SIX)
    assert six.agent_ids == (1, 2, 3, 4, 5, 6)
    assert [six.models[j].kind for j in six.agent_ids] == [
        "EMA",
        "EHSA",
        "EHSA",
        "EHA",
        "EHA",
        "EMA",
    ]
    assert dict(six.topology.neighbours) == {int(i): tuple(n) for i, n in raw["topology"].items()}
    for i, seen in six.topology.neighbours.items():
        # the partner on the same aileron and one actuator of another aileron: a ring
        assert len(seen) == 2
        assert sorted(AILERON[j] == AILERON[i] for j in seen) == [False, True]
    watchers = {j: [i for i in six.agent_ids if j in six.topology.monitored(i)] for j in AILERON}
    assert all(len(w) == 3 for w in watchers.values())  # not complete: 3 of 6 gateways


def test_twins_differ_by_the_stated_tolerance_only(six: SystemConfig) -> None:
    m = six.models
    # K_Q x 1.05 scales the valve flow term of the pressure equation, A[2, 3] (EHSA)
    a2, a3 = np.array(m[2].A), np.array(m[3].A)
    assert a3[2, 3] == pytest.approx(1.05 * a2[2, 3], rel=1e-12)
    a3[2, 3] = a2[2, 3]
    np.testing.assert_array_equal(a3, a2)
    # R x 1.05 scales the electrical pole -R/L, A[0, 0] (EMA and EHA)
    for nominal, twin in ((1, 6), (4, 5)):
        a, b = np.array(m[nominal].A), np.array(m[twin].A)
        assert b[0, 0] == pytest.approx(1.05 * a[0, 0], rel=1e-12)
        b[0, 0] = a[0, 0]
        np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(m[twin].B_u, m[nominal].B_u)


def test_nominal_agents_reproduce_the_paper_preset(six: SystemConfig) -> None:
    paper = load_system()  # the paper's printed matrices
    for nominal, printed in ((1, 1), (2, 2), (4, 3)):
        for name in ("A", "B_u", "B_d", "B_f", "C"):
            np.testing.assert_allclose(
                getattr(six.models[nominal], name),
                getattr(paper.models[printed], name),
                rtol=1e-9,
                atol=1e-12,
                err_msg=f"agent {nominal} {name}",
            )


def test_parameter_scale_errors_name_the_parameter() -> None:
    from gateway.store.config import system_from_mapping

    entry = {
        "id": 1,
        "kind": "EMA",
        "parameters": "paper",
        "parameter_scale": {"R": 1.05},
        "position_resolution": 2e-16,
        "disturbance_bound": 0.06,
        "reference_bandwidth_hz": 5.0,
    }
    with pytest.raises(ConfigError, match=r"agents\.1\.parameter_scale\.R: expected one of"):
        system_from_mapping({"frame_period": 0.001, "agents": [entry]})
    entry["parameters"] = "papr"
    with pytest.raises(
        ConfigError, match=r"agents\.1\.parameters: expected a mapping .* or 'paper'"
    ):
        system_from_mapping({"frame_period": 0.001, "agents": [entry]})
    entry["parameters"] = "paper"
    entry["parameter_scale"] = {"R_EM": -1.0}
    with pytest.raises(ConfigError, match=r"parameter_scale\.R_EM: expected a positive number"):
        system_from_mapping({"frame_period": 0.001, "agents": [entry]})


# --- designs ------------------------------------------------------------------------------------


def test_six_designs_verify_and_share_one_block_per_agent(
    six: SystemConfig, six_designs: dict[int, FilterDesign]
) -> None:
    assert sorted(six_designs) == list(six.agent_ids)
    block_gamma: dict[int, float] = {}
    for i, d in six_designs.items():
        assert d.members == six.topology.monitored(i)
        assert d.verification.accepted, d.verification.reasons
        assert d.verification.margin_over_trivial > 0.5  # far better than r = 0
        assert d.verification.norms.joint <= 1.01 * d.certified.joint
        for j in d.members:
            gamma = d.parameters[f"gamma.{j}"]
            assert block_gamma.setdefault(j, gamma) == gamma  # the same block in every gateway


# --- diagnosis ----------------------------------------------------------------------------------


def test_each_fault_is_detected_by_every_gateway_that_monitors_it(
    six: SystemConfig, scenario_run: tuple[Scenario, SimulationResult, list[Outcome]]
) -> None:
    scenario, _, rows = scenario_run
    onsets = scenario.fault_onsets()
    assert sorted(onsets) == list(six.agent_ids)  # one fault per agent
    for j in onsets:
        watchers = {i for i in six.agent_ids if j in six.topology.monitored(i)}
        hits = [r for r in rows if r.monitored == j]
        assert {r.agent for r in hits} == watchers
        for r in hits:
            assert r.isolated, r
            assert r.delay is not None and 0 <= r.delay < 0.5, r
    assert summary_ok(rows)


def test_no_component_of_a_fault_free_agent_ever_alarms(
    six_thresholds: Thresholds, scenario_run: tuple[Scenario, SimulationResult, list[Outcome]]
) -> None:
    """Isolation: an alarm on agent j's component only while agent j itself is faulty."""
    _, result, _ = scenario_run
    faulty = np.abs(result.signals.f[:, 0, :]) > 0
    for i, alarm in alarm_series(result, six_thresholds).items():
        for q, j in enumerate(result.members[i]):
            wrong = alarm[:, 0, q] & ~faulty[:, result.signals.column(j)]
            assert not wrong.any(), (
                f"gateway {i} blamed agent {j} at t = {result.signals.t[wrong][0]:.3f} s"
            )


def test_no_false_alarm_on_fresh_fault_free_seeds(
    six: SystemConfig, six_designs: dict[int, FilterDesign], six_thresholds: Thresholds
) -> None:
    scenario = calibration_scenario(_compressed_scenario(), 10.0)
    result = _run(six, six_designs, scenario, list(range(5000, 5005)))
    rows = evaluate(result, six_thresholds)
    assert sum(r.false_alarms for r in rows) == 0
