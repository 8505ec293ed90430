"""State-space systems checked, balanced and evaluated on the imaginary axis or unit circle.

The evaluation half of :mod:`gateway.synthesis.hinf`: the input checks its public functions
share, the balanced realisation every computation runs on, and ``G`` at a set of frequencies
(:func:`frequency_response`, and the largest singular value the norm's grid and certificate
maximise).

The agents' matrices span 1e-5 .. 3e15, so ``G`` is evaluated on the system scaled by a diagonal
state similarity (``scipy.linalg.matrix_balance`` of ``[[A, |B|1], [1ᵀ|C|, 0]]``, powers of
two, no permutation); the transfer function does not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gateway.errors import ConfigError
from gateway.model.lti import balancing_scale

# The rest is shared with gateway.synthesis.hinf only; the public names are imported from there.
__all__ = ["frequency_response"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

_CHUNK = 256


@dataclass(frozen=True, slots=True)
class Plant:
    """A balanced realisation, evaluated on the imaginary axis (``s = jw``) or unit circle."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    discrete: bool

    def sigma(self, w: FloatArray) -> FloatArray:
        """Largest singular value of ``G`` at frequencies ``w`` (rad/s, or rad/sample)."""
        if self.B.shape[1] == 0 or self.C.shape[0] == 0:
            return np.zeros(w.shape)
        g = response(self.A, self.B, self.C, self.D, evaluation_points(w, discrete=self.discrete))
        return np.asarray(np.linalg.norm(g, ord=2, axis=(1, 2)), dtype=np.float64)

    def sigma_at(self, w: float) -> float:
        """Largest singular value of ``G`` at the one frequency ``w``."""
        return float(self.sigma(np.array([w]))[0])


def frequency_response(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
    omega: ArrayLike,
    dt: float | None = None,
) -> ComplexArray:
    """``G(jω) = C (jωI - A)⁻¹ B + D``, or ``G(e^{jω dt})`` for discrete time.

    Parameters
    ----------
    A, B, C, D:
        State-space matrices, as for :func:`~gateway.synthesis.hinf.hinf_norm`.
    omega:
        Frequencies in rad/s (a scalar or 1-D array). For continuous time ``±inf`` gives ``D``.
    dt:
        ``None`` for continuous time, else the sample period in seconds.

    Returns
    -------
    numpy.ndarray
        Complex array of shape ``(len(omega), p, m)``.

    Raises
    ------
    ConfigError
        If the matrices do not form a system, or ``omega`` or ``dt`` is invalid.
    numpy.linalg.LinAlgError
        If a frequency is exactly a pole of the realisation.
    """
    a, b, c, d = checked_system(A, B, C, D)
    check_period(dt)
    w = np.atleast_1d(np.asarray(omega, dtype=np.float64))
    if w.ndim != 1 or np.any(np.isnan(w)) or (dt is not None and not np.all(np.isfinite(w))):
        raise ConfigError(f"omega: expected a 1-D array of frequencies in rad/s, got {omega!r}")
    discrete = dt is not None
    angle = w * dt if dt is not None else w
    if a.shape[0] == 0:
        return np.broadcast_to(d.astype(np.complex128), (w.size, *d.shape)).copy()
    plant = balanced(a, b, c, d, discrete=discrete)
    return response(plant.A, plant.B, plant.C, plant.D, evaluation_points(angle, discrete=discrete))


# --- input checks -------------------------------------------------------------------------


def checked_system(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``A, B, C, D`` as float matrices whose shapes form a system (else :class:`ConfigError`)."""
    a = checked_matrix("A", A)
    b = checked_matrix("B", B, vector="column")
    c = checked_matrix("C", C, vector="row")
    d = checked_matrix("D", D)
    n = a.shape[0]
    if a.shape != (n, n):
        raise ConfigError(f"A: expected a square matrix, got {a.shape[0]}x{a.shape[1]}")
    if b.shape[0] != n:
        raise ConfigError(f"B: expected {n} rows (the states of A), got {b.shape[0]}")
    if c.shape[1] != n:
        raise ConfigError(f"C: expected {n} columns (the states of A), got {c.shape[1]}")
    want = (c.shape[0], b.shape[1])
    if d.shape != want:
        raise ConfigError(
            f"D: expected shape {want[0]}x{want[1]} (outputs of C x inputs of B),"
            f" got {d.shape[0]}x{d.shape[1]}"
        )
    return a, b, c, d


def checked_matrix(name: str, value: ArrayLike, vector: str = "") -> FloatArray:
    """``value`` as a finite 2-D float matrix; a 1-D one is a ``vector`` (column or row)."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: expected a matrix of real numbers, got {value!r}") from exc
    if array.ndim == 0:
        array = array.reshape(1, 1)
    elif array.ndim == 1:
        array = array.reshape(-1, 1) if vector == "column" else array.reshape(1, -1)
    if array.ndim != 2:
        raise ConfigError(f"{name}: expected a 2-D matrix, got {array.ndim} dimensions")
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{name}: expected finite numbers, got {array.tolist()!r}")
    return array


def check_period(dt: float | None) -> None:
    """Refuse a sample period that is neither ``None`` (continuous) nor positive."""
    if dt is not None and not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt: expected None or a positive sample period in seconds, got {dt!r}")


# --- scaling and evaluation ---------------------------------------------------------------


def balanced(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, *, discrete: bool
) -> Plant:
    """Scale the states by ``T = diag(s)`` (powers of two): ``(T⁻¹AT, T⁻¹B, CT, D)``.

    ``s`` balances ``[[A, |B| 1], [1ᵀ |C|, 0]]`` and is divided by the factor of the extra
    row/column, so the inputs and outputs count in the balance but are not scaled themselves.
    """
    s = balancing_scale(a, b, c)
    return Plant(
        A=a * (1.0 / s)[:, None] * s[None, :],
        B=b / s[:, None],
        C=c * s[None, :],
        D=d,
        discrete=discrete,
    )


def evaluation_points(w: FloatArray, *, discrete: bool) -> ComplexArray:
    """``jw`` (``j∞`` for an infinite ``w``), or ``e^{jw}`` for discrete time."""
    if discrete:
        return np.asarray(np.exp(1j * w), dtype=np.complex128)
    points = np.full(w.shape, np.inf, dtype=np.complex128)  # s = j∞ evaluates to D
    finite = np.isfinite(w)
    points[finite] = 1j * w[finite]
    return points


def response(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, points: ComplexArray
) -> ComplexArray:
    """``C (λI - A)⁻¹ B + D`` at each point ``λ`` (an infinite point gives ``D``)."""
    n = a.shape[0]
    out = np.empty((points.size, *d.shape), dtype=np.complex128)
    out[...] = d
    finite = np.flatnonzero(np.isfinite(points))
    for start in range(0, finite.size, _CHUNK):
        index = finite[start : start + _CHUNK]
        pencil = np.empty((index.size, n, n), dtype=np.complex128)
        pencil[...] = -a
        pencil.reshape(index.size, n * n)[:, :: n + 1] += points[index, None]
        x = np.linalg.solve(pencil, np.broadcast_to(b, (index.size, *b.shape)))
        out[index] += c @ x
    return out


def sigma_max(m: FloatArray) -> float:
    """Largest singular value of ``m`` (0 for an empty matrix)."""
    return float(np.linalg.norm(m, ord=2)) if m.size else 0.0
