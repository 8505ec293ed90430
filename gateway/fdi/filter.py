"""Running a residual filter, one frame at a time, for one run or a batch of runs."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.model.agents import FloatArray
from gateway.synthesis.design import FilterDesign


class ResidualFilter:
    """``r[k] = C x[k] + D_z z[k]``, ``x[k+1] = A x[k] + B_z z[k] + B_u u[k]``.

    ``z`` and ``u`` have shape ``(runs, m)``. Only discrete designs run here: a continuous one
    (the paper's Theorem 1 as printed) must first be designed or discretised at the frame
    period.

    A block whose measurements are missing is not fed invented values: its observer predicts
    from the commands alone (``A_coast``), its post-filter holds, and its residual is NaN.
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
        self._blocks = [(b.output, slice(b.start, b.stop)) for b in design.blocks]
        self._coast = [np.ascontiguousarray(design.A_coast[s, s].T) for _, s in self._blocks]
        # z column q feeds only block q (and column 0 every block): a missing source can be
        # zero-filled without touching the blocks that do not use it.
        for q, s in self._blocks:
            used = np.nonzero(np.any(design.B_z[s] != 0, axis=0) | (design.D_z[q] != 0))[0]
            if not set(used.tolist()) <= {0, q}:
                raise ConfigError(
                    f"design for agent {design.agent_id}: block {q} reads z columns"
                    f" {used.tolist()}, expected only 0 and {q}"
                )

    def reset(self) -> None:
        self.x[:] = 0.0

    def step(
        self, z: FloatArray, u: FloatArray, available: NDArray[np.bool_] | None = None
    ) -> FloatArray:
        """Residual of this cycle, then advance the state.

        ``available[q]`` (one run) says whether block ``q``'s measurements are present; a
        missing block's entries of ``z`` may hold anything (they are not read).
        """
        if available is None or bool(np.all(available)):
            r = self.x @ self._c_t + z @ self._dz_t
            self.x = self.x @ self._a_t + z @ self._bz_t + u @ self._bu_t
            return np.asarray(r, dtype=np.float64)
        z = np.where(available[None, :], z, 0.0)
        r = self.x @ self._c_t + z @ self._dz_t
        x_next = self.x @ self._a_t + z @ self._bz_t + u @ self._bu_t
        command = u @ self._bu_t
        for (q, s), coast in zip(self._blocks, self._coast, strict=True):
            if not available[q]:
                x_next[:, s] = self.x[:, s] @ coast + command[:, s]
                r[:, q] = np.nan
        self.x = x_next
        return np.asarray(r, dtype=np.float64)
