"""H∞ norms of :mod:`gateway.synthesis.hinf` against answers known independently of the module.

Every expected value is a closed form, a brute-force grid evaluated here with numpy, or
python-control's SLICOT AB13DD; none comes from the module's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.synthesis import hinf
from gateway.synthesis.hinf import (
    HinfNorm,
    frequency_response,
    hinf_norm,
    spectral_abscissa,
    spectral_radius,
)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

RTOL = 1e-6


def assert_brackets(result: HinfNorm, exact: float, rtol: float = RTOL) -> None:
    """``lower <= exact <= upper`` up to rounding, and the gap within ``rtol``."""
    assert result.stable
    assert result.value == result.upper
    assert result.upper / result.lower - 1.0 <= rtol
    assert result.lower <= exact * (1.0 + 1e-12)
    assert result.upper >= exact * (1.0 - 1e-12)


def second_order(
    zeta: float, omega_n: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``ω_n² / (s² + 2 ζ ω_n s + ω_n²)`` in controllable canonical form."""
    a = np.array([[0.0, 1.0], [-(omega_n**2), -2.0 * zeta * omega_n]])
    b = np.array([[0.0], [omega_n**2]])
    c = np.array([[1.0, 0.0]])
    d = np.zeros((1, 1))
    return a, b, c, d


def resonance(zeta: float, omega_n: float) -> tuple[float, float]:
    """Closed-form peak gain and peak frequency of :func:`second_order` (ζ < 1/√2)."""
    return 1.0 / (2.0 * zeta * math.sqrt(1.0 - zeta**2)), omega_n * math.sqrt(1.0 - 2.0 * zeta**2)


def second_order_gain(zeta: float, omega_n: float, omega: FloatArray) -> FloatArray:
    s = 1j * omega
    return np.asarray(np.abs(omega_n**2 / (s**2 + 2.0 * zeta * omega_n * s + omega_n**2)))


# --- continuous time --------------------------------------------------------------------------


def test_first_order_continuous_peaks_at_dc() -> None:
    a = 2.5
    result = hinf_norm([[-a]], [[1.0]], [[1.0]], [[0.0]])
    assert_brackets(result, 1.0 / a)
    assert result.peak_frequency == 0.0


def test_lightly_damped_resonance_that_a_coarse_grid_misses() -> None:
    zeta, omega_n = 0.01, 3.7
    peak, peak_frequency = resonance(zeta, omega_n)
    coarse = second_order_gain(zeta, omega_n, np.logspace(-2, 3, 100))
    assert coarse.max() < 0.8 * peak  # the test would prove nothing if a coarse grid sufficed
    result = hinf_norm(*second_order(zeta, omega_n))
    assert_brackets(result, peak)
    assert result.peak_frequency == pytest.approx(peak_frequency, rel=1e-6)


def test_hamiltonian_iteration_alone_finds_the_resonance(monkeypatch: pytest.MonkeyPatch) -> None:
    # With a grid of two points the lower bound starts at the DC gain, 1; the certificate must
    # climb to the resonance by itself.
    monkeypatch.setattr(hinf, "_grid", lambda poles, *, discrete: np.array([0.0, 1.0]))
    zeta, omega_n = 0.001, 12.0
    peak, peak_frequency = resonance(zeta, omega_n)
    result = hinf_norm(*second_order(zeta, omega_n))
    assert_brackets(result, peak)
    assert result.peak_frequency == pytest.approx(peak_frequency, rel=1e-6)


def test_tight_tolerance_is_met() -> None:
    zeta, omega_n = 0.02, 0.3
    peak, _ = resonance(zeta, omega_n)
    result = hinf_norm(*second_order(zeta, omega_n), rtol=1e-10)
    assert_brackets(result, peak, rtol=1e-10)


def test_supremum_at_infinite_frequency() -> None:
    # G = 2 - 1/(s + 1): |G| rises from 1 at DC towards 2.
    result = hinf_norm([[-1.0]], [[1.0]], [[-1.0]], [[2.0]])
    assert_brackets(result, 2.0)
    assert result.peak_frequency == math.inf


def test_static_mimo_gain_is_its_largest_singular_value() -> None:
    d = np.array([[1.0, -2.0, 0.5], [3.0, 4.0, -1.0]])
    expected = float(np.linalg.svd(d, compute_uv=False)[0])
    for dt in (None, 0.01):
        result = hinf_norm(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((2, 0)), d, dt)
        assert result.value == pytest.approx(expected, rel=1e-14)
        assert result.lower == pytest.approx(expected, rel=1e-14)


def test_mimo_direct_feedthrough_with_a_decoupled_stable_state() -> None:
    # A state that nothing reaches leaves G = D at every frequency.
    d = np.array([[0.3, 2.0], [-1.0, 0.7]])
    expected = float(np.linalg.svd(d, compute_uv=False)[0])
    result = hinf_norm([[-3.0]], np.zeros((1, 2)), np.zeros((2, 1)), d)
    assert result.value == pytest.approx(expected, rel=RTOL)
    assert result.lower == pytest.approx(expected, rel=1e-14)


