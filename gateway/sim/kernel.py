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

Compiled by numba on first use (~5 s) and cached on disk (then ~0.3 s): in ``__pycache__``
beside this module, or, when the package directory is read-only (a system-wide install), in
numba's per-user cache directory (``~/.cache/numba``); ``NUMBA_CACHE_DIR`` overrides both. Where
neither is writable the kernel is compiled again in each process, not cached.

Layout: the runs are the last, innermost axis of every state (``x[j, r]``), so one loop over
the runs does the same multiply and add for all of them, which the compiler packs into vector
instructions (AVX2 here: four runs per instruction). That changes no bit: each run's sum is
still its own chain of additions in column order, and numba, without ``fastmath``, fuses no
multiply-add. Two copies of each state, that of cycle ``k`` and that of ``k + 1`` (``k % 2``
picks which), so a step writes the next state without copying it back.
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


PACK = 4
"""The runs beyond the first are padded to a multiple of this (padding runs have zero signals
and states, and are never written out): the vector loop then has no scalar remainder. The first
run is apart (:func:`_row_dot`), so one run is not padded at all."""


@_compiled(inline="always")
def _row_dot(
    m: SparseRows, g: int, i: int, v: FloatArray, out: FloatArray
) -> None:  # pragma: no cover (compiled)
    """``out[r] = sum_j M[g][i, j] v[j, r]`` for every run ``r``, over the nonzero ``j`` in
    column order: each run's sum is its own chain of additions in that order.

    The first run's sum stays in a register; the other runs are the innermost loop, which the
    compiler packs into vector instructions (a multiply and an add per lane, rounded as scalar
    code would: no fused multiply-add). A sum kept in memory waits for its store on every
    term, so a single run would be twice as slow without its register (measured: 569 against
    262 ns for a filter's ``A x``); many runs hide that wait behind one another.
    """
    count, cols, values = m
    runs = out.shape[0]
    for r in range(1, runs):
        out[r] = 0.0
    first = 0.0
    for e in range(count[g, i]):
        a = values[g, i, e]
        j = cols[g, i, e]
        first += a * v[j, 0]
        for r in range(1, runs):
            out[r] += a * v[j, r]
    out[0] = first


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

    Signals ``u, d, f, jam, sensor`` and ``positions`` are ``(cycles, runs, agents)``. Agent
    ``c`` has ``plant_n[c]`` states ``plant_x[k % 2, c, :n, :]`` (the last axis: the runs, then
    the padding runs), ``x[k+1] = A x[k] + b_u u + b_d d + b_f f`` with ``plant_b[c] = (b_u, b_d,
    b_f)`` (rows), and position ``plant_c[c] . x``, quantised to ``resolution[c]`` within
    ``full_scale[c]``. Gateway ``g`` reads the agents ``filter_columns[g]`` (its members; -1
    pads), forms ``z = Z y_members``, writes ``residuals[g, k, r, :m]``, and steps its state
    ``filter_x[k % 2, g, :n, :]`` into ``filter_x[(k + 1) % 2, g]``, like ``plant_x``: the states
    after cycle ``stop - 1`` are those at index ``stop % 2``.
    """
    runs = u.shape[1]
    width = plant_x.shape[3]  # runs and padding runs (zero signals, never written out)
    agents = plant_n.shape[0]
    saturated = 0
    m_max = filter_columns.shape[1]
    row = np.empty(width)
    row2 = np.empty(width)
    row3 = np.empty(width)
    y = np.empty(width)
    # This cycle's signals and positions, by agent and run (zero in the padding runs).
    u_k = np.zeros((agents, width))
    d_k = np.zeros((agents, width))
    f_k = np.zeros((agents, width))
    s_k = np.zeros((agents, width))
    jam_k = np.zeros((agents, width), dtype=np.bool_)
    y_k = np.zeros((agents, width))
    # The members' positions, z and commands, indexed like the states.
    y_members = np.empty((m_max, width))
    z = np.empty((m_max, width))
    u_members = np.empty((m_max, width))
    for k in range(start, stop):
        for c in range(agents):
            for r in range(runs):
                u_k[c, r] = u[k, r, c]
                d_k[c, r] = d[k, r, c]
                f_k[c, r] = f[k, r, c]
                s_k[c, r] = sensor[k, r, c]
                jam_k[c, r] = jam[k, r, c]
        now, later = k % 2, (k + 1) % 2  # the states of cycle k and k + 1
        for c in range(agents):
            n = plant_n[c]
            x = plant_x[now, c]
            x_next = plant_x[later, c]
            # y[k] = C x[k]: the position this cycle's frame carries.
            for r in range(width):
                y[r] = 0.0
            for j in range(n):
                a = plant_c[c, j]
                for r in range(width):
                    y[r] += a * x[j, r]
            for i in range(n):
                _row_dot(plant_a, c, i, x, row)
                b_u, b_d, b_f = plant_b[c, 0, i], plant_b[c, 1, i], plant_b[c, 2, i]
                for r in range(width):
                    if jam_k[c, r]:  # a jammed actuator holds its state
                        x_next[i, r] = x[i, r]
                    else:
                        x_next[i, r] = row[r] + u_k[c, r] * b_u + d_k[c, r] * b_d + f_k[c, r] * b_f
            for r in range(runs):
                # A sensor bias is on the measurement only: after the plant, before
                # quantisation.
                v = y[r] + s_k[c, r]
                if abs(v) > full_scale[c]:
                    saturated += 1
                v = min(max(v, -full_scale[c]), full_scale[c])
                y_k[c, r] = np.rint(v / resolution[c]) * resolution[c]
                positions[k, r, c] = y_k[c, r]
        for g in range(filter_n.shape[0]):
            n = filter_n[g]
            x = filter_x[now, g]
            x_next = filter_x[later, g]
            m = 0
            while m < m_max and filter_columns[g, m] >= 0:
                m += 1
            for q in range(m):
                col = filter_columns[g, q]
                for r in range(width):
                    y_members[q, r] = y_k[col, r]
                    u_members[q, r] = u_k[col, r]
            for q in range(m):
                _row_dot(z_map, g, q, y_members, z[q])
            # r[k] = C x[k] + D_z z[k]
            for q in range(m):
                _row_dot(filter_c, g, q, x, row)
                _row_dot(filter_dz, g, q, z, row2)
                for r in range(runs):
                    residuals[g, k, r, q] = row[r] + row2[r]
            # x[k+1] = (A x[k] + B_z z[k]) + B_u u[k]
            for i in range(n):
                _row_dot(filter_a, g, i, x, row)
                _row_dot(filter_bz, g, i, z, row2)
                _row_dot(filter_bu, g, i, u_members, row3)
                for r in range(width):
                    x_next[i, r] = (row[r] + row2[r]) + row3[r]
    return saturated
