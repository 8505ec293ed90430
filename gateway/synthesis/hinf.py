"""H∞ norm of a state-space system, computed without any LMI, for checking the LMI designs.

The residual filters are designed by LMIs whose bound gamma is an output of the SDP solver; this
module recomputes ``‖G‖∞`` of the closed loop by two classical methods that share nothing with
the solver:

1. a dense frequency grid (log-spaced, plus points around every pole's damped frequency, so a
   lightly damped resonance is not stepped over), refined by a bounded scalar maximisation
   around the best grid points. This gives a lower bound that is attained at a known frequency;
2. the Hamiltonian test of Boyd, Balakrishnan and Kabamba (1989) in the iteration of Bruinsma
   and Steinbuch (1990): for a stable ``A`` and ``gamma > sigma_max(D)``, ``gamma > ‖G‖∞``
   exactly when the Hamiltonian matrix ``H(gamma)`` has no eigenvalue on the imaginary axis.
   Imaginary eigenvalues are the frequencies where ``gamma`` is a singular value of ``G``; the
   largest singular value at the midpoints between them raises the lower bound, until the test
   certifies ``gamma = (1 + rtol/2) · lower``.

A discrete system is mapped by the bilinear transform ``z = (1 + s)/(1 - s)`` to a continuous
one with the same H∞ norm (``θ = 2 atan nu``); if ``A`` has an eigenvalue nearer to ``-1`` than
to ``+1`` the system is first evaluated at ``-z`` (``A → -A``), which maps ``θ`` to ``π - θ``.

The agents' matrices span 1e-5 .. 3e15, so every computation runs on the system scaled by a
diagonal state similarity (``scipy.linalg.matrix_balance`` of ``[[A, |B|1], [1ᵀ|C|, 0]]``,
powers of two, no permutation); the transfer function, hence the norm, does not change.
Evaluating ``G`` (the input checks, that balancing, :func:`frequency_response`) lives in
:mod:`gateway.synthesis.hinf_response`; this module searches and certifies the supremum.

A system whose matrices are block-diagonal after a permutation (exact zeros between the blocks,
found by :func:`gateway.synthesis.hinf_blocks.diagonal_blocks`, never assumed) has the largest
of its blocks' norms and the union of their spectra, so both are computed block by block, each
block through the steps above on its own poles and its own balancing. A gateway's closed loop
has one block per monitored agent: the cost grows with the number of agents, not with the cube
of the states. A system without that structure is one block: the computation is the same, on
the whole system. Blocks repeated bit for bit (an agent's block in every gateway that monitors
it) are computed once when the caller passes a :class:`BlockCache`.

References
----------
S. Boyd, V. Balakrishnan, P. Kabamba, "A bisection method for computing the H∞ norm of a
transfer matrix and related problems", Math. Control Signals Systems 2 (1989) 207-219.
N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the H∞-norm of a transfer function
matrix", Systems & Control Letters 14 (1990) 287-293.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from gateway.errors import ConfigError, SynthesisError
from gateway.synthesis.hinf_blocks import diagonal_blocks
from gateway.synthesis.hinf_response import (
    ComplexArray,
    FloatArray,
    Plant,
    balanced,
    check_period,
    checked_matrix,
    checked_system,
    frequency_response,
    sigma_max,
)

__all__ = [
    "BlockCache",
    "HinfNorm",
    "frequency_response",
    "hinf_norm",
    "spectral_abscissa",
    "spectral_radius",
]

_EPS = float(np.finfo(np.float64).eps)
# An eigenvalue of H(gamma) is taken as imaginary when |Re λ| <= _IMAG_RTOL |λ| + _IMAG_ATOL ‖H‖.
# Taking too many is safe (each candidate is checked by evaluating G there; see _certify), so
# the tolerance is generous: a true crossing computed slightly off the axis must not be lost.
_IMAG_RTOL = 1e-5
_IMAG_ATOL = 1e3 * _EPS
# Relative offsets (in units of the pole's damping |Re p|) around each pole's damped
# frequency |Im p| where the grid gets extra points: a peak of width ζω lies among them.
_POLE_OFFSETS = np.array([-3.0, -1.5, -1.0, -0.5, -0.25, -0.1, 0.0, 0.1, 0.25, 0.5, 1.0, 1.5, 3.0])
_POINTS_PER_DECADE = 25
_MIN_LOG_POINTS = 200
_MAX_LOG_POINTS = 1500
_LINEAR_POINTS = 257
_DECADES_BEYOND_POLES = 2.0
_REFINED_MAXIMA = 6
_MAX_ITERATIONS = 100


@dataclass(frozen=True, slots=True)
class HinfNorm:
    """Result of :func:`hinf_norm`.

    Attributes
    ----------
    value:
        Best estimate of ``‖G‖∞``: the certified upper bound, ``math.inf`` if ``A`` is not
        stable.
    lower:
        Largest singular value of ``G`` actually attained at ``peak_frequency`` (a lower bound
        of the norm); ``math.inf`` if ``A`` is not stable.
    upper:
        Upper bound certified by the Hamiltonian test; ``upper / lower - 1 <= rtol``.
    peak_frequency:
        Frequency of ``lower`` in rad/s. Continuous time: in ``[0, inf]`` (``inf`` when the
        supremum is ``sigma_max(D)``, approached at high frequency). Discrete time: the angle
        divided by ``dt``, in ``[0, π/dt]``. For an unstable system, the frequency of its least
        stable mode.
    stable:
        Whether ``A`` is stable (Hurwitz, or Schur for discrete time). The norm of an unstable
        realisation is infinite, even if the unstable modes do not reach the output.
    """

    value: float
    lower: float
    upper: float
    peak_frequency: float
    stable: bool


def hinf_norm(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
    dt: float | None = None,
    *,
    rtol: float = 1e-6,
    cache: BlockCache | None = None,
) -> HinfNorm:
    """H∞ norm of ``G = C (sI - A)⁻¹ B + D`` (or ``z`` for discrete time), with a certificate.

    Parameters
    ----------
    A, B, C, D:
        State-space matrices of shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``. A 1-D
        ``B`` is a column, a 1-D ``C`` a row, a scalar ``D`` a ``(1, 1)`` matrix.
    dt:
        ``None`` for continuous time, else the sample period in seconds.
    rtol:
        Relative gap allowed between the certified upper bound and the attained lower bound.
        Below about 1e-12 it asks for more than double precision resolves.
    cache:
        Blocks already computed by earlier calls (see :class:`BlockCache`), and where this
        call's blocks are kept; ``None`` computes every block.

    Returns
    -------
    HinfNorm
        ``value == upper``; ``lower`` is attained at ``peak_frequency``. For an unstable ``A``
        every bound is ``math.inf`` and ``stable`` is ``False`` (nothing is raised). A
        block-diagonal system (see the module docstring) gets the largest block's ``lower``
        and ``peak_frequency`` and the largest block's ``upper``.

    Raises
    ------
    ConfigError
        If the matrices do not form a system, contain non-finite entries, or ``dt`` or
        ``rtol`` is not a positive number.
    SynthesisError
        If the Hamiltonian iteration does not certify a bound (not seen in practice: each of
        its steps raises the lower bound by at least a factor ``1 + rtol/2``).
    """
    a, b, c, d = checked_system(A, B, C, D)
    check_period(dt)
    if not (isinstance(rtol, int | float) and math.isfinite(rtol) and 0.0 < rtol < 1.0):
        raise ConfigError(f"rtol: expected a number in (0, 1), got {rtol!r}")
    discrete = dt is not None
    to_rad_s = 1.0 / dt if dt is not None else 1.0
    if a.shape[0] == 0 or b.shape[1] == 0 or c.shape[0] == 0:
        gain = sigma_max(d)
        return HinfNorm(gain, gain, gain, 0.0, True)
    norm = cache.norm if cache is not None else _block_norm
    parts = [
        norm(
            a[np.ix_(block.states, block.states)],
            b[np.ix_(block.states, block.inputs)],
            c[np.ix_(block.outputs, block.states)],
            d[np.ix_(block.outputs, block.inputs)],
            discrete=discrete,
            rtol=rtol,
        )
        for block in diagonal_blocks(a, b, c, d)
    ]
    poles = np.concatenate([part.poles for part in parts])
    if not _is_stable(poles, discrete=discrete):
        worst = _least_stable_frequency(poles, discrete=discrete)
        return HinfNorm(math.inf, math.inf, math.inf, worst * to_rad_s, False)
    # G is block-diagonal: its norm is its largest block's, attained where that block peaks.
    best = max(parts, key=lambda part: part.lower)
    upper = max(part.upper for part in parts)
    return HinfNorm(upper, best.lower, upper, best.peak * to_rad_s, True)


@dataclass(frozen=True, slots=True)
class _BlockNorm:
    """Poles and norm bounds of one diagonal block (frequency in rad/s, or rad/sample)."""

    poles: ComplexArray
    upper: float
    lower: float
    peak: float


class BlockCache:
    """Norms of diagonal blocks already computed, for :func:`hinf_norm` calls that share blocks.

    The closed loops of the gateways that monitor one agent contain that agent's block bit for
    bit (all-to-all: N gateways, N² blocks, N distinct ones). A block is looked up by a digest
    of its exact matrices and of the options, so a hit is the same input as the computation it
    replaces. A cache lives as long as its owner keeps it (one design run, say).
    """

    __slots__ = ("_norms",)

    def __init__(self) -> None:
        self._norms: dict[bytes, _BlockNorm] = {}

    def __len__(self) -> int:
        return len(self._norms)

    def norm(
        self,
        a: FloatArray,
        b: FloatArray,
        c: FloatArray,
        d: FloatArray,
        *,
        discrete: bool,
        rtol: float,
    ) -> _BlockNorm:
        """:func:`_block_norm`, computed once per distinct block."""
        digest = hashlib.blake2b(repr((a.shape, b.shape, c.shape, discrete, rtol)).encode())
        for matrix in (a, b, c, d):
            digest.update(np.ascontiguousarray(matrix).tobytes())
        key = digest.digest()
        known = self._norms.get(key)
        if known is None:
            known = self._norms[key] = _block_norm(a, b, c, d, discrete=discrete, rtol=rtol)
        return known


def _block_norm(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, *, discrete: bool, rtol: float
) -> _BlockNorm:
    """One block through the module's steps: its poles, and its norm bounds if it is stable."""
    if a.shape[0] == 0:
        # A part of D alone: a constant gain, at every frequency.
        gain = sigma_max(d)
        return _BlockNorm(np.zeros(0, dtype=np.complex128), gain, gain, 0.0)
    plant = balanced(a, b, c, d, discrete=discrete)
    poles = np.asarray(np.linalg.eigvals(plant.A), dtype=np.complex128)
    if b.shape[1] == 0 or c.shape[0] == 0 or not _is_stable(poles, discrete=discrete):
        # No input or no output: G of the block is zero, its poles still count for stability.
        return _BlockNorm(poles, 0.0, 0.0, 0.0)
    lower, peak = _grid_peak(plant, poles)
    if lower == 0.0:
        # G vanishes at hundreds of points, more than twice its degree: G is identically zero.
        return _BlockNorm(poles, 0.0, 0.0, 0.0)
    upper, lower, peak = _certify(plant, poles, lower, peak, rtol)
    return _BlockNorm(poles, upper, lower, peak)


