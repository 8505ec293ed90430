"""Running a residual filter, one frame at a time, for one run or a batch of runs."""

from __future__ import annotations

import numpy as np

from gateway.errors import ConfigError
from gateway.models import FloatArray
from gateway.synthesis.design import FilterDesign


class ResidualFilter:
    """``r[k] = C x[k] + D_z z[k]``, ``x[k+1] = A x[k] + B_z z[k] + B_u u[k]``.

    ``z`` and ``u`` have shape ``(runs, m)``. Only discrete designs run here: a continuous one
    (the paper's Theorem 1 as printed) must first be designed or discretised at the frame
    period.
    """

    def __init__(self, design: FilterDesign, runs: int = 1) -> None:
        if design.dt is None:
            raise ConfigError(
                f"design for agent {design.agent_id}: method '{design.method}' is continuous"
                " time; the gateway runs only designs made at the frame period (--method discrete)"
            )
        self.design = design
        self.x = np.zeros((runs, design.n_states))
        self._a_t = np.ascontiguousarray(design.A.T)
        self._bz_t = np.ascontiguousarray(design.B_z.T)
        self._bu_t = np.ascontiguousarray(design.B_u.T)
        self._c_t = np.ascontiguousarray(design.C.T)
        self._dz_t = np.ascontiguousarray(design.D_z.T)

    def step(self, z: FloatArray, u: FloatArray) -> FloatArray:
        """Residual of this cycle, then advance the state."""
        r = self.x @ self._c_t + z @ self._dz_t
        self.x = self.x @ self._a_t + z @ self._bz_t + u @ self._bu_t
        return np.asarray(r, dtype=np.float64)
