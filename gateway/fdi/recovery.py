"""When a filter block may be evaluated again: the bound of its error after a gap or a join.

While a block's measurements are missing it coasts (:class:`gateway.fdi.filter.ResidualFilter`):
its observer predicts from the commands alone. When they are back, its state ``x`` differs
from the state ``x*`` it would have had with every frame by an error ``e = x - x*``. With the
data back, the error obeys the filter's own dynamics, ``e[k+1] = A e[k]``, and shows in the
residual as ``C A^k e`` (the inputs ``z`` and ``u`` are the same for both, so they cancel).
The block may be evaluated as soon as that transient cannot push a healthy residual over a
threshold, i.e. when it fits in the *headroom* the calibration left between the largest
fault-free residual it saw and the threshold (``upper - observed_sup``, ``observed_inf -
lower``; the margin of equation (41), at least 10 % of the half band).

The bound, per block ``q`` with states ``s``, elementwise absolute values ``|.|``:

* **transient**: ``|C_q A_q^k e| <= D_q[k] · |e|`` with ``D_q[k] = max_{k' >= k} |C_q A_q^k'|``
  (tail maximum, so that once below the headroom it stays below);
* **one coasted cycle** sends the error through the coast and misses the correction the data
  would have made, ``nu = x[k+1] - (A_coast x[k] + B_u u[k])``: ``|e| <- |A_coast| |e|``, and
  the missed ``nu`` is kept apart. It lies in the range of ``[A_q - A_coast,q, B_z,q]``
  (orthonormal basis ``U``, :func:`correction_basis`), and two bounds of it are measured
  online on the cycles the block was evaluated within its thresholds: the largest ``|nu|``
  per state, ``nu_max``, and the largest ``|U^T nu|`` per direction, ``w_max``. Its transient
  is bounded by the smaller of ``|C_q A_q^k U| w_max`` and ``|C_q A_q^k| nu_max`` (tail
  maxima); the basis keeps the directions the correction really takes, where the states'
  separate maxima add up. The next coasted cycle, or the next gap, takes it into ``e``;
* **a cycle without a command** is not stepped at all. When the ECU did not step either (the
  SYNC was lost for every node, or the FCC skipped the cycle: the ECU's alive counter shows
  it did not answer that cycle, see ``GatewayMonitor._ecu_stepped``) the error does not
  grow. When it did step, or nothing tells whether it did, the filter is one step behind,
  which is at most the largest per-cycle state change ``dx_max`` seen:
  ``|e| <- |e| + dx_max``;
* **never worse than not knowing**: ``|e| <= |x| + x_max``, with ``x_max`` the largest
  ``|x|`` seen (the true state is of that size).

After a gap the block is ``NOT_READY`` for the first ``k`` at which the transient bound of
``e`` and of the missed correction fits the headroom. When the bound grew by coasted cycles
alone (:meth:`Recovery.widening`), the block is judged meanwhile on thresholds widened by what
the bound exceeds the headroom by: a residual beyond them is a fault (``FAULT`` with the
persistence), so a run of bad frames delays a detection by the widening, not by the wait.
The wait is 0 cycles for a one-cycle gap of the paper design (a late or bad frame costs its
cycle), about 300 after 200 cycles, about 500 at most (the EHA block, pole 0.987). A gateway
that starts or
joins mid-run does not know the plant's state: its error is ``x*`` itself, bounded by twice the
largest ``|x|`` seen so far (the filter converges onto ``x*``), and it waits at least
``warmup_cycles`` (the configured floor) and until that bound fits the headroom. A gateway
whose first cycle has every position exactly at 0 started with the loop: plants and filter at
rest, no join error, the floor only. (Actuators parked exactly at 0 but still moving would
be taken for plants at rest: their error is then their velocity states.) The same
numbers are in ``docs/timing.md``; ``tests/fdi/test_recovery.py`` checks that the bound holds
on simulated gaps.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gateway.fdi.thresholds import GatewayThresholds
from gateway.model.agents import FloatArray
from gateway.synthesis.design import FilterDesign

HORIZON = 20_000  # cycles: a block not within its headroom by then is evaluated anyway
MIN_HEADROOM = 0.1  # of the half band, when the calibration left (almost) no margin
FIT_CHUNK = 64  # rows of the bound read at first when searching for the end of a wait
POWERS = 256  # |A_q^k| kept for k below this (a gap after an older error decays it slowly)
JOIN_FACTOR = 2.0  # the unknown state at a join: at most this times the largest |x| seen

# One missed correction ``nu``: the bound of its coefficients in the block's correction basis
# and the bound of ``|nu|`` in states (both hold; each is the tighter one somewhere).
Missed = tuple[FloatArray, FloatArray]


@dataclass(frozen=True, slots=True)
class BlockBound:
    """What the bound needs of one filter block (states ``states``, residual ``output``).

    ``basis`` (``n x r``, orthonormal columns) spans every correction the block's data can make,
    ``nu = (A_q - A_coast,q) x + B_z,q z``: the columns of that map's range. An error made of
    one missed correction is ``basis @ w``; its transient is bounded by ``basis_decay[k] @ |w|``,
    much closer to the truth than ``decay[k] @ |basis| |w|`` (for the paper's EHA block the
    range is one direction: the bound is then exact but for the size of ``w``).
    """

    output: int
    states: slice
    a: FloatArray  # A_q: the block's dynamics with its data
    decay: FloatArray  # (horizon, n): tail maximum of |C_q A_q^k|
    coast: FloatArray  # |A_coast| of the block
    headroom: float
    powers: FloatArray  # (POWERS, n, n): |A_q^k| for the short ages a gap usually comes after
    basis: FloatArray  # (n, r): the directions of the data's correction
    basis_decay: FloatArray  # (horizon, r): tail maximum of |C_q A_q^k basis|
    basis_powers: FloatArray  # (POWERS, n, r): |A_q^k basis|
    coast_basis: FloatArray  # (n, r): |A_coast basis|

    def cycles_to_fit(self, error: FloatArray, missed: Missed | None = None, since: int = 0) -> int:
        """Cycles after ``since`` until the transient of ``error`` (elementwise, in states) and
        of the correction ``missed`` fits the headroom.

        The bound is a tail maximum, so it never grows with ``k``: the search reads the rows a
        chunk at a time and stops at the first that fits (most waits are a few cycles, and the
        horizon of the EHA block is thousands of rows, read on every resume)."""
        horizon = self.decay.shape[0]
        start, size = since, FIT_CHUNK
        while start < horizon:
            rows = slice(start, min(start + size, horizon))
            transient = self.decay[rows] @ error
            if missed is not None:
                coefficients, states = missed
                transient += np.minimum(
                    self.basis_decay[rows] @ coefficients, self.decay[rows] @ states
                )
            fits = np.flatnonzero(transient <= self.headroom)
            if fits.size:
                return start - since + int(fits[0])
            start, size = rows.stop, 2 * size
        return max(horizon - since, 0)

    def transient(self, error: FloatArray, cycles: int, missed: Missed | None = None) -> float:
        """Bound of the residual transient of ``error`` (and ``missed``) from ``cycles`` on
        (tail maximum)."""
        if cycles >= self.decay.shape[0]:
            return 0.0
        bound = float(self.decay[cycles] @ error)
        if missed is not None:
            coefficients, states = missed
            bound += min(
                float(self.basis_decay[cycles] @ coefficients), float(self.decay[cycles] @ states)
            )
        return bound

    def decayed(self, error: FloatArray, cycles: int, missed: Missed | None = None) -> FloatArray:
        """Bound of an error ``error`` (and ``missed``) after ``cycles`` cycles with data,
        elementwise in states: ``|A_q^k| |e|``, and for the correction ``basis w`` the smaller
        of ``|A_q^k basis| |w|`` and ``|A_q^k| |basis w|``."""
        if cycles >= self.decay.shape[0]:
            return np.zeros_like(error)  # below 1e-12 of its peak: gone
        if cycles < self.powers.shape[0]:
            power, basis_power = self.powers[cycles], self.basis_powers[cycles]
        else:
            signed = np.linalg.matrix_power(self.a, cycles)
            power, basis_power = np.abs(signed), np.abs(signed @ self.basis)
        e = power @ error
        if missed is not None:
            coefficients, states = missed
            e += np.minimum(basis_power @ coefficients, power @ states)
        return np.asarray(e)

    def coasted(self, error: FloatArray, missed: Missed) -> FloatArray:
        """Bound of an error ``error`` and the correction ``missed`` after one coasted cycle."""
        coefficients, states = missed
        return np.asarray(
            self.coast @ error + np.minimum(self.coast_basis @ coefficients, self.coast @ states)
        )

    def in_states(self, missed: Missed) -> FloatArray:
        """Bound of the correction ``missed``, elementwise in states."""
        coefficients, states = missed
        return np.minimum(np.abs(self.basis) @ coefficients, states)


def correction_basis(design: FilterDesign, states: slice) -> FloatArray:
    """Orthonormal columns spanning the range of ``[A_q - A_coast,q, B_z,q]``: every
    correction ``nu = x[k+1] - A_coast x[k] - B_u u[k]`` the block's data can make lies in it.
    Its columns are scaled to unit length first (that keeps the range; ``B_z`` can be 10^13
    times ``A``), so the directions dropped are those below NumPy's rank tolerance,
    ``max(shape) eps`` of the largest singular value, of unit columns: rounding."""
    n = states.stop - states.start
    a = design.A[states, states] - design.A_coast[states, states]
    correction = np.hstack([a, design.B_z[states]])
    lengths = np.linalg.norm(correction, axis=0)
    correction = correction[:, lengths > 0] / lengths[lengths > 0]
    if correction.size == 0:
        return np.zeros((n, 0))
    u, sv, _ = np.linalg.svd(correction)
    rank = int(np.count_nonzero(sv > sv[0] * max(correction.shape) * np.finfo(float).eps))
    return np.ascontiguousarray(u[:, :rank])


def _abs_powers(a: FloatArray, count: int, start: FloatArray | None = None) -> FloatArray:
    """``|A^k start|`` for ``k < count`` (``start``: the identity by default)."""
    p = np.eye(a.shape[0]) if start is None else start
    powers = np.empty((count, *p.shape))
    for k in range(count):
        powers[k] = np.abs(p)
        p = a @ p
    return powers


def block_bounds(design: FilterDesign, thresholds: GatewayThresholds) -> tuple[BlockBound, ...]:
    """The bound's constants for every block of ``design`` (computed once per gateway)."""
    half = (thresholds.upper - thresholds.lower) / 2
    margin = np.minimum(
        thresholds.upper - thresholds.observed_sup, thresholds.observed_inf - thresholds.lower
    )
    bounds = []
    for block in design.blocks:
        s = slice(block.start, block.stop)
        q = block.output
        a = design.A[s, s]
        c = design.C[q, s]
        basis = correction_basis(design, s)
        rows = np.empty((HORIZON, block.stop - block.start))
        basis_rows = np.empty((HORIZON, basis.shape[1]))
        power = c.copy()
        peak = float(np.max(np.abs(c))) or 1.0
        k = 0
        while k < HORIZON:
            rows[k] = np.abs(power)
            basis_rows[k] = np.abs(power @ basis)
            power = power @ a
            k += 1
            if np.max(np.abs(power)) < 1e-12 * peak:
                break
        decay = np.maximum.accumulate(rows[:k][::-1], axis=0)[::-1]
        basis_decay = np.maximum.accumulate(basis_rows[:k][::-1], axis=0)[::-1]
        bounds.append(
            BlockBound(
                output=q,
                states=s,
                a=a,
                decay=np.ascontiguousarray(decay),
                coast=np.abs(design.A_coast[s, s]),
                powers=_abs_powers(a, min(POWERS, k)),
                headroom=float(max(margin[q], MIN_HEADROOM * half[q])),
                basis=basis,
                basis_decay=np.ascontiguousarray(basis_decay),
                basis_powers=_abs_powers(a, min(POWERS, k), basis),
                coast_basis=np.abs(design.A_coast[s, s] @ basis),
            )
        )
    return tuple(sorted(bounds, key=lambda b: b.output))