def test_badly_scaled_similarity_leaves_the_norm_unchanged() -> None:
    # Second-order resonance plus a third state driven by it but not observed, so the transfer
    # function stays the closed form; mixed by a rotation, then scaled by 1e-9 .. 1e9.
    zeta, omega_n = 0.05, 20.0
    a2, b2, c2, _ = second_order(zeta, omega_n)
    a = np.zeros((3, 3))
    a[:2, :2] = a2
    a[2, 0], a[2, 2] = 1.0, -5.0
    b = np.vstack([b2, [[0.0]]])
    c = np.hstack([c2, [[0.0]]])
    angle = 0.7
    rotation = np.array(
        [
            [math.cos(angle), -math.sin(angle), 0.0],
            [math.sin(angle), math.cos(angle), 0.0],
            [0.0, 0.0, 1.0],
        ]
    ) @ np.array([[1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.8, 0.6]])
    t = rotation @ np.diag([1e-9, 1.0, 1e9])
    t_inv = np.linalg.inv(t)
    a_s, b_s, c_s = t_inv @ a @ t, t_inv @ b, c @ t
    magnitudes = np.abs(np.concatenate([a_s.ravel(), b_s.ravel(), c_s.ravel()]))
    assert magnitudes.max() / magnitudes[magnitudes > 0].min() > 1e20
    peak, peak_frequency = resonance(zeta, omega_n)
    result = hinf_norm(a_s, b_s, c_s, np.zeros((1, 1)))
    assert_brackets(result, peak)
    assert result.peak_frequency == pytest.approx(peak_frequency, rel=1e-6)


def test_cancelling_channel_has_a_rounding_level_norm() -> None:
    # Two copies of one system (the second in other coordinates) subtracted: G = 0 exactly,
    # and only rounding remains. The iteration must end, with a bound at rounding level.
    rng = np.random.default_rng(7)
    n = 4
    a1 = rng.standard_normal((n, n)) - 4.0 * np.eye(n)
    b1, c1 = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    t = rng.standard_normal((n, n))
    t_inv = np.linalg.inv(t)
    a = np.block([[a1, np.zeros((n, n))], [np.zeros((n, n)), t @ a1 @ t_inv]])
    b = np.vstack([b1, t @ b1])
    c = np.hstack([c1, -c1 @ t_inv])
    result = hinf_norm(a, b, c, np.zeros((2, 2)))
    assert result.stable
    assert result.value < 1e-10


# --- discrete time ----------------------------------------------------------------------------


def test_discrete_first_order_low_pass_peaks_at_dc() -> None:
    a, dt = 0.8, 0.01
    result = hinf_norm([[a]], [[1.0 - a]], [[1.0]], [[0.0]], dt)
    assert_brackets(result, 1.0)
    assert result.peak_frequency == 0.0


def test_discrete_pole_near_minus_one_peaks_at_nyquist() -> None:
    a, b, dt = 0.6, 0.3, 0.002
    result = hinf_norm([[-a]], [[b]], [[1.0]], [[0.0]], dt)
    assert_brackets(result, b / (1.0 - a))
    assert result.peak_frequency == pytest.approx(math.pi / dt, rel=1e-9)


def brute_force_peak(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, count: int
) -> float:
    """Largest singular value on ``count`` angles in ``[0, π]``, by eigen-decomposition.

    ``G(z) = D + C V diag(1/(z - λ)) V⁻¹ B`` for a diagonalisable ``A``; ``sigma_max`` of each 3x2
    matrix from the closed-form eigenvalues of the 2x2 ``GᴴG``.
    """
    eigenvalues, v = np.linalg.eig(a)
    left = c @ v
    right = np.linalg.solve(v, b)
    best = 0.0
    for theta in np.array_split(np.linspace(0.0, math.pi, count), 20):
        weights = 1.0 / (np.exp(1j * theta)[:, None] - eigenvalues[None, :])
        g = d + np.einsum("pi,ki,im->kpm", left, weights, right)
        gram = np.einsum("kpi,kpj->kij", g.conj(), g)
        trace = (gram[:, 0, 0] + gram[:, 1, 1]).real
        det = (gram[:, 0, 0] * gram[:, 1, 1] - gram[:, 0, 1] * gram[:, 1, 0]).real
        largest = 0.5 * (trace + np.sqrt(np.maximum(trace**2 - 4.0 * det, 0.0)))
        best = max(best, float(np.sqrt(largest.max())))
    return best


def test_random_mimo_discrete_against_a_million_point_grid() -> None:
    rng = np.random.default_rng(2024)
    n, m, p = 6, 2, 3
    a = rng.standard_normal((n, n))
    a *= 0.9 / np.max(np.abs(np.linalg.eigvals(a)))
    b, c = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    d = 0.2 * rng.standard_normal((p, m))
    expected = brute_force_peak(a, b, c, d, 1_000_000)
    result = hinf_norm(a, b, c, d, 0.001)
    assert result.value == pytest.approx(expected, rel=1e-4)
    assert result.upper >= expected * (1.0 - 1e-12)
    assert 0.0 <= result.peak_frequency <= math.pi / 0.001


