"""An actuator's exact discrete model, stepped one frame at a time (any number of runs)."""

from __future__ import annotations

import numpy as np

from gateway.lti import DiscreteAgent, discretize
from gateway.models import AgentModel, FloatArray

POSITION_BITS = 32


class ActuatorPlant:
    """``x[k+1] = A x[k] + B_u u[k] + B_d d[k] + B_f f[k]``; position quantised to its LSB.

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

    def step(self, u: FloatArray, d: FloatArray, f: FloatArray) -> FloatArray:
        """Sample the true position ``y[k]``, then advance one period with inputs ``(runs,)``."""
        y = np.asarray(self.x @ self.discrete.C[0], dtype=np.float64)
        inputs = np.stack([u, d, f], axis=-1)
        self.x = self.x @ self._a_t + inputs @ self._b
        return y

    def quantise(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Position as the bus carries it, and a mask of saturated samples."""
        saturated = np.abs(y) > self.full_scale
        counts = np.round(np.clip(y, -self.full_scale, self.full_scale) / self.resolution)
        return counts * self.resolution, saturated