class Recovery:
    """Per component: the error bound while it coasts, and when it may be evaluated again.

    The monitor calls :meth:`observe` after every stepped cycle, :meth:`lost` for each cycle a
    component is unavailable, :meth:`resume` on its first cycle back and :meth:`ready` on every
    available cycle. The bound of the block's error ``age[q]`` available cycles ago (at its
    join, or when it came back after a gap) is ``error[q]`` (elementwise, in states) plus
    ``missed[q]`` (of the block's correction basis: the correction its last coasted cycle
    missed); a new gap starts from that error decayed over those cycles.
    """

    def __init__(self, design: FilterDesign, thresholds: GatewayThresholds, floor: int) -> None:
        self.blocks = block_bounds(design, thresholds)
        self.floor = floor
        self._a_coast_t = np.ascontiguousarray(design.A_coast.T)
        self._b_u_t = np.ascontiguousarray(design.B_u.T)
        n = design.n_states
        # The corrections' coefficients in every block's basis at once: nu @ _basis_t.
        self._coefficients = []
        start = 0
        basis_t = np.zeros((n, sum(b.basis.shape[1] for b in self.blocks)))
        for b in self.blocks:
            r = b.basis.shape[1]
            basis_t[b.states, start : start + r] = b.basis
            self._coefficients.append(slice(start, start + r))
            start += r
        self._basis_t = np.ascontiguousarray(basis_t)
        # What a stepped cycle teaches, as one product of [x, x_next, u] (see :meth:`_learned`):
        # |x_next|, the correction |nu| per state and per basis direction, |x_next - x|.
        a_coast_t, b_u_t = self._a_coast_t, self._b_u_t
        eye, zeros = np.eye(n), np.zeros
        n_u = b_u_t.shape[0]
        self._learn_map = np.ascontiguousarray(
            np.block(
                [
                    [zeros((n, n)), -a_coast_t, -a_coast_t @ basis_t, -eye],
                    [eye, eye, basis_t, eye],
                    [zeros((n_u, n)), -b_u_t, -b_u_t @ basis_t, zeros((n_u, n))],
                ]
            )
        )
        self._parts = (
            slice(0, n),
            slice(n, 2 * n),
            slice(2 * n, 2 * n + start),
            slice(2 * n + start, 3 * n + start),
        )
        self._cycle_in = np.zeros(2 * n + n_u)  # [x, x_next, u] of the cycle being learned
        # x_max, nu_max, nu_basis_max, dx_max side by side: a steady cycle updates them at once.
        self._maxima = np.zeros(3 * n + start)
        self.nu_join = np.zeros(n)  # the same while joining: for a gap during the join only
        self.nu_basis_join = np.zeros(start)
        self._block_of_state = np.zeros(n, dtype=np.int64)
        self._block_of_coefficient = np.zeros(start, dtype=np.int64)
        for q, b in enumerate(self.blocks):
            self._block_of_state[b.states] = q
            self._block_of_coefficient[self._coefficients[q]] = q
        self.dx_join = np.zeros(n)
        m = len(self.blocks)
        self._steady_cycles = 0  # evaluated() calls not yet added to age and join_age
        self._steady_limit = 0  # ... at most this many before some error outlives its horizon
        self._all_ready = False  # evaluating() said True and nothing since has made it False
        self.error = [np.zeros(b.states.stop - b.states.start) for b in self.blocks]
        # The correction the last coasted cycle missed (none: zeros).
        self.missed = [self._none(q) for q in range(m)]
        self.joining = np.ones(m, dtype=bool)  # no state known yet: the join bound applies
        self.at_rest = np.zeros(m, dtype=bool)  # joined at the loop's start: no join error
        self._join_age = np.zeros(m, dtype=np.int64)  # available cycles since the start
        self._age = np.zeros(m, dtype=np.int64)  # available cycles since the last gap
        self._horizons = np.array([b.decay.shape[0] for b in self.blocks], dtype=np.int64)
        self.wait = np.zeros(m, dtype=np.int64)  # after that gap: cycles NOT_READY (the bound)
        self.gap = np.zeros(m, dtype=np.int64)  # consecutive unavailable cycles
        # Since the block was last evaluated, its bound grew by coasted cycles only
        # (corrections the block's own evaluated cycles measured, capped by the state's size),
        # not by a step the filter missed (dx_max): a guess that holds with the decay's margin
        # at the end of a wait, not at its start (see :meth:`widening`).
        self.coasted_only = np.ones(m, dtype=bool)
        self._guessed = False  # some block's coasted_only is False
        # At the start of the last gap: (error, missed, age, join_age, wait), for :meth:`repair`.
        self._before_gap: list[tuple[FloatArray, Missed, int, int, int] | None] = [None] * m

    @property
    def x_max(self) -> FloatArray:
        """The largest ``|x|`` seen, per state."""
        return self._maxima[self._parts[0]]

    @property
    def nu_max(self) -> FloatArray:
        """The largest ``|correction|`` per state, on cycles evaluated within the thresholds."""
        return self._maxima[self._parts[1]]

    @property
    def nu_basis_max(self) -> FloatArray:
        """The largest ``|coefficient|`` of a correction in the blocks' bases, likewise."""
        return self._maxima[self._parts[2]]

    @property
    def dx_max(self) -> FloatArray:
        """The largest per-cycle state change ``|x_next - x|``, likewise."""
        return self._maxima[self._parts[3]]

    @property
    def age(self) -> NDArray[np.int64]:
        """Per component: available cycles since the last gap."""
        self._catch_up()
        return self._age

    @property
    def join_age(self) -> NDArray[np.int64]:
        """Per component: available cycles since the start."""
        self._catch_up()
        return self._join_age

    def _catch_up(self) -> None:
        """Add the steady cycles counted by :meth:`evaluated` to the ages."""
        if self._steady_cycles:
            self._age += self._steady_cycles
            self._join_age += self._steady_cycles
            self._steady_cycles = 0

    def _learned(self, x: FloatArray, x_next: FloatArray, u: FloatArray) -> FloatArray:
        """``|[x, x_next, u] @ _learn_map|``: what :meth:`observe` takes the maxima of."""
        w = self._cycle_in
        n = x.shape[0]
        w[:n] = x
        w[n : 2 * n] = x_next
        w[2 * n :] = u
        return np.asarray(np.abs(w @ self._learn_map))

    def observe_all(self, x: FloatArray, x_next: FloatArray, u: FloatArray) -> None:
        """:meth:`observe` for the common cycle: every block evaluated within its thresholds,
        none joining. Every block learns."""
        np.maximum(self._maxima, self._learned(x, x_next, u), out=self._maxima)

    def _none(self, q: int) -> Missed:
        b = self.blocks[q]
        return np.zeros(b.basis.shape[1]), np.zeros(b.states.stop - b.states.start)

    def observe(
        self,
        x: FloatArray,
        x_next: FloatArray,
        u: FloatArray,
        healthy: NDArray[np.bool_],
        available: NDArray[np.bool_],
    ) -> None:
        """A stepped cycle: ``x`` before, ``x_next`` after, ``healthy[q]`` evaluated within its
        thresholds, ``available[q]`` its data present. The corrections of a block that is still
        joining are kept apart (a gap during the join needs them; they include the join's own
        transient, and a fault that came meanwhile, so they would overstate later gaps)."""
        joining = available & self.joining
        if not joining.any() and healthy.all():
            self.observe_all(x, x_next, u)
            return
        learned = self._learned(x, x_next, u)
        x_part, nu_part, basis_part, dx_part = self._parts
        np.maximum(self.x_max, learned[x_part], out=self.x_max)
        if not (healthy.any() or joining.any()):
            return
        nu, nu_basis, dx = learned[nu_part], learned[basis_part], learned[dx_part]
        for learn, nu_max, nu_basis_max, dx_max in (
            (healthy & ~joining, self.nu_max, self.nu_basis_max, self.dx_max),
            (joining, self.nu_join, self.nu_basis_join, self.dx_join),
        ):
            if learn.any():
                states = learn[self._block_of_state]
                np.maximum(nu_max, np.where(states, nu, 0.0), out=nu_max)
                np.maximum(dx_max, np.where(states, dx, 0.0), out=dx_max)
                coefficients = learn[self._block_of_coefficient]
                np.maximum(nu_basis_max, np.where(coefficients, nu_basis, 0.0), out=nu_basis_max)

    def start_at_rest(self) -> None:
        """Every position of the gateway's first cycle is exactly 0, as before the plants' first
        step: they start at rest, as the filter does, so the join has no error (the floor only)."""
        self.at_rest[self.joining] = True

    def lost(self, q: int, x: FloatArray, stepped: bool, ecu_stepped: bool = True) -> None:
        """Component ``q`` was unavailable this cycle (``x``: the filter state after it).
        ``stepped``: the filter was stepped (coasting); ``ecu_stepped``: when it was not, did the
        plant step (its ECU answered the SYNC the gateway lost)?"""
        b = self.blocks[q]
        self._changed()
        if self.gap[q] == 0:
            self._before_gap[q] = (
                self.error[q].copy(),
                self.missed[q],
                int(self.age[q]),
                int(self.join_age[q]),
                int(self.wait[q]),
            )
            if self.error[q].any() or self.missed[q][1].any():
                self.error[q] = b.decayed(self.error[q], int(self.age[q]), self.missed[q])
                self.missed[q] = self._none(q)
        self.gap[q] += 1
        s = b.states
        if self.joining[q]:
            nu_max, nu_basis_max, dx_max = self.nu_join, self.nu_basis_join, self.dx_join
        else:
            nu_max, nu_basis_max, dx_max = self.nu_max, self.nu_basis_max, self.dx_max
        if stepped:
            # The error so far goes through the coast; this cycle's correction is missed.
            e = b.coasted(self.error[q], self.missed[q])
            missed = nu_basis_max[self._coefficients[q]].copy(), nu_max[s].copy()
        elif ecu_stepped:
            e = self.error[q] + b.in_states(self.missed[q]) + dx_max[s]
            missed = self._none(q)
            self.coasted_only[q], self._guessed = False, True
        else:
            return  # neither the filter nor the plant stepped: the error is as it was
        cap = np.abs(x[s]) + self.x_max[s]
        whole = e + b.in_states(missed)
        if np.any(whole > cap):
            e, missed = np.minimum(whole, cap), self._none(q)
        self.error[q], self.missed[q] = e, missed

    def resume(self, q: int) -> tuple[int, int]:
        """Component ``q`` is back: (gap length, cycles the gap's bound keeps it NOT_READY;
        while it joins, the join bound may keep it longer)."""
        self._changed()
        self._all_ready = False
        gap = int(self.gap[q])
        self.gap[q] = 0
        self.age[q] = 0
        self.wait[q] = self.blocks[q].cycles_to_fit(self.error[q], self.missed[q])
        return gap, int(self.wait[q])

    def repair(self, q: int, cycles: int) -> None:
        """The late frames of ``q``'s last gap all came and the filter was stepped again with
        them: the gap never was. Its error is what it was before the gap, ``cycles`` (the gap's
        first cycle to now) available cycles older, and so is its wait: none, or what is left
        of the wait of an earlier gap that still held when this one began."""
        before = self._before_gap[q]
        if before is None:
            return
        error, missed, age, join_age, wait = before
        self._changed()
        self._all_ready = False
        self.error[q] = error
        self.missed[q] = missed
        self.age[q] = age + cycles
        self.join_age[q] = join_age + cycles
        self.wait[q] = wait
        self.gap[q] = 0
        self._before_gap[q] = None

    def join_error(self, q: int) -> FloatArray:
        """Bound of the join's error at its start: the unknown state, ``JOIN_FACTOR x_max``."""
        if self.at_rest[q]:
            return np.zeros(self.blocks[q].states.stop - self.blocks[q].states.start)
        return JOIN_FACTOR * self.x_max[self.blocks[q].states]

    def evaluating(self) -> bool:
        """Would :meth:`ready` say True for every component now (none joining, none waiting)?
        Once it does, only :meth:`resume` and :meth:`repair` can make it say False again."""
        if not self._all_ready:
            self._all_ready = not self.joining.any() and bool((self.age >= self.wait).all())
        return self._all_ready

    def _forget(self, q: int) -> None:
        """The error decayed below 1e-12 of its peak: gone."""
        if self.age[q] >= self.blocks[q].decay.shape[0]:
            if self.error[q].any():
                self.error[q][:] = 0.0
            if self.missed[q][1].any():
                self.missed[q] = self._none(q)

    def _cycles_to_forget(self) -> int:
        """Steady cycles until the first error left outlives its horizon (none left: never)."""
        return min(
            (
                int(self._horizons[q] - self._age[q])
                for q in range(len(self.blocks))
                if self.error[q].any() or self.missed[q][1].any()
            ),
            default=sys.maxsize,
        )

    def _changed(self) -> None:
        """An age, a wait or an error changed outside :meth:`evaluated`: recount."""
        self._steady_limit = 0

    def evaluated(self) -> None:
        """:meth:`ready` for every component, when :meth:`evaluating` said so (every cycle of a
        steady run). The ages are counted on lazily (:attr:`age`), and an error is looked at
        only when it reaches its horizon."""
        if self._steady_cycles >= self._steady_limit:
            self._catch_up()
            for q in range(len(self.blocks)):
                self._forget(q)
            self._steady_limit = self._cycles_to_forget()
        if self._guessed:  # every block is evaluated on this cycle
            self.coasted_only[:] = True
            self._guessed = False
        self._steady_cycles += 1

    def widening(self, q: int) -> float:
        """On a cycle :meth:`ready` just refused for ``q``: how far the bound of its transient
        exceeds the headroom. Widened by that, each threshold is beyond what the healthy
        residual plus the transient reaches, so a residual outside the widened band is a fault
        as surely as one outside the band is when the block is ready.

        Only while the bound has grown by coasted cycles alone since the block was last
        evaluated (:attr:`coasted_only`: frames of the block lost or bad while the SYNCs came,
        as bit flips make): their bound is of corrections measured on the block's own
        evaluated cycles, capped by ``|x| + x_max``. The other parts of the bound are guesses
        from the largest values seen (``dx_max`` per cycle of a plant that moved on while the
        filter did not step, a join's unknown state): at the end of a wait they hold with the
        decay's margin (a bound twice too small costs ~50 more cycles of the EHA block), at its
        start they do not (measured: 1,000 cycles without SYNCs gave a transient of 40 against
        a bound of 22). Until that wait has ended, and while joining, the widening is
        infinite: not judged. Once it has ended, what is left of the guess fits the headroom,
        the risk the plain evaluation takes as well."""
        if self.joining[q] or not self.coasted_only[q]:
            return float("inf")
        b = self.blocks[q]
        bound = b.transient(self.error[q], int(self.age[q]) - 1, self.missed[q])
        return max(bound - b.headroom, 0.0)

    def ready(self, q: int) -> bool:
        """One more available cycle of ``q``: may it be evaluated in this one?"""
        age, join_age = int(self.age[q]), int(self.join_age[q])
        b = self.blocks[q]
        self._changed()
        if not self.joining[q]:
            self._forget(q)
            self.age[q] += 1
            self.join_age[q] += 1
            if age < self.wait[q]:
                return False
            self.coasted_only[q] = True
            return True
        self.age[q] += 1
        self.join_age[q] += 1
        if join_age < self.floor:
            return False
        # Both transients at once: the join's and any gap's since, within the headroom together.
        join = self.join_error(q)
        transient = b.transient(join, join_age) + b.transient(self.error[q], age, self.missed[q])
        if transient > b.headroom:
            return False
        self.joining[q] = False
        self.coasted_only[q] = True
        # One error from now on, dated at the gap: the join's decayed to then, plus the gap's.
        self.error[q] = b.decayed(join, join_age - age) + self.error[q]
        return True