def spectral_radius(A: ArrayLike) -> float:
    """Largest eigenvalue modulus of the square matrix ``A`` (0 for an empty matrix).

    The eigenvalues are computed after a diagonal balancing similarity, which keeps them
    accurate for the badly scaled models of the rig.
    """
    return float(np.max(np.abs(_eigenvalues(A)), initial=0.0))


def spectral_abscissa(A: ArrayLike) -> float:
    """Largest real part of the eigenvalues of the square matrix ``A`` (``-inf`` if empty)."""
    return float(np.max(_eigenvalues(A).real, initial=-math.inf))


def _eigenvalues(A: ArrayLike) -> ComplexArray:
    a = checked_matrix("A", A)
    if a.shape[0] != a.shape[1]:
        raise ConfigError(f"A: expected a square matrix, got {a.shape[0]}x{a.shape[1]}")
    if a.size == 0:
        return np.zeros(0, dtype=np.complex128)
    none = np.zeros((a.shape[0], 0))
    # The spectrum of a block-diagonal matrix is the union of its blocks' (diagonal_blocks).
    parts = []
    for block in diagonal_blocks(a, none, none.T, np.zeros((0, 0))):
        part = a[np.ix_(block.states, block.states)]
        part = sla.matrix_balance(part, permute=False)[0]
        parts.append(np.asarray(np.linalg.eigvals(part), dtype=np.complex128))
    return np.concatenate(parts)


