"""Topology of the multi-agent system and the virtual model of equation (2).

Agent ``i`` sees its neighbours ``N_i`` and measures ``z_ij = y_i - y_j``; its information is
``z_i = [y_i; z_ii1; ...; z_ii|Ni|]``. The virtual model stacks the agents of ``{i} ∪ N_i``
block-diagonally, and ``z_i = C̃_i x_Ni`` with ``C̃_i = Z_i blkdiag(C_i, C_i1, ...)``, where
``Z_i`` is the (invertible) map from the stacked positions ``y_Ni`` to ``z_i``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel, FloatArray


@dataclass(frozen=True, slots=True)
class Topology:
    """Neighbour sets ``N_i`` for every agent, any N and any graph.

    ``neighbours[i]`` is the ordered tuple of the agents that agent ``i`` sees; the order is
    the order of the components of ``z_i`` after ``y_i``.
    """

    agent_ids: tuple[int, ...]
    neighbours: Mapping[int, tuple[int, ...]]

    def __post_init__(self) -> None:
        ids = self.agent_ids
        if len(set(ids)) != len(ids):
            raise ConfigError(f"agents: expected unique agent ids, got {list(ids)}")
        if set(self.neighbours) != set(ids):
            raise ConfigError(
                f"topology: expected an entry for every agent {sorted(ids)},"
                f" got entries for {sorted(self.neighbours)}"
            )
        frozen: dict[int, tuple[int, ...]] = {}
        for i in ids:
            seen = self.neighbours[i]
            if not isinstance(seen, tuple) or not all(
                isinstance(j, int) and not isinstance(j, bool) for j in seen
            ):
                raise ConfigError(f"topology.{i}: expected a list of agent ids, got {seen!r}")
            unknown = [j for j in seen if j not in ids]
            if unknown:
                raise ConfigError(
                    f"topology.{i}: expected neighbours among agents {sorted(ids)}, got {unknown}"
                )
            if i in seen:
                raise ConfigError(f"topology.{i}: an agent cannot list itself as a neighbour")
            if len(set(seen)) != len(seen):
                raise ConfigError(f"topology.{i}: expected distinct neighbours, got {list(seen)}")
            frozen[i] = seen
        object.__setattr__(self, "neighbours", dict(frozen))

    @classmethod
    def complete(cls, agent_ids: Sequence[int]) -> Topology:
        """Every agent sees every other one (the paper's three ailerons)."""
        ids = tuple(agent_ids)
        return cls(ids, {i: tuple(j for j in ids if j != i) for i in ids})

    def monitored(self, agent_id: int) -> tuple[int, ...]:
        """``(i, i1, ..., i|Ni|)``: the agents whose faults agent ``i`` detects and isolates."""
        return (agent_id, *self.neighbours[agent_id])

    def as_dict(self) -> dict[str, list[int]]:
        return {str(i): list(self.neighbours[i]) for i in self.agent_ids}


def relative_output_map(n_monitored: int) -> FloatArray:
    """``Z_i``: ``z_i = Z_i y_Ni`` with ``z_i = [y_i; y_i - y_j, ...]`` (eq. 2).

    Its inverse is ``y_i = z_i[0]`` and ``y_j = z_i[0] - z_i[k]``.
    """
    z_map = np.zeros((n_monitored, n_monitored))
    z_map[:, 0] = 1.0
    z_map[1:, 1:] = -np.eye(n_monitored - 1)
    z_map.setflags(write=False)
    return z_map


@dataclass(frozen=True, slots=True)
class VirtualModel:
    """Virtual model (2) of agent ``i``: the agents of ``{i} ∪ N_i`` stacked block-diagonally.

    Attributes follow the paper: ``A`` is ``Ã_i``, ``B_u``/``B_d``/``B_f`` are ``B̃_ui``,
    ``B̃_di``, ``B̃_fi`` and ``C`` is ``C̃_i`` (so ``z_i = C x_Ni``). ``Z`` maps the stacked
    positions to ``z_i``; ``state_slices[k]`` are the states of ``members[k]``.
    """

    agent_id: int
    members: tuple[int, ...]
    A: FloatArray
    B_u: FloatArray
    B_d: FloatArray
    B_f: FloatArray
    C_y: FloatArray
    Z: FloatArray
    state_slices: tuple[tuple[int, int], ...]

    @property
    def C(self) -> FloatArray:
        c = self.Z @ self.C_y
        c.setflags(write=False)
        return c

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def z_from_positions(self, y_stacked: FloatArray) -> FloatArray:
        """``z_i`` from positions stacked in ``members`` order (last axis)."""
        return np.asarray(y_stacked @ self.Z.T, dtype=np.float64)

    def positions_from_z(self, z: FloatArray) -> FloatArray:
        """Inverse of :meth:`z_from_positions`."""
        return np.asarray(np.linalg.solve(self.Z, np.asarray(z).T).T, dtype=np.float64)


def virtual_model(
    agent_id: int, models: Mapping[int, AgentModel], topology: Topology
) -> VirtualModel:
    """Build the virtual model (2) of ``agent_id``."""
    if agent_id not in topology.neighbours:
        raise ConfigError(f"agent: expected one of {sorted(topology.agent_ids)}, got {agent_id!r}")
    members = topology.monitored(agent_id)
    missing = [j for j in members if j not in models]
    if missing:
        raise ConfigError(f"agents: topology names agents {missing} that have no model")
    blocks = [models[j] for j in members]
    slices: list[tuple[int, int]] = []
    start = 0
    for m in blocks:
        slices.append((start, start + m.n_states))
        start += m.n_states

    def frozen(a: FloatArray) -> FloatArray:
        a = np.array(a, dtype=np.float64)
        a.setflags(write=False)
        return a

    return VirtualModel(
        agent_id=agent_id,
        members=members,
        A=frozen(sla.block_diag(*[m.A for m in blocks])),
        B_u=frozen(sla.block_diag(*[m.B_u for m in blocks])),
        B_d=frozen(sla.block_diag(*[m.B_d for m in blocks])),
        B_f=frozen(sla.block_diag(*[m.B_f for m in blocks])),
        C_y=frozen(sla.block_diag(*[m.C for m in blocks])),
        Z=relative_output_map(len(members)),
        state_slices=tuple(slices),
    )