# --- unstable systems -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("a", "dt"),
    [
        ([[0.5, 0.0], [0.0, -1.0]], None),
        ([[0.0, 1.0], [0.0, 0.0]], None),  # double integrator: poles on the axis
        ([[0.0, -1.1], [1.1, 0.0]], 0.5),
        ([[1.0, 0.0], [0.0, 0.2]], 0.5),  # pole on the unit circle
    ],
)
def test_unstable_system_has_infinite_norm(a: list[list[float]], dt: float | None) -> None:
    result = hinf_norm(a, np.eye(2), np.eye(2), np.zeros((2, 2)), dt)
    assert not result.stable
    assert result.value == math.inf
    assert result.upper == math.inf
    assert result.lower == math.inf


# --- python-control / SLICOT cross-check ------------------------------------------------------


@pytest.mark.parametrize("dt", [None, 0.01])
def test_against_slicot_ab13dd(dt: float | None) -> None:
    # python-control and slycot are declared test dependencies: a missing one is an error.
    import control
    import slycot  # noqa: F401  (control.norm uses SLICOT AB13DD through it)

    rng = np.random.default_rng(11)
    for _ in range(10):
        n, m, p = (int(k) for k in rng.integers(1, 9, size=3))
        a = rng.standard_normal((n, n))
        if dt is None:
            a -= (np.max(np.linalg.eigvals(a).real) + rng.uniform(0.01, 1.0)) * np.eye(n)
        else:
            a *= rng.uniform(0.5, 0.99) / np.max(np.abs(np.linalg.eigvals(a)))
        b, c = rng.standard_normal((n, m)), rng.standard_normal((p, n))
        d = 0.3 * rng.standard_normal((p, m))
        system = control.ss(a, b, c, d, 0 if dt is None else dt)
        expected = float(control.norm(system, "inf", tol=1e-10, method="slycot"))
        result = hinf_norm(a, b, c, d, dt)
        assert result.lower <= expected * (1.0 + 1e-8)
        assert result.upper >= expected * (1.0 - 1e-8)


# --- frequency response and spectra -----------------------------------------------------------


def test_frequency_response_matches_closed_forms() -> None:
    omega = np.array([0.0, 0.5, 3.0, math.inf])
    g = frequency_response([[-2.0]], [[1.0]], [[3.0]], [[0.5]], omega)
    assert g.shape == (4, 1, 1)
    expected = 0.5 + 3.0 / (1j * omega[:3] + 2.0)
    np.testing.assert_allclose(g[:3, 0, 0], expected, rtol=1e-14)
    assert g[3, 0, 0] == 0.5
    dt = 0.1
    gd = frequency_response([[0.4]], [[1.0]], [[1.0]], [[0.0]], omega[:3], dt)
    np.testing.assert_allclose(gd[:, 0, 0], 1.0 / (np.exp(1j * omega[:3] * dt) - 0.4), rtol=1e-14)


def test_frequency_response_mimo_shape() -> None:
    a = np.diag([-1.0, -2.0, -3.0])
    g = frequency_response(a, np.ones((3, 2)), np.ones((4, 3)), np.zeros((4, 2)), [1.0, 2.0])
    assert g.shape == (2, 4, 2)
    expected = sum(1.0 / (1j * np.array([1.0, 2.0]) + k) for k in (1.0, 2.0, 3.0))
    np.testing.assert_allclose(g[:, 2, 1], expected, rtol=1e-14)


def test_spectral_radius_and_abscissa_of_badly_scaled_triangular_matrices() -> None:
    assert spectral_abscissa([[-1.0, 3e15], [0.0, -2.0]]) == pytest.approx(-1.0, rel=1e-12)
    assert spectral_radius([[0.5, 3e15], [0.0, -0.9]]) == pytest.approx(0.9, rel=1e-12)
    assert spectral_radius(np.zeros((0, 0))) == 0.0
    assert spectral_abscissa(np.zeros((0, 0))) == -math.inf


# --- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        (([[1.0, 2.0]], [[1.0]], [[1.0]], [[0.0]]), {}, "A: expected a square matrix"),
        (([[-1.0]], [[1.0], [2.0]], [[1.0]], [[0.0]]), {}, "B: expected 1 rows"),
        (([[-1.0]], [[1.0]], [[1.0, 2.0]], [[0.0]]), {}, "C: expected 1 columns"),
        (([[-1.0]], [[1.0]], [[1.0]], [[0.0, 1.0]]), {}, "D: expected shape 1x1"),
        (([[math.nan]], [[1.0]], [[1.0]], [[0.0]]), {}, "A: expected finite numbers"),
        (([[-1.0]], [[1.0]], [[1.0]], [[0.0]], 0.0), {}, "dt: expected None or a positive"),
        (([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), {"rtol": 0.0}, "rtol: expected a number"),
    ],
)
def test_bad_input_is_a_config_error(
    args: tuple[object, ...], kwargs: dict[str, float], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        hinf_norm(*args, **kwargs)  # type: ignore[arg-type]