# --- stability ------------------------------------------------------------------------------


def _is_stable(poles: ComplexArray, *, discrete: bool) -> bool:
    if discrete:
        return bool(np.all(np.abs(poles) < 1.0))
    return bool(np.all(poles.real < 0.0))


def _least_stable_frequency(poles: ComplexArray, *, discrete: bool) -> float:
    """Frequency (rad/s, or rad/sample) of the pole farthest into the unstable region."""
    if discrete:
        worst = poles[int(np.argmax(np.abs(poles)))]
        return abs(float(np.angle(worst)))
    return abs(float(poles[int(np.argmax(poles.real))].imag))


# --- frequency grid -------------------------------------------------------------------------


def _grid(poles: ComplexArray, *, discrete: bool) -> FloatArray:
    """Frequencies (rad/s, or rad/sample in ``[0, π]``) where ``G`` is first evaluated.

    Poles are taken in the ``s`` domain (``log z`` for discrete time). Around each pole the
    grid has points at its damped frequency ``|Im p|`` offset by multiples of ``|Re p|``: the
    resonance of a pole with damping ratio ζ has a width of about ζω, which a log grid misses.
    """
    s_poles = np.log(poles[poles != 0]) if discrete else poles
    s_poles = s_poles[np.isfinite(s_poles)]
    magnitude = np.abs(s_poles)
    magnitude = magnitude[magnitude > 0]
    top = math.pi if discrete else math.inf
    low = float(np.min(magnitude)) if magnitude.size else 1.0
    high = float(np.max(magnitude)) if magnitude.size else 1.0
    if discrete:
        high = math.pi
        low = min(low, high)
        start, stop = math.log10(low) - _DECADES_BEYOND_POLES, math.log10(high)
    else:
        start = math.log10(low) - _DECADES_BEYOND_POLES
        stop = math.log10(high) + _DECADES_BEYOND_POLES
    count = int(np.clip(_POINTS_PER_DECADE * (stop - start), _MIN_LOG_POINTS, _MAX_LOG_POINTS))
    parts = [np.array([0.0]), np.logspace(start, stop, count)]
    if discrete:
        parts.append(np.linspace(0.0, math.pi, _LINEAR_POINTS))
    damped = np.abs(s_poles.imag)
    damping = np.abs(s_poles.real)
    parts.append((damped[:, None] + damping[:, None] * _POLE_OFFSETS[None, :]).ravel())
    zeta = damping / np.maximum(np.abs(s_poles), np.finfo(np.float64).tiny)
    # The peak of a second-order section sits at ω_n sqrt(1 - 2ζ²), below ω_n and ω_d.
    parts.append(np.abs(s_poles) * np.sqrt(np.abs(1.0 - 2.0 * zeta**2)))
    grid = np.concatenate(parts)
    grid = grid[(grid >= 0.0) & (grid <= top)]
    return np.unique(grid)


