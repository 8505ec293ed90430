"""The offline simulation's recursion, compiled: every plant and filter over a block of cycles.

:func:`gateway.sim.simulate.simulate` packs the agents' exact discrete models (those of
:class:`gateway.model.plant.ActuatorPlant`) and the gateways' residual filters (those of
:class:`gateway.fdi.filter.ResidualFilter`) into arrays and calls :func:`run_cycles`: one
compiled loop over cycles and runs, where stepping those objects from Python cost 8 s for a
60 s run.

The arithmetic is that of the objects' steps, term by term in their order: a matrix-vector
product sums over the columns in index order, and the products are added as the steps add them
(``x A^T + u b_u + d b_d + f b_f``; ``(x A^T + z B_z^T) + u B_u^T``). Zero coefficients are
skipped: an exact zero term changes no finite sum (the filters' ``A`` is ~80 % zeros). numpy
forms those products with BLAS, whose kernels may sum in another order or fuse a multiply-add,
so the last bits can differ from the objects' steps (the tests bound the difference).

Compiled by numba on first use (~7 s) and cached on disk (then ~0.3 s): in ``__pycache__``
beside this module, or, when the package directory is read-only (a system-wide install), in
numba's per-user cache directory (``~/.cache/numba``); ``NUMBA_CACHE_DIR`` overrides both. Where
neither is writable the kernel is compiled again in each process, not cached.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit
from numpy.typing import NDArray

from gateway.model.agents import FloatArray

IntArray = NDArray[np.int64]
F = TypeVar("F", bound=Callable[..., Any])


def _compiled(**options: Any) -> Callable[[F], F]:
    """``numba.njit(cache=True, **options)``, or without the cache where none is writable."""

    def compile_(function: F) -> F:
        try:
            return cast(F, njit(cache=True, **options)(function))
        except RuntimeError:  # "no locator available": no writable cache directory
            return cast(F, njit(**options)(function))

    return compile_


SparseRows = tuple[IntArray, IntArray, FloatArray]
"""``(count, cols, values)``: matrices ``M[g]`` stacked by row, padded to the largest.

Row ``i`` of ``M[g]`` has its nonzero entries ``values[g, i, :count[g, i]]`` in the columns
``cols[g, i, :count[g, i]]``, in column order (the order of the sum).
"""


def sparse_rows(matrices: list[FloatArray], rows: int) -> SparseRows:
    """The nonzero entries of ``matrices`` (each with at most ``rows`` rows), row by row."""
    width = max([1, *(int(np.count_nonzero(m, axis=1).max(initial=0)) for m in matrices)])
    count = np.zeros((len(matrices), rows), dtype=np.int64)
    cols = np.zeros((len(matrices), rows, width), dtype=np.int64)
    values = np.zeros((len(matrices), rows, width))
    for g, m in enumerate(matrices):
        for i in range(m.shape[0]):
            (nonzero,) = np.nonzero(m[i])
            count[g, i] = nonzero.size
            cols[g, i, : nonzero.size] = nonzero
            values[g, i, : nonzero.size] = m[i, nonzero]
    return count, cols, values


LANES = 4
"""Runs stepped side by side in one block (fewer runs are padded): four independent chains of
additions, which the processor overlaps.

numba compiles them to scalar instructions: its SLP vectoriser, which would pack the four lanes
into one AVX2 vector with the same rounding, is off by default since numba's issue 8705
(miscompilations). With ``NUMBA_SLP_VECTORIZE=1`` and a fresh cache, 20 calibration runs of
60 s took 0.56 s instead of 0.64 s on this project's machine, bit for bit the same; the project
leaves numba's default.

