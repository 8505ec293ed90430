"""The design artifact in memory: a residual filter for one gateway agent and its evidence.

Every filter, whatever method made it, is stored in one form, with the inputs the gateway has:

    x[k+1] = A x[k] + B_z z_i[k] + B_u u_Ni[k]        (discrete; continuous: x' = ...)
    r[k]   = C x[k] + D_z z_i[k]

``r`` has one component per monitored agent, in ``members`` order (isolation: component ``j``
tracks the fault of agent ``members[j]``). The reference that ``r`` should follow is
``K M(z) f_Ni`` with ``K = diag(k)`` and ``M = diag((1 - a_j) / (z - a_j))`` (discrete method)
or ``M = I`` (the paper's static ``T_0 = K``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gateway.model.agents import FloatArray

Method = Literal["discrete", "paper"]


def frozen(a: object) -> FloatArray:
    """A read-only float copy of ``a``."""
    array = np.array(a, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class Norms:
    """H∞ norms of the three channels of equation (14) (and their joint bound).

    ``fault`` is ``||T_rf - K M||∞`` (γ1), ``disturbance`` is ``||T_rd||∞`` (γ2; for the
    discrete method the disturbance input is ``[d / d_max; n / σ_n]``, sensor quantisation
    included), ``command`` is ``||T_ru||∞`` (γ3), ``joint`` is ``||[T_rf - K M, T_rd]||∞``.
    """

    fault: float
    disturbance: float
    command: float
    joint: float

    def objective(self, lambdas: tuple[float, float, float]) -> float:
        """``λ1 γ1 + λ2 γ2 + λ3 γ3`` (the paper's cost, equation (14))."""
        return lambdas[0] * self.fault + lambdas[1] * self.disturbance + lambdas[2] * self.command

    def as_dict(self) -> dict[str, float]:
        return {
            "fault": self.fault,
            "disturbance": self.disturbance,
            "command": self.command,
            "joint": self.joint,
        }


@dataclass(frozen=True, slots=True)
class FilterBlock:
    """States ``[start, stop)`` of the filter that produce residual component ``output``.

    Blocks let the runtime hold one monitored agent's part of the filter while its frames are
    missing, instead of feeding it invented values.
    """

    agent_id: int
    start: int
    stop: int
    output: int


@dataclass(frozen=True, slots=True)
class Verification:
    """Independent evidence about a design, computed from its final matrices only."""

    norms: Norms
    spectral_radius: float  # closed loop: max |eig| (discrete) or max Re(eig) (continuous)
    stability_margin: float  # of the filter itself: 1 - max |eig| or -max Re(eig)
    trivial_objective: float  # λ1 ||K M||∞: the cost of the trivial filter r = 0
    objective: float
    margin_over_trivial: float  # 1 - objective / trivial_objective (> 0: beats r = 0)
    accepted: bool
    reasons: tuple[str, ...]

    @classmethod
    def pending(cls) -> Verification:
        """Placeholder of a design that has not been verified yet (never accepted)."""
        nan = float("nan")
        return cls(Norms(nan, nan, nan, nan), nan, nan, nan, nan, nan, False, ("not verified",))


@dataclass(frozen=True, slots=True)
class FilterDesign:
    """A residual filter for gateway ``agent_id`` with certified and verified norms."""

    method: Method
    agent_id: int
    members: tuple[int, ...]
    dt: float | None
    A: FloatArray
    B_z: FloatArray
    B_u: FloatArray
    C: FloatArray
    D_z: FloatArray
    A_coast: FloatArray  # dynamics of a block while its measurements are missing
    k: FloatArray
    reference_poles: FloatArray  # a_j of M_j(z); empty for the paper's static reference
    blocks: tuple[FilterBlock, ...]
    certified: Norms
    verification: Verification
    solver: str
    status: str
    solve_time: float
    model_hash: str
    parameters: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def accepted(self) -> bool:
        return self.verification.accepted