def _grid_peak(plant: Plant, poles: ComplexArray) -> tuple[float, float]:
    """Largest singular value on the grid, refined around the best local maxima."""
    w = _grid(poles, discrete=plant.discrete)
    s = plant.sigma(w)
    best_w, best_s = float(w[int(np.argmax(s))]), float(np.max(s))
    if not plant.discrete:
        at_infinity = sigma_max(plant.D)
        if at_infinity > best_s:
            best_w, best_s = math.inf, at_infinity
    left = np.concatenate([[-np.inf], s[:-1]])
    right = np.concatenate([s[1:], [-np.inf]])
    maxima = np.flatnonzero((s >= left) & (s >= right) & (s > 0))
    maxima = maxima[np.argsort(s[maxima])[::-1][:_REFINED_MAXIMA]]
    for i in maxima.tolist():
        lo, hi = float(w[max(i - 1, 0)]), float(w[min(i + 1, w.size - 1)])
        cand_w, cand_s = _maximise(plant, lo, hi, float(w[i]), float(s[i]))
        if cand_s > best_s:
            best_w, best_s = cand_w, cand_s
    return best_s, best_w


def _maximise(plant: Plant, lo: float, hi: float, w0: float, s0: float) -> tuple[float, float]:
    """Local maximum of ``sigma_max(G)`` on ``[lo, hi]``; ``(w0, s0)`` if none is better."""
    if not (hi > lo and math.isfinite(hi)):
        return w0, s0
    result = minimize_scalar(
        lambda w: -plant.sigma_at(float(w)),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12 * (hi - lo)},
    )
    w = float(result.x)
    s = plant.sigma_at(w)
    # Only a gain above rounding moves the peak (a flat maximum at 0 stays at 0).
    return (w, s) if s > s0 * (1.0 + 8.0 * _EPS) else (w0, s0)


