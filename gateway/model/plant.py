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


class SinglePlant:
    """One run of :class:`ActuatorPlant` in Python floats: what an ECU steps once per cycle.

    For a model of a few states numpy's cost per call is the whole cost (an array step is
    ~21 µs, ~2.5 µs for each of its eight operations; here a step is a few µs), and the ECU
    simulator runs at ``SCHED_FIFO`` on the gateways' cores. The sums are written in the order
    the compiled offline simulation uses (``gateway/sim/kernel.py``: ``y = sum_j c_j x_j`` from
    0; ``x_i = (A x)_i + b_u,i u + b_d,i d + b_f,i f`` over the nonzero entries of ``A``'s row);
    against the array plant they agree to rounding (``tests/model/test_single_plant.py``).
    """

    def __init__(self, model: AgentModel, dt: float) -> None:
        d = discretize(model, dt)
        self.c = tuple(float(v) for v in d.C[0])
        self.rows = tuple(
            tuple((j, float(a)) for j, a in enumerate(row) if a != 0.0) for row in d.A
        )
        self.b = tuple(
            (float(bu), float(bd), float(bf))
            for bu, bd, bf in zip(d.B_u[:, 0], d.B_d[:, 0], d.B_f[:, 0], strict=True)
        )
        self.x = [0.0] * model.n_states

    def step(self, u: float, d: float, f: float, jam: bool = False) -> float:
        """Sample ``y[k]``, then advance one period (a jammed actuator holds its state)."""
        x = self.x
        y = 0.0
        for c, v in zip(self.c, x, strict=True):
            y += c * v
        if not jam:
            nxt = []
            for row, (bu, bd, bf) in zip(self.rows, self.b, strict=True):
                s = 0.0
                for j, a in row:
                    s += a * x[j]
                nxt.append(s + u * bu + d * bd + f * bf)
            self.x = nxt
        return y
