"""Topology, virtual model (2) and z_i for default and non-default graphs."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel
from gateway.model.system import SystemConfig
from gateway.model.topology import Topology, relative_output_map, virtual_model


def test_default_topology_every_agent_sees_the_others(system: SystemConfig) -> None:
    assert system.topology.neighbours == {1: (2, 3), 2: (1, 3), 3: (1, 2)}


def test_virtual_model_dimensions_default(system: SystemConfig) -> None:
    vm = virtual_model(1, system.models, system.topology)
    assert vm.members == (1, 2, 3)
    assert vm.A.shape == (12, 12)  # 3 + 4 + 5 states (EMA, EHSA, EHA)
    assert vm.B_f.shape == (12, 3)
    assert vm.C.shape == (3, 12)
    assert vm.state_slices == ((0, 3), (3, 7), (7, 12))
    # Block-diagonal: agent 2's block is exactly its own A.
    np.testing.assert_array_equal(vm.A[3:7, 3:7], system.models[2].A)
    assert not np.any(vm.A[0:3, 3:])


def _four_agent_line(system: SystemConfig) -> tuple[dict[int, AgentModel], Topology]:
    # A line 1 - 2 - 3 - 4 where agent 4 is a second EMA; each sees its direct neighbours,
    # agent 4 also sees agent 1 (non-symmetric graph).
    m1 = system.models[1]
    models = dict(system.models)
    models[4] = AgentModel(
        4, "EMA", m1.A, m1.B_u, m1.B_d, m1.B_f, m1.C, m1.position_resolution, m1.disturbance_bound
    )
    topology = Topology((1, 2, 3, 4), {1: (2,), 2: (1, 3), 3: (2, 4), 4: (3, 1)})
    return models, topology


def test_virtual_model_and_z_for_non_default_topology(system: SystemConfig) -> None:
    models, topology = _four_agent_line(system)
    vm = virtual_model(3, models, topology)
    assert vm.members == (3, 2, 4)
    assert vm.A.shape == (5 + 4 + 3, 5 + 4 + 3)
    assert vm.C.shape == (3, 12)
    rng = np.random.default_rng(7)
    x = rng.standard_normal(vm.n_states)
    y3 = float((models[3].C @ x[0:5])[0])
    y2 = float((models[2].C @ x[5:9])[0])
    y4 = float((models[4].C @ x[9:12])[0])
    # z_3 = [y_3; y_3 - y_2; y_3 - y_4], written out by hand.
    np.testing.assert_allclose(vm.C @ x, [y3, y3 - y2, y3 - y4], rtol=1e-12)
    z = vm.z_from_positions(np.array([y3, y2, y4]))
    np.testing.assert_allclose(vm.positions_from_z(z), [y3, y2, y4], rtol=1e-12)
    vm1 = virtual_model(1, models, topology)
    assert vm1.members == (1, 2) and vm1.C.shape == (2, 7)


def test_relative_output_map_is_invertible() -> None:
    z = relative_output_map(4)
    np.testing.assert_array_equal(z @ np.array([5.0, 1.0, 2.0, 3.0]), [5.0, 4.0, 3.0, 2.0])
    assert abs(np.linalg.det(z)) == 1.0


@pytest.mark.parametrize(
    ("neighbours", "message"),
    [
        ({1: (2,), 2: (1,)}, "expected an entry for every agent"),
        ({1: (2, 3), 2: (1,), 3: (9,)}, "topology.3: expected neighbours among agents"),
        ({1: (1,), 2: (1,), 3: (1,)}, "cannot list itself"),
        ({1: (2, 2), 2: (1,), 3: (1,)}, "distinct"),
        ({1: "all", 2: (1,), 3: (1,)}, "topology.1: expected a list of agent ids, got 'all'"),
    ],
)
def test_bad_topology_is_refused(neighbours: dict[int, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        Topology((1, 2, 3), neighbours)  # type: ignore[arg-type]
