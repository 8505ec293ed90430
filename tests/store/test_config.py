"""Model validation and configuration loading: errors name the field, expected and seen."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel
from gateway.model.system import SystemConfig
from gateway.store.config import (
    load_system,
    preset_path,
    replicated_system,
    system_from_mapping,
)


def _preset() -> dict[str, Any]:
    data = yaml.safe_load(preset_path().read_text())
    assert isinstance(data, dict)
    return data


def test_preset_matches_the_paper(system: SystemConfig) -> None:
    m1, m2, m3 = (system.models[j] for j in (1, 2, 3))
    assert (m1.n_states, m2.n_states, m3.n_states) == (3, 4, 5)
    assert (m1.kind, m2.kind, m3.kind) == ("EMA", "EHSA", "EHA")
    assert m1.A[1, 2] == -1.3204e10 and m3.A[4, 3] == -3.2e15
    np.testing.assert_array_equal(m3.B_u.ravel(), [297.6245, 6.630, 0, 0, 0])
    for m in (m1, m2, m3):
        np.testing.assert_array_equal(m.B_f, m.B_u)  # the paper: B_f = B_u
        assert not m.A.flags.writeable
    # DC gains quoted in docs/numerics.md, Scaling.
    assert m1.dc_gain("u") == pytest.approx(7.9e-8, rel=0.01)
    assert m2.dc_gain("u") == pytest.approx(4.4e-3, rel=0.01)
    assert m3.dc_gain("u") == pytest.approx(7.8e-9, rel=0.01)


def test_wrong_shape_names_agent_field_expected_and_seen() -> None:
    data = _preset()
    data["agents"][1]["B_u"] = [0.0, 0.0, 3.04]
    with pytest.raises(ConfigError, match=r"agents\.2\.B_u: expected shape 4x1, got 3x1"):
        system_from_mapping(data)


def test_unstable_model_is_refused() -> None:
    data = _preset()
    data["agents"][0]["A"][0][0] = 500.0
    with pytest.raises(ConfigError, match=r"agents\.1\.A: expected a stable matrix"):
        system_from_mapping(data)


def test_unknown_kind_is_refused() -> None:
    data = _preset()
    data["agents"][2]["kind"] = "PMSM"
    with pytest.raises(
        ConfigError, match=r"agents\.3\.kind: expected one of EMA, EHSA, EHA, got 'PMSM'"
    ):
        system_from_mapping(data)


def test_missing_field_and_unknown_field() -> None:
    data = _preset()
    del data["agents"][0]["C"]
    with pytest.raises(ConfigError, match=r"agents\.1: missing required field 'C'"):
        system_from_mapping(data)
    data = _preset()
    data["agents"][0]["colour"] = "red"
    with pytest.raises(ConfigError, match=r"agents\.1: unknown fields \['colour'\]"):
        system_from_mapping(data)


def test_topology_from_yaml_and_bad_neighbours() -> None:
    data = _preset()
    data["topology"] = {1: [2], 2: [3], 3: [1]}
    system = system_from_mapping(data)
    assert system.topology.monitored(2) == (2, 3)
    data["topology"] = {1: "all", 2: [3], 3: [1]}
    with pytest.raises(ConfigError, match=r"topology\.1: expected a list of agent ids, got 'all'"):
        system_from_mapping(data)


def test_model_hash_changes_with_the_model_and_topology() -> None:
    base = system_from_mapping(_preset()).model_hash
    data = _preset()
    data["agents"][0]["A"][0][0] = -130.0
    assert system_from_mapping(data).model_hash != base
    data = _preset()
    data["topology"] = {1: [2], 2: [1], 3: [1]}
    assert system_from_mapping(data).model_hash != base


def test_agent_from_physical_parameters_in_yaml() -> None:
    from gateway.model.actuators import paper_parameters_ema

    data = _preset()
    entry = data["agents"][0]
    for key in ("A", "B_u", "B_d", "C"):
        del entry[key]
    params = paper_parameters_ema()
    entry["parameters"] = {name: getattr(params, name) for name in params.__slots__}
    system = system_from_mapping(data)
    np.testing.assert_allclose(
        system.models[1].A,
        [[-130.7506, -38.9831, 0], [563.3803, -3.5211, -1.3204e10], [0, 0.0009, 0]],
        rtol=1e-9,
    )


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_system(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_system(bad)


def test_agent_model_rejects_non_finite_values() -> None:
    with pytest.raises(ConfigError, match=r"agents\.1\.A: expected finite numbers"):
        AgentModel(1, "EMA", [[float("nan")]], [1.0], [1.0], [1.0], [[1.0]], 1e-3, 1.0)


def test_replicated_system_repeats_six_yaml_with_distinct_agents() -> None:
    six = load_system(preset_path("six.yaml"))
    sweep = replicated_system(14, "complete")
    assert sweep.agent_ids == tuple(range(1, 15))
    assert sweep.topology.neighbours[3] == tuple(j for j in range(1, 15) if j != 3)
    # The first six are six.yaml's agents; agents 7 and 13 are agent 1 with R_EM x1.01, x1.02.
    np.testing.assert_array_equal(sweep.models[2].A, six.models[2].A)
    first, again, third = sweep.models[1], sweep.models[7], sweep.models[13]
    assert first.kind == again.kind == third.kind == "EMA"
    assert len({m.A.tobytes() for m in (first, again, third)}) == 3
    assert len({m.A.tobytes() for m in sweep.models.values()}) == 14
    ring = replicated_system(5, "ring")
    assert ring.topology.neighbours[1] == (2, 5)
    assert ring.topology.neighbours[5] == (1, 4)
    assert replicated_system(2, "ring").topology.neighbours[1] == (2,)
    with pytest.raises(ConfigError, match="topology: expected one of complete, ring"):
        replicated_system(4, "star")
    with pytest.raises(ConfigError, match="agents: expected an integer of at least 2"):
        replicated_system(1)
