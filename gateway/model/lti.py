"""Exact discretisation and state scaling of the agents' models.

The matrices span 1e-5 .. 3.2e15; every computation here first applies a diagonal similarity
(``scipy.linalg.matrix_balance``, powers of two, no permutation) and undoes it at the end, so
the matrix exponential and the eigenvalues are computed on entries of moderate size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel, FloatArray


def balancing_scale(A: FloatArray, B: FloatArray, C: FloatArray) -> FloatArray:
    """Diagonal state scaling ``s`` (powers of two) that balances ``[[A, |B|1], [C, 0]]``.

    With ``T = diag(s)``, the scaled system ``(T⁻¹ A T, T⁻¹ B, C T)`` has rows and columns of
    comparable norm. The extra row and column make the scaling account for where the inputs
    enter and what is measured, not only for ``A``.
    """
    n = A.shape[0]
    square = np.zeros((n + 1, n + 1))
    square[:n, :n] = A
    square[:n, n] = np.abs(B).sum(axis=1)
    square[n, :n] = np.abs(C).sum(axis=0)
    _, (scale, _) = sla.matrix_balance(square, permute=False, separate=True)
    s = np.asarray(scale[:n] / scale[n], dtype=np.float64)
    return s


def _frozen(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True)
class DiscreteAgent:
    """Exact zero-order-hold discretisation of one agent at period ``dt``.

    ``x[k+1] = A x[k] + B_u u[k] + B_d d[k] + B_f f[k]``, ``y[k] = C x[k]``; inputs are held
    over each period (the ECU applies the command of cycle k until the next one).
    """

    agent_id: int
    dt: float
    A: FloatArray
    B_u: FloatArray
    B_d: FloatArray
    B_f: FloatArray
    C: FloatArray


_DISCRETIZED: dict[tuple[object, ...], DiscreteAgent] = {}
"""The discretisations made in this process, by the model's matrices and the period."""

_DISCRETIZED_MAX = 256


def discretize(model: AgentModel, dt: float) -> DiscreteAgent:
    """ZOH discretisation via the matrix exponential of the balanced augmented matrix.

    Computed once per model (its matrices, compared by value) and period in a process: every
    offline simulation discretises the same plants (the exponential of the paper's matrices is
    ~6 ms each, a tenth of a 60 s run). The result is frozen, so sharing it is safe.
    """
    if not dt > 0.0:
        raise ConfigError(f"frame_period: expected a positive period in seconds, got {dt!r}")
    matrices = (model.A, model.B_u, model.B_d, model.B_f, model.C)
    key = (model.agent_id, float(dt), *((m.dtype.str, m.shape, m.tobytes()) for m in matrices))
    known = _DISCRETIZED.get(key)
    if known is None:
        if len(_DISCRETIZED) >= _DISCRETIZED_MAX:
            _DISCRETIZED.clear()
        known = _DISCRETIZED[key] = _discretize(model, dt)
    return known


def _discretize(model: AgentModel, dt: float) -> DiscreteAgent:
    b = np.hstack([model.B_u, model.B_d, model.B_f])
    s = balancing_scale(model.A, b, model.C)
    a_s = model.A * (1.0 / s)[:, None] * s[None, :]
    b_s = b / s[:, None]
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a_s * dt
    block[:n, n:] = b_s * dt
    phi = sla.expm(block)
    a_d = phi[:n, :n] * s[:, None] * (1.0 / s)[None, :]
    b_d = phi[:n, n:] * s[:, None]
    return DiscreteAgent(
        agent_id=model.agent_id,
        dt=dt,
        A=_frozen(a_d),
        B_u=_frozen(b_d[:, 0:1]),
        B_d=_frozen(b_d[:, 1:2]),
        B_f=_frozen(b_d[:, 2:3]),
        C=_frozen(model.C),
    )


def transfer_at(A: FloatArray, B: FloatArray, C: FloatArray, point: complex) -> complex:
    """``C (point I - A)⁻¹ B`` for a single-input single-output system."""
    n = A.shape[0]
    return complex((C @ np.linalg.solve(point * np.eye(n) - A, B)).item())
