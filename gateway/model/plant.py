"""An actuator's exact discrete model, stepped one frame at a time (any number of runs)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gateway.model.agents import AgentModel, FloatArray
from gateway.model.lti import DiscreteAgent, discretize

POSITION_BITS = 32


class ActuatorPlant:
    """``x[k+1] = A x[k] + B_u u[k] + B_d d[k] + B_f f[k]``; position quantised to its LSB.

    A jammed actuator (lock-in-place fault) holds its state: ``x[k+1] = x[k]`` on the cycles
    where ``jam`` is true, so its position stays where it was at the onset.

    On the command of cycle ``k`` the ECU samples its position ``y[k] = C x[k]`` (that is what
    the position frame of cycle ``k`` carries), then applies the command for one period: the
    effect of ``u[k]`` shows in the frame of cycle ``k + 1``, as in a sampled actuator loop.
    """

    def __init__(self, model: AgentModel, dt: float, runs: int = 1) -> None:
        self.model = model
        self.discrete: DiscreteAgent = discretize(model, dt)
        self.x = np.zeros((runs, model.n_states))
        self.resolution = model.position_resolution
        self.full_scale = self.resolution * (2 ** (POSITION_BITS - 1) - 1)
        d = self.discrete
        # Row-vector form for batches: x (runs, n) -> x @ A.T.
        self._a_t = np.ascontiguousarray(d.A.T)
        self._b = np.ascontiguousarray(np.hstack([d.B_u, d.B_d, d.B_f]).T)
        self._c = np.ascontiguousarray(d.C[0])

    def step(
        self,
        u: FloatArray,
        d: FloatArray,
        f: FloatArray,
        jam: NDArray[np.bool_] | None = None,
    ) -> FloatArray:
        """Sample the true position ``y[k]``, then advance one period with inputs ``(runs,)``.

        Runs where ``jam`` is true keep their state (lock-in-place).
        """
        y = np.asarray(self.x @ self._c, dtype=np.float64)
        b_u, b_d, b_f = self._b
        # Three rank-one products, not a stacked (runs, 3) input: the ECU steps one run per
        # cycle, where building that array cost more than the products.
        x_next = self.x @ self._a_t
        x_next += np.multiply.outer(u, b_u)
        x_next += np.multiply.outer(d, b_d)
        x_next += np.multiply.outer(f, b_f)
        if jam is not None and np.asarray(jam).any():
            x_next = np.where(np.asarray(jam)[:, None], self.x, x_next)
        self.x = x_next
        return y

    def quantise(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Position as the bus carries it, and a mask of saturated samples."""
        saturated = np.abs(y) > self.full_scale
        counts = np.round(np.clip(y, -self.full_scale, self.full_scale) / self.resolution)
        return counts * self.resolution, saturated