# --- Hamiltonian certificate ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Hamiltonian:
    """Continuous-time realisation whose imaginary axis maps onto the plant's frequencies.

    ``kind`` is ``"identity"`` (continuous plant, ``w = nu``), ``"bilinear"``
    (``θ = 2 atan nu``) or ``"flipped"`` (bilinear transform of ``G(-z)``, ``θ = π - 2 atan nu``).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    kind: Literal["identity", "bilinear", "flipped"]

    @staticmethod
    def of(plant: Plant, poles: ComplexArray) -> _Hamiltonian:
        if not plant.discrete:
            return _Hamiltonian(plant.A, plant.B, plant.C, plant.D, "identity")
        flipped = bool(np.min(np.abs(poles + 1.0)) < np.min(np.abs(poles - 1.0)))
        sign = -1.0 if flipped else 1.0
        a, c = sign * plant.A, sign * plant.C
        n = a.shape[0]
        # z = (1 + s)/(1 - s): A_c = (I + A)⁻¹(A - I), B_c = √2 (I + A)⁻¹ B,
        # C_c = √2 C (I + A)⁻¹, D_c = D - C (I + A)⁻¹ B.
        shifted = np.eye(n) + a
        x = np.asarray(
            np.linalg.solve(shifted, np.hstack([a - np.eye(n), plant.B])), dtype=np.float64
        )
        c_m = np.asarray(np.linalg.solve(shifted.T, c.T).T, dtype=np.float64)
        continuous = balanced(
            x[:, :n],
            math.sqrt(2.0) * x[:, n:],
            math.sqrt(2.0) * c_m,
            plant.D - c @ x[:, n:],
            discrete=False,
        )
        return _Hamiltonian(
            continuous.A,
            continuous.B,
            continuous.C,
            continuous.D,
            "flipped" if flipped else "bilinear",
        )

    def crossings(self, gamma: float) -> FloatArray:
        """Plant frequencies where ``gamma`` may be a singular value of ``G`` (sorted, unique).

        ``H(gamma)`` is that of the system scaled to ``G/gamma`` (``B/√gamma``, ``C/√gamma``,
        ``D/gamma``), with ``R = I - DᵀD``, ``S = I - DDᵀ`` and ``F = A + B R⁻¹ Dᵀ C``::

            H = [[F, B R⁻¹ Bᵀ], [-Cᵀ S⁻¹ C, -Fᵀ]]
        """
        root = math.sqrt(gamma)
        b, c, d = self.B / root, self.C / root, self.D / gamma
        m, p = d.shape[1], d.shape[0]
        if sigma_max(d) >= 1.0:
            # gamma <= sigma_max(D_c): not an upper bound; the crossing is at nu = ∞.
            return np.array([self._to_plant(np.array([math.inf]))[0]])
        r = np.eye(m) - d.T @ d
        s = np.eye(p) - d @ d.T
        r_inv = sla.solve(r, np.hstack([d.T @ c, b.T]), assume_a="pos")
        f = self.A + b @ r_inv[:, : self.A.shape[0]]
        h = np.block(
            [
                [f, b @ r_inv[:, self.A.shape[0] :]],
                [-c.T @ sla.solve(s, c, assume_a="pos"), -f.T],
            ]
        )
        h = sla.matrix_balance(h, permute=False)[0]
        eigenvalues = np.linalg.eigvals(h)
        scale = float(np.linalg.norm(h, 1))
        near = np.abs(eigenvalues.real) <= _IMAG_RTOL * np.abs(eigenvalues) + _IMAG_ATOL * scale
        nu = np.abs(eigenvalues[near].imag)
        return np.unique(self._to_plant(nu))

    def _to_plant(self, nu: FloatArray) -> FloatArray:
        if self.kind == "identity":
            return nu
        theta = 2.0 * np.arctan(nu)
        return np.asarray(math.pi - theta if self.kind == "flipped" else theta, dtype=np.float64)


def _certify(
    plant: Plant, poles: ComplexArray, lower: float, peak: float, rtol: float
) -> tuple[float, float, float]:
    """Bruinsma-Steinbuch iteration from the grid's lower bound; ``(upper, lower, peak)``.

    With ``gamma = (1 + rtol/2) · lower``: the frequencies where ``sigma_max(G) > gamma`` form
    intervals whose ends are imaginary eigenvalues of ``H(gamma)``. If ``sigma_max(G) < gamma``
    at every candidate and at the midpoint between consecutive candidates, no such interval
    exists (surplus candidates from the generous tolerance only split intervals), and ``gamma``
    is certified. Otherwise the best point, refined between its neighbours, is the new lower
    bound. Frequency 0 and the end of
    the range (∞, or π) are on the grid, so no interval reaches past the outer candidates.
    """
    hamiltonian = _Hamiltonian.of(plant, poles)
    for _ in range(_MAX_ITERATIONS):
        gamma = lower * (1.0 + 0.5 * rtol)
        crossing = hamiltonian.crossings(gamma)
        if crossing.size == 0:
            return gamma, lower, peak
        points = np.unique(np.concatenate([crossing, 0.5 * (crossing[:-1] + crossing[1:])]))
        values = plant.sigma(points)
        order = np.argsort(values)[::-1]
        if values[order[0]] > lower:
            lower, peak = float(values[order[0]]), float(points[order[0]])
        if values[order[0]] < gamma:
            return gamma, lower, peak
        for i in order[:_REFINED_MAXIMA].tolist():
            if values[i] < gamma:
                break
            lo, hi = float(points[max(i - 1, 0)]), float(points[min(i + 1, points.size - 1)])
            cand_w, cand_s = _maximise(plant, lo, hi, float(points[i]), float(values[i]))
            if cand_s > lower:
                lower, peak = cand_s, cand_w
    raise SynthesisError(
        f"hinf_norm: the Hamiltonian test did not certify a bound in {_MAX_ITERATIONS} steps"
        f" (lower bound {lower:.9g} at frequency {peak:.9g})"
    )
