"""A sequential test on the whitened residual: a bank of two-sided CUSUMs, beside the threshold
and persistence of :mod:`gateway.fdi.decision`.

The residual of a fault-free run is coloured noise (the filter's response to band-limited
disturbances): its neighbouring cycles are almost equal, so a threshold on ``r`` sees one
sample's worth of evidence where a hundred cycles of a small shift hold a hundred. The test
here first *whitens* the residual with an autoregressive model fitted on fault-free runs,

    ``e_k = ((r_k - mean) - sum_i a_i (r_{k-1-i} - mean)) / sigma``,

which is white, unit-variance and Gaussian on those runs (kurtosis 3.00 measured on the
paper's system), and then runs Page's CUSUM for a change of the mean of ``e`` by ``±theta``:

    ``g_k = max(0, g_{k-1} + theta (±e_k) - theta² / 2)``,

the log-likelihood ratio of the change against no change, maximised over the change time. A
change of unknown size is covered by a *bank* of CUSUMs tuned for several sizes: the
statistic is the largest of them (each is in nats, so they compare), which approaches the
generalised likelihood ratio test over the sizes between.

A CUSUM tests for a change of the *mean*: an oscillation has none. Beside the CUSUMs the test
keeps a bank of :class:`Resonators`, one complex one-pole filter of ``e`` per frequency
(1 to 10 Hz by default), whose normalised power is about the log-likelihood ratio of a
sinusoid of unknown amplitude and phase at that frequency over the last time constant; the
statistic is the largest of the CUSUMs and the resonators, all in nats.

A shift ``s`` of the residual (a step fault, once the filter has settled) is a shift
``theta = s (1 - sum_i a_i) / sigma`` of ``e``: :attr:`Whitening.gain`. The bank is tuned in
residual units and converted per component with this gain.

:func:`lorden_delay` is the bound no test can beat: among the tests whose mean time to a
false alarm is at least ``gamma`` cycles, the worst-case mean delay to detect a change of
Kullback-Leibler information ``I`` per cycle is at least ``ln(gamma) / I`` as ``gamma``
grows (Lorden 1971); for a Gaussian shift ``theta``, ``I = theta² / 2``. The CUSUM tuned for
``theta`` reaches it.

No I/O: numpy only. :func:`cusum_statistic` (offline, vectorised over runs) and
:class:`SequentialTest` (one cycle at a time, what a gateway runs) give the same values.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.fdi.filter import ResidualFilter
from gateway.model.agents import FloatArray
from gateway.model.lti import DiscreteAgent
from gateway.model.topology import relative_output_map
from gateway.synthesis.design import FilterDesign, frozen

DEFAULT_ORDER = 8  # autoregressive order of the whitening (docs/decision.md: why 8)
DEFAULT_SHIFTS = (0.01, 0.03, 0.1)  # residual shifts the CUSUMs are tuned for
MAX_ORDER = 64
DEFAULT_OSCILLATION_HZ = tuple(1.0 + 0.25 * i for i in range(37))  # 1, 1.25, ..., 10 Hz
DEFAULT_OSCILLATION_TIME = 1.0  # s, the resonators' time constant


def checked_order(order: object, where: str) -> int:
    """``order`` when it is a whitening order (an integer 1..:data:`MAX_ORDER`)."""
    if not (isinstance(order, int) and 1 <= order <= MAX_ORDER):
        raise ConfigError(f"{where}: expected an integer 1..{MAX_ORDER}, got {order!r}")
    return order


def checked_shifts(shifts: Sequence[float], where: str) -> tuple[float, ...]:
    """``shifts`` as floats when they are residual shifts (at least one, each finite and > 0)."""
    values = tuple(float(s) for s in shifts)
    if not values or not all(math.isfinite(s) and s > 0 for s in values):
        raise ConfigError(f"{where}: expected residual shifts > 0, got {list(shifts)}")
    return values


@dataclass(frozen=True, slots=True)
class Resonators:
    """A bank of complex one-pole resonators on the whitened residual, for oscillations:
    ``z_k = c z_{k-1} + e_k`` with ``c = λ exp(i ω)`` per frequency, and the statistic
    ``(1 - λ²) |z_k|²``: on white unit noise about exponential with mean 1, and about the
    log-likelihood ratio of a sinusoid of unknown amplitude and phase at ``ω`` in the last
    ``1 / (1 - λ)`` cycles (in nats, as the CUSUMs). ``frequencies`` are in cycles⁻¹ (Hz
    times the frame period), ``time_constant`` in cycles."""

    frequencies: tuple[float, ...]
    time_constant: float

    def __post_init__(self) -> None:
        f = tuple(float(v) for v in self.frequencies)
        if not f or not all(0 < v < 0.5 for v in f):
            raise ConfigError(
                "oscillation frequencies: expected frequencies between 0 and half the frame"
                f" rate, got {[v for v in f if not 0 < v < 0.5] or 'none'} (cycles⁻¹)"
            )
        tau = float(self.time_constant)
        if not (math.isfinite(tau) and tau >= 2.0):
            raise ConfigError(
                f"oscillation time constant: expected at least 2 cycles, got {self.time_constant!r}"
            )
        object.__setattr__(self, "frequencies", f)
        object.__setattr__(self, "time_constant", tau)

    @classmethod
    def of(cls, hz: Sequence[float], seconds: float, frame_period: float) -> Resonators:
        return cls(tuple(h * frame_period for h in hz), seconds / frame_period)

    @property
    def coefficients(self) -> NDArray[np.complex128]:
        lam = 1.0 - 1.0 / self.time_constant
        return np.asarray(lam * np.exp(2j * np.pi * np.asarray(self.frequencies)))

    @property
    def norm(self) -> float:
        lam = 1.0 - 1.0 / self.time_constant
        return 1.0 - lam * lam


@dataclass(frozen=True, slots=True)
class CusumSettings:
    """How the sequential test is built: the whitening's ``order``, the residual ``shifts``
    its CUSUMs are tuned for, and the frequencies (Hz) and time constant (s) of its
    oscillation resonators (none when ``oscillation_hz`` is empty)."""

    order: int = DEFAULT_ORDER
    shifts: tuple[float, ...] = DEFAULT_SHIFTS
    oscillation_hz: tuple[float, ...] = DEFAULT_OSCILLATION_HZ
    oscillation_time: float = DEFAULT_OSCILLATION_TIME

    def __post_init__(self) -> None:
        checked_order(self.order, "cusum.order")
        object.__setattr__(self, "shifts", checked_shifts(self.shifts, "cusum.shifts"))
        hz = tuple(float(v) for v in self.oscillation_hz)
        if not all(math.isfinite(v) and v > 0 for v in hz):
            raise ConfigError(f"cusum.oscillation_hz: expected frequencies > 0 Hz, got {list(hz)}")
        t = float(self.oscillation_time)
        if not (math.isfinite(t) and t > 0):
            raise ConfigError(
                f"cusum.oscillation_time: expected a time > 0 s, got {self.oscillation_time!r}"
            )
        object.__setattr__(self, "oscillation_hz", hz)
        object.__setattr__(self, "oscillation_time", t)

    def resonators(self, frame_period: float) -> Resonators | None:
        """The oscillation bank at ``frame_period`` (None without frequencies)."""
        if not self.oscillation_hz:
            return None
        return Resonators.of(self.oscillation_hz, self.oscillation_time, frame_period)


@dataclass(frozen=True, slots=True)
class Whitening:
    """Per component an autoregressive model of the fault-free residual: ``mean`` ``(m,)``,
    ``ar`` ``(order, m)`` (``ar[i]`` multiplies the residual ``i + 1`` cycles back) and the
    standard deviation ``sigma`` ``(m,)`` of what it leaves."""

    mean: FloatArray
    ar: FloatArray
    sigma: FloatArray

    def __post_init__(self) -> None:
        mean, ar, sigma = (frozen(v) for v in (self.mean, self.ar, self.sigma))
        m = mean.shape[0] if mean.ndim == 1 else -1
        if m < 1 or ar.ndim != 2 or ar.shape[1] != m or sigma.shape != (m,):
            raise ConfigError(
                "whitening: expected mean (m,), ar (order, m) and sigma (m,), got"
                f" {mean.shape}, {ar.shape} and {sigma.shape}"
            )
        if not (np.all(np.isfinite(ar)) and np.all(np.isfinite(mean))):
            raise ConfigError("whitening: expected finite coefficients")
        if not np.all((sigma > 0) & np.isfinite(sigma)):
            raise ConfigError(f"whitening: expected sigma > 0, got {sigma.tolist()}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "ar", ar)
        object.__setattr__(self, "sigma", sigma)

    @property
    def order(self) -> int:
        return int(self.ar.shape[0])

    @property
    def components(self) -> int:
        return int(self.mean.shape[0])

    @property
    def gain(self) -> FloatArray:
        """Shift of ``e`` per unit of steady shift of the residual, per component."""
        return np.asarray((1.0 - self.ar.sum(axis=0)) / self.sigma)

    def whiten(self, r: FloatArray) -> FloatArray:
        """``e`` of residuals ``(cycles, runs, m)``; the residual before the first cycle is
        taken at its mean (as :class:`SequentialTest` starts)."""
        p = self.order
        x = r - self.mean
        padded = np.concatenate([np.zeros((p, *x.shape[1:])), x], axis=0)
        e = x.copy()
        for i in range(p):
            e -= self.ar[i] * padded[p - 1 - i : padded.shape[0] - 1 - i]
        return np.asarray(e / self.sigma)


def fit_whitening(chunks: Iterable[FloatArray], order: int = DEFAULT_ORDER) -> Whitening:
    """Least-squares autoregressive fit per component on fault-free residual batches
    ``(cycles, runs, m)`` (warm-up removed), each run on its own (no lag crosses runs)."""
    checked_order(order, "whitening order")
    chunks = list(chunks)
    if not chunks:
        raise ConfigError("whitening: expected at least one batch of residuals, got none")
    m = chunks[0].shape[-1]
    if any(c.ndim != 3 or c.shape[2] != m or c.shape[0] <= 2 * order for c in chunks):
        raise ConfigError(
            f"whitening: expected batches (cycles > {2 * order}, runs, {m}),"
            f" got {[c.shape for c in chunks]}"
        )
    if any(not np.all(np.isfinite(c)) for c in chunks):
        raise ConfigError("whitening: expected finite fault-free residuals")
    count = sum(c.shape[0] * c.shape[1] for c in chunks)
    mean = np.sum([c.sum(axis=(0, 1)) for c in chunks], axis=0) / count
    gram = np.zeros((m, order, order))
    cross = np.zeros((m, order))
    for c in chunks:
        x = c - mean
        for run in range(x.shape[1]):
            lags = np.stack([x[order - 1 - i : x.shape[0] - 1 - i, run] for i in range(order)])
            target = x[order:, run]  # lags: (order, cycles - order, m)
            gram += np.einsum("ikm,jkm->mij", lags, lags)
            cross += np.einsum("ikm,km->mi", lags, target)
    ar = np.stack([np.linalg.solve(gram[j], cross[j]) for j in range(m)], axis=1)
    unscaled = Whitening(mean=mean, ar=ar, sigma=np.ones(m))  # what is left, not yet scaled
    square = np.sum([(unscaled.whiten(c)[order:] ** 2).sum(axis=(0, 1)) for c in chunks], axis=0)
    sigma = np.sqrt(square / sum((c.shape[0] - order) * c.shape[1] for c in chunks))
    return Whitening(mean=mean, ar=ar, sigma=sigma)


def shift_table(whitening: Whitening, shifts: Sequence[float]) -> FloatArray:
    """``theta`` ``(bank, m)``: each residual shift of ``shifts`` in whitened units."""
    values = np.asarray(checked_shifts(shifts, "CUSUM shifts"))
    return np.asarray(values[:, None] * np.abs(whitening.gain)[None, :])


def cusum_statistic(e: FloatArray, theta: FloatArray) -> FloatArray:
    """The bank's statistic ``(cycles, runs, m)`` on whitened residuals ``e`` of that shape
    (every CUSUM starting at 0): the largest over the bank and both signs."""
    g = np.zeros((2, theta.shape[0], *e.shape[1:]))  # (sign, bank, runs, m)
    th = theta[None, :, None, :] * np.array([1.0, -1.0])[:, None, None, None]
    drift = theta[None, :, None, :] ** 2 / 2.0
    out = np.empty(e.shape)
    for k in range(e.shape[0]):
        g += th * e[k] - drift
        np.maximum(g, 0.0, out=g)
        out[k] = g.max(axis=(0, 1))
    return out


def resonator_statistic(e: FloatArray, resonators: Resonators) -> FloatArray:
    """The oscillation bank's statistic ``(cycles, runs, m)`` on whitened residuals ``e`` of
    that shape (every resonator starting at 0): the largest over its frequencies."""
    from scipy.signal import lfilter  # noqa: PLC0415 (slow import; offline only)

    out = np.zeros(e.shape)
    for c in resonators.coefficients.tolist():
        z = lfilter([1.0], [1.0, -c], e, axis=0)
        np.maximum(out, resonators.norm * (z.real * z.real + z.imag * z.imag), out=out)
    return out


def statistic_after(
    whitening: Whitening,
    shifts: Sequence[float],
    r: FloatArray,
    start: int,
    resonators: Resonators | None = None,
) -> FloatArray:
    """The bank's statistic on residuals ``r`` ``(cycles, runs, m)`` from cycle ``start`` on
    (0 before): the whitening reads every cycle, the CUSUMs (and the resonators) start from
    0 at ``start``. A filter's start-up transient is no evidence, and a CUSUM that had taken
    it in would take long to forget it."""
    e = whitening.whiten(r)
    out = np.zeros(r.shape)
    out[start:] = cusum_statistic(e[start:], shift_table(whitening, shifts))
    if resonators is not None:
        np.maximum(out[start:], resonator_statistic(e[start:], resonators), out=out[start:])
    return out


class SequentialTest:
    """:meth:`Whitening.whiten` and :func:`cusum_statistic` one cycle at a time for the ``m``
    components of one gateway: ``step(r)`` returns the statistic of this cycle, the same
    values as :func:`statistic_after` on the same residuals.

    A component that is not ``judged`` this cycle (its source lost, or not ready) keeps its
    statistic at 0 while its residual still feeds the whitening, so that judging resumes on
    an up-to-date history. A non-finite residual (no measurement) is no history: the
    component's statistic then stays 0 until ``order`` finite residuals have come in again.
    """

    def __init__(
        self,
        whitening: Whitening,
        shifts: Sequence[float],
        resonators: Resonators | None = None,
    ) -> None:
        self.whitening = whitening
        self.resonators = resonators
        theta = shift_table(whitening, shifts)
        m, p = whitening.components, whitening.order
        # The history of centred residuals, newest first, flat: lag i+1 of component j at
        # i*m + j; the whitening's sum is then one product with a block of the coefficients.
        self._history = np.zeros(p * m)
        self._ar = np.zeros((m, p * m))
        for i in range(p):
            self._ar[np.arange(m), i * m + np.arange(m)] = whitening.ar[i]
        self._m = m
        self._mean = whitening.mean
        self._inv_sigma = 1.0 / whitening.sigma
        self._fresh = np.full(m, p)  # finite residuals in the history
        self._all_fresh = True
        # Both signs of every shift, one row each: g_k = max(0, g + signed * e - drift).
        self._signed = np.concatenate([theta, -theta])
        self._drift = np.concatenate([theta, theta]) ** 2 / 2.0
        self._g = np.zeros(self._signed.shape)
        # The resonators, one row per frequency: z = c z + e, statistic norm |z|².
        bank = 0 if resonators is None else len(resonators.frequencies)
        self._c = (
            np.zeros((0, 1), dtype=complex)
            if resonators is None
            else resonators.coefficients[:, None]
        )
        self._norm = 0.0 if resonators is None else resonators.norm
        self._z = np.zeros((bank, m), dtype=complex)
        self._abs = np.zeros((bank, m))

    def reset(self, component: int) -> None:
        """Forget a component's history and evidence (its statistic is 0 until ``order``
        residuals have come in)."""
        self._history[component :: self._m] = 0.0
        self._fresh[component] = 0
        self._all_fresh = False
        self._g[:, component] = 0.0
        self._z[:, component] = 0.0

    def step(self, r: FloatArray, judged: NDArray[np.bool_] | None = None) -> FloatArray:
        x = r - self._mean
        if not np.isfinite(x).all():
            finite = np.isfinite(x)
            x = np.where(finite, x, 0.0)
            self._fresh[~finite] = -1
            self._all_fresh = False
        e = (x - self._ar @ self._history) * self._inv_sigma
        history, m = self._history, self._m
        history[m:] = history[:-m]
        history[:m] = x
        g = self._g
        g += self._signed * e
        g -= self._drift
        np.maximum(g, 0.0, out=g)
        z = self._z
        if z.shape[0]:
            z *= self._c
            z += e
        if not self._all_fresh:
            ready = self._fresh >= self.whitening.order
            self._fresh = np.minimum(self._fresh + 1, self.whitening.order)
            self._all_fresh = bool(self._fresh.min() >= self.whitening.order)
            g[:, ~ready] = 0.0
            z[:, ~ready] = 0.0
        if judged is not None:
            g[:, ~judged] = 0.0
            z[:, ~judged] = 0.0
        out = g.max(axis=0)
        if z.shape[0]:
            peak = np.abs(z, out=self._abs).max(axis=0)
            np.maximum(out, self._norm * peak * peak, out=out)
        return np.asarray(out)


def lorden_delay(theta: float, arl_cycles: float) -> float:
    """Lorden's lower bound on the worst-case mean detection delay, in cycles, of a change of
    the whitened mean by ``theta`` for a test whose mean time to a false alarm is
    ``arl_cycles`` (its asymptotic form ``ln(gamma) / (theta² / 2)``)."""
    if not (theta > 0 and math.isfinite(theta)):
        raise ConfigError(f"Lorden bound: expected a shift > 0, got {theta!r}")
    if not arl_cycles > 1:
        raise ConfigError(
            f"Lorden bound: expected a mean time to false alarm > 1 cycle, got {arl_cycles!r}"
        )
    return math.log(arl_cycles) / (theta**2 / 2.0)


def signature_delay(theta: FloatArray, arl_cycles: float) -> float:
    """Lorden's bound for a change whose whitened signature varies: ``theta[k]`` is the shift
    of ``e`` ``k`` cycles after the change. The information accumulates as
    ``sum theta[k]² / 2`` and no test detects before it reaches ``ln(gamma)`` (for a constant
    ``theta`` this is :func:`lorden_delay`). In cycles, interpolated within the cycle that
    crosses; ``inf`` when the signature ends first (the fault is over, or the run)."""
    if theta.ndim != 1 or theta.size == 0 or not np.all(np.isfinite(theta)):
        raise ConfigError(f"Lorden bound: expected a finite signature, got shape {theta.shape}")
    if not arl_cycles > 1:
        raise ConfigError(
            f"Lorden bound: expected a mean time to false alarm > 1 cycle, got {arl_cycles!r}"
        )
    need = math.log(arl_cycles)
    info = np.cumsum(theta**2 / 2.0)
    k = int(np.searchsorted(info, need))
    if k >= info.size:
        return math.inf
    before = float(info[k - 1]) if k > 0 else 0.0
    return k + (need - before) / float(info[k] - before)


def fault_signature(
    design: FilterDesign,
    plant: DiscreteAgent,
    whitening: Whitening,
    component: int,
    fault: FloatArray,
    sensor: FloatArray,
) -> FloatArray:
    """The whitened shift ``theta[k]`` that a fault of ``plant``'s agent makes on gateway
    ``design``'s residual component ``component`` (the agent's own), ``k`` cycles after its
    onset: ``fault[k]`` the additive fault on the command (through ``B_f``), ``sensor[k]``
    the offset of the measured position. The plant is driven by the fault alone (no command,
    disturbance or quantisation: what a fault linear in its size adds to the residual), the
    other agents at rest, the filter and the whitening fed the deviation it makes."""
    if fault.shape != sensor.shape or fault.ndim != 1:
        raise ConfigError(
            f"fault signature: expected fault and sensor of one shape (cycles,), got"
            f" {fault.shape} and {sensor.shape}"
        )
    q = design.members.index(plant.agent_id)
    z_map = relative_output_map(len(design.members)).T
    filt = ResidualFilter(design, runs=1)
    u = np.zeros((1, len(design.members)))
    y = np.zeros((1, len(design.members)))
    x = np.zeros(plant.A.shape[0])
    b_f = plant.B_f[:, 0]
    r = np.empty(fault.shape[0])
    for k in range(fault.shape[0]):
        y[0, q] = (plant.C @ x).item() + sensor[k]
        r[k] = filt.step(y @ z_map, u)[0, q]
        x = plant.A @ x + b_f * fault[k]
    column = np.zeros((fault.shape[0], 1, whitening.components))
    column[:, 0, component] = r + whitening.mean[component]
    return np.asarray(whitening.whiten(column)[:, 0, component])