A block that holds one run steps only its first lane: a filter's ``A x`` (27 states, 136
nonzeros) costs about 120 ns on one lane against 220 ns on four, so a single run no longer
pays for three padding lanes.
"""


@_compiled(inline="always")
def _row_dot(
    m: SparseRows, g: int, i: int, v: FloatArray, b: int, h: int, lanes: int
) -> tuple[float, float, float, float]:  # pragma: no cover (compiled)
    """``sum_j M[g][i, j] v[b, h, j, l]`` for the lanes ``l``, over the nonzero ``j`` in
    column order (four scalars: they stay in registers); with ``lanes == 1`` the first only,
    the others 0."""
    count, cols, values = m
    s0 = s1 = s2 = s3 = 0.0
    if lanes == 1:
        for e in range(count[g, i]):
            s0 += values[g, i, e] * v[b, h, cols[g, i, e], 0]
        return s0, s1, s2, s3
    for e in range(count[g, i]):
        a = values[g, i, e]
        j = cols[g, i, e]
        s0 += a * v[b, h, j, 0]
        s1 += a * v[b, h, j, 1]
        s2 += a * v[b, h, j, 2]
        s3 += a * v[b, h, j, 3]
    return s0, s1, s2, s3


@_compiled()
def run_cycles(
    start: int,
    stop: int,
    u: FloatArray,
    d: FloatArray,
    f: FloatArray,
    jam: NDArray[np.bool_],
    sensor: FloatArray,
    plant_n: IntArray,
    plant_a: SparseRows,
    plant_b: FloatArray,
    plant_c: FloatArray,
    resolution: FloatArray,
    full_scale: FloatArray,
    plant_x: FloatArray,
    filter_n: IntArray,
    filter_columns: IntArray,
    z_map: SparseRows,
    filter_a: SparseRows,
    filter_bz: SparseRows,
    filter_bu: SparseRows,
    filter_c: SparseRows,
    filter_dz: SparseRows,
    filter_x: FloatArray,
    positions: FloatArray,
    residuals: FloatArray,
) -> int:  # pragma: no cover (compiled)
    """Cycles ``start:stop`` of every plant, then every filter; returns the saturated count.

    Signals ``u, d, f, jam, sensor`` and ``positions`` are ``(cycles, runs, agents)``; run
    ``r`` is lane ``r % LANES`` of block ``r // LANES``. Agent ``c`` has ``plant_n[c]`` states
    ``plant_x[block, c, :n, lane]``, ``x[k+1] = A x[k] + b_u u + b_d d + b_f f`` with
    ``plant_b[c] = (b_u, b_d, b_f)`` (rows), and position ``plant_c[c] . x``, quantised to
    ``resolution[c]`` within ``full_scale[c]``. Gateway ``g`` reads the agents
    ``filter_columns[g]`` (its members; -1 pads), forms ``z = Z y_members``, writes
    ``residuals[g, k, r, :m]``, and advances its state ``filter_x[block, g, :, lane]`` in
    place, like ``plant_x``.
    """
    runs = u.shape[1]
    agents = plant_n.shape[0]
    saturated = 0
    m_max = filter_columns.shape[1]
    n_max = max(plant_x.shape[2], filter_x.shape[2])
    x_next = np.empty((n_max, LANES))
    out = np.empty(LANES)
    term = np.empty(LANES)
    y = np.empty(LANES)
    # This cycle's signals, by agent and lane (zero in padding lanes).
    u_k = np.zeros((1, agents, 1, LANES))
    d_k = np.zeros((agents, LANES))
    f_k = np.zeros((agents, LANES))
    s_k = np.zeros((agents, LANES))
    jam_k = np.zeros((agents, LANES), dtype=np.bool_)
    # (1, 1, m, LANES): the members' positions, z and commands, indexed like the states.
    y_members = np.zeros((1, 1, m_max, LANES))
    z = np.zeros((1, 1, m_max, LANES))
    u_members = np.zeros((1, 1, m_max, LANES))
    for k in range(start, stop):
        for block in range(plant_x.shape[0]):
            first = block * LANES
            lanes = min(LANES, runs - first)
            for c in range(agents):
                for lane in range(lanes):
                    u_k[0, c, 0, lane] = u[k, first + lane, c]
                    d_k[c, lane] = d[k, first + lane, c]
                    f_k[c, lane] = f[k, first + lane, c]
                    s_k[c, lane] = sensor[k, first + lane, c]
                    jam_k[c, lane] = jam[k, first + lane, c]
            for c in range(agents):
                n = plant_n[c]
                # y[k] = C x[k]: the position this cycle's frame carries.
                for lane in range(LANES):
                    y[lane] = 0.0
                for j in range(n):
                    a = plant_c[c, j]
                    for lane in range(LANES):
                        y[lane] += a * plant_x[block, c, j, lane]
                for i in range(n):
                    o0, o1, o2, o3 = _row_dot(plant_a, c, i, plant_x, block, c, lanes)
                    out[0] = o0
                    out[1] = o1
                    out[2] = o2
                    out[3] = o3
                    for lane in range(LANES):
                        x_next[i, lane] = (
                            out[lane]
                            + u_k[0, c, 0, lane] * plant_b[c, 0, i]
                            + d_k[c, lane] * plant_b[c, 1, i]
                            + f_k[c, lane] * plant_b[c, 2, i]
                        )
                for i in range(n):
                    for lane in range(LANES):
                        if not jam_k[c, lane]:  # a jammed actuator holds its state
                            plant_x[block, c, i, lane] = x_next[i, lane]
                for lane in range(lanes):
                    # A sensor bias is on the measurement only: after the plant, before
                    # quantisation.
                    v = y[lane] + s_k[c, lane]
                    if abs(v) > full_scale[c]:
                        saturated += 1
                    v = min(max(v, -full_scale[c]), full_scale[c])
                    positions[k, first + lane, c] = np.rint(v / resolution[c]) * resolution[c]
            for g in range(filter_n.shape[0]):
                n = filter_n[g]
                m = 0
                while m < m_max and filter_columns[g, m] >= 0:
                    m += 1
                for q in range(m):
                    col = filter_columns[g, q]
                    for lane in range(lanes):
                        y_members[0, 0, q, lane] = positions[k, first + lane, col]
                        u_members[0, 0, q, lane] = u_k[0, col, 0, lane]
                for q in range(m):
                    z0, z1, z2, z3 = _row_dot(z_map, g, q, y_members, 0, 0, lanes)
                    z[0, 0, q, 0] = z0
                    z[0, 0, q, 1] = z1
                    z[0, 0, q, 2] = z2
                    z[0, 0, q, 3] = z3
                # r[k] = C x[k] + D_z z[k]
                for q in range(m):
                    t0, t1, t2, t3 = _row_dot(filter_c, g, q, filter_x, block, g, lanes)
                    o0, o1, o2, o3 = _row_dot(filter_dz, g, q, z, 0, 0, lanes)
                    term[0] = t0 + o0
                    term[1] = t1 + o1
                    term[2] = t2 + o2
                    term[3] = t3 + o3
                    for lane in range(lanes):
                        residuals[g, k, first + lane, q] = term[lane]
                # x[k+1] = (A x[k] + B_z z[k]) + B_u u[k]
                for i in range(n):
                    a0, a1, a2, a3 = _row_dot(filter_a, g, i, filter_x, block, g, lanes)
                    b0, b1, b2, b3 = _row_dot(filter_bz, g, i, z, 0, 0, lanes)
                    c0, c1, c2, c3 = _row_dot(filter_bu, g, i, u_members, 0, 0, lanes)
                    x_next[i, 0] = (a0 + b0) + c0
                    x_next[i, 1] = (a1 + b1) + c1
                    x_next[i, 2] = (a2 + b2) + c2
                    x_next[i, 3] = (a3 + b3) + c3
                for i in range(n):
                    for lane in range(LANES):
                        filter_x[block, g, i, lane] = x_next[i, lane]
    return saturated
