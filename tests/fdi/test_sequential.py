"""The sequential test: whitening, the CUSUM bank live and offline, Lorden's bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.fdi.sequential import (
    CusumSettings,
    Resonators,
    SequentialTest,
    Whitening,
    cusum_statistic,
    fault_signature,
    fit_whitening,
    lorden_delay,
    resonator_statistic,
    shift_table,
    signature_delay,
    statistic_after,
)
from gateway.model.lti import discretize
from gateway.model.system import SystemConfig
from gateway.synthesis.design import FilterDesign

AR = np.array([[1.6, 1.2], [-0.7, -0.3]])  # two stationary AR(2) components


def _ar_process(cycles: int, runs: int, seed: int) -> np.ndarray:
    """``x_k = 1.6 x_{k-1} - 0.7 x_{k-2} + w`` and ``1.2, -0.3`` with unit and 0.5 noise,
    plus means 2 and -1: ``(cycles, runs, 2)``."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((cycles + 200, runs, 2)) * np.array([1.0, 0.5])
    x = np.zeros_like(w)
    for k in range(2, x.shape[0]):
        x[k] = AR[0] * x[k - 1] + AR[1] * x[k - 2] + w[k]
    return x[200:] + np.array([2.0, -1.0])


def test_fit_recovers_an_autoregressive_process_and_whitens_it() -> None:
    x = _ar_process(20_000, 4, seed=1)
    w = fit_whitening([x[:, :2], x[:, 2:]], order=4)
    np.testing.assert_allclose(w.ar[:2], AR, atol=0.02)
    np.testing.assert_allclose(w.ar[2:], 0.0, atol=0.02)
    np.testing.assert_allclose(w.sigma, [1.0, 0.5], rtol=0.02)
    np.testing.assert_allclose(w.mean, [2.0, -1.0], atol=0.1)
    e = w.whiten(_ar_process(20_000, 2, seed=2))[10:]  # other seeds than the fit's
    np.testing.assert_allclose(e.std(axis=(0, 1)), 1.0, rtol=0.03)
    for c in range(2):
        flat = e[:, 0, c]
        assert abs(np.corrcoef(flat[1:], flat[:-1])[0, 1]) < 0.03
    # A steady shift s of the process is a shift s (1 - sum a) / sigma of e.
    np.testing.assert_allclose(w.gain, (1.0 - AR.sum(axis=0)) / np.array([1.0, 0.5]), rtol=0.1)


def test_live_test_equals_the_offline_statistic() -> None:
    x = _ar_process(3_000, 1, seed=3)
    w = fit_whitening([x], order=3)
    shifts = (0.2, 1.0)
    x[1_500:] += [8.0, 2.0]  # a step (0.8 and 0.4 whitened): the statistic grows, so the bank
    # is compared away from zero
    offline = cusum_statistic(w.whiten(x), shift_table(w, shifts))[:, 0]
    test = SequentialTest(w, shifts)
    live = np.array([test.step(x[k, 0]) for k in range(x.shape[0])])
    np.testing.assert_allclose(live, offline, rtol=1e-12, atol=1e-12)
    assert offline[-1].min() > 50.0


def test_a_component_not_judged_resumes_on_an_up_to_date_history() -> None:
    """Held at 0 while not judged, the whitening still fed: judged again from cycle 400 on,
    the statistic is the offline one started there."""
    x = _ar_process(1_000, 1, seed=5)
    x[300:] += [8.0, 2.0]
    w = fit_whitening([x], order=3)
    test = SequentialTest(w, (0.2, 1.0))
    judged = np.array([True, False])
    live = np.array(
        [test.step(x[k, 0], judged if 100 <= k < 400 else None) for k in range(x.shape[0])]
    )
    assert np.all(live[100:400, 1] == 0.0) and live[100:400, 0].max() > 0.0
    resumed = statistic_after(w, (0.2, 1.0), x, 400)[:, 0]
    np.testing.assert_allclose(live[400:, 1], resumed[400:, 1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(live[:, 0], statistic_after(w, (0.2, 1.0), x, 0)[:, 0, 0])


def test_a_missing_residual_holds_its_component_until_the_history_is_whole() -> None:
    x = _ar_process(600, 1, seed=6)
    x[200:] += [8.0, 2.0]
    w = fit_whitening([x], order=4)
    test = SequentialTest(w, (0.5,))
    out = []
    for k in range(x.shape[0]):
        r = x[k, 0].copy()
        if k == 300:
            r[1] = np.nan
        out.append(test.step(r))
    live = np.array(out)
    assert np.all(np.isfinite(live))
    # Cycle 300 and the 4 after it: component 1 held at 0 (its history holds the gap).
    assert np.all(live[300:305, 1] == 0.0) and live[305, 1] > 0.0 and live[299, 1] > 0.0
    # Component 0 is not touched by component 1's gap.
    np.testing.assert_allclose(live[:, 0], statistic_after(w, (0.5,), x, 0)[:, 0, 0])


def test_live_test_with_resonators_equals_the_offline_statistic() -> None:
    """Resonators beside the CUSUMs: an oscillation on component 0 from cycle 1,500, a gap
    in component 1 and a stretch where component 1 is not judged; live and offline agree."""
    x = _ar_process(4_000, 1, seed=8)
    w = fit_whitening([x], order=3)
    res = Resonators.of((90.0, 100.0, 110.0), 0.2, 0.001)  # 200-cycle time constant
    k = np.arange(x.shape[0])
    x[1_500:, 0, 0] += 1.5 * np.sin(2 * np.pi * 0.1 * k[1_500:])  # 100 Hz at 1 kHz
    shifts = (0.2, 1.0)
    test = SequentialTest(w, shifts, res)
    live = np.array([test.step(x[i, 0], np.array([True, False]) if i < 900 else None) for i in k])
    judged_all = statistic_after(w, shifts, x, 0, res)[:, 0]
    resumed = statistic_after(w, shifts, x, 900, res)[:, 0]
    np.testing.assert_allclose(live[:, 0], judged_all[:, 0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(live[900:, 1], resumed[900:, 1], rtol=1e-12, atol=1e-12)
    assert np.all(live[:900, 1] == 0.0)
    # The resonators, not the CUSUMs, carry the oscillation.
    cusums = statistic_after(w, shifts, x, 0)[:, 0]
    assert judged_all[-500:, 0].min() > 3 * cusums[-500:, 0].max()


def test_resonators_read_white_noise_as_exponential_and_a_sinusoid_at_its_power() -> None:
    rng = np.random.default_rng(9)
    tau = 400.0
    res = Resonators((0.005,), tau)
    e = rng.standard_normal((40_000, 16, 1))
    g = resonator_statistic(e, res)[2_000:]
    # About Exp(1): mean 1, P(g > 5) = e^-5.
    assert g.mean() == pytest.approx(1.0, rel=0.08)  # ~3,000 independent stretches
    assert (g > 5.0).mean() == pytest.approx(math.exp(-5.0), rel=0.3)
    # A sinusoid of amplitude A at the resonator's frequency: A² tau / 2 in steady state.
    a = 0.3
    k = np.arange(20_000)
    tone = (a * np.sin(2 * np.pi * 0.005 * k))[:, None, None]
    steady = resonator_statistic(tone, res)[-2_000:, 0, 0]
    assert steady.mean() == pytest.approx(a * a * tau / 2.0, rel=0.02)


def test_the_bank_is_the_largest_of_its_two_sided_cusums() -> None:
    rng = np.random.default_rng(4)
    e = rng.standard_normal((500, 3, 2)) + np.linspace(-1.0, 1.0, 500)[:, None, None]
    theta = np.array([[0.5, 0.25], [2.0, 1.0]])
    singles = []
    for b in range(2):
        for sign in (1.0, -1.0):
            g = np.zeros((3, 2))
            trace = np.empty(e.shape)
            for k in range(e.shape[0]):  # Page's recursion, written out
                g = np.maximum(0.0, g + sign * theta[b] * e[k] - theta[b] ** 2 / 2.0)
                trace[k] = g
            singles.append(trace)
    np.testing.assert_allclose(cusum_statistic(e, theta), np.max(singles, axis=0), atol=1e-12)


def test_reset_forgets_one_component_only() -> None:
    w = Whitening(np.zeros(2), np.array([[0.5, 0.5]]), np.ones(2))
    test = SequentialTest(w, (1.0,))
    for _ in range(20):
        g = test.step(np.array([3.0, 3.0]))
    assert g.min() > 10.0
    test.reset(0)
    g = test.step(np.array([0.0, 0.0]))
    assert g[0] == 0.0 and g[1] > 10.0


def test_lorden_bound_and_the_signature_form_agree_on_a_constant_shift() -> None:
    gamma = 3 * 3600 / 1e-3
    assert lorden_delay(0.45, gamma) == pytest.approx(math.log(gamma) / (0.45**2 / 2))
    constant = np.full(10_000, 0.45)
    assert signature_delay(constant, gamma) == pytest.approx(lorden_delay(0.45, gamma), abs=1.0)
    # A signature that ends first (the fault is over, or the run): not within it.
    assert signature_delay(constant[:10], gamma) == math.inf
    # A transient at the onset carries information: the bound comes sooner.
    spiked = constant.copy()
    spiked[:3] = 4.0
    assert signature_delay(spiked, gamma) < lorden_delay(0.45, gamma) / 2
    assert signature_delay(np.zeros(5), gamma) == math.inf


def test_a_step_signature_settles_at_the_whitening_gain(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    """The deployed filter's steady fault gain is 1: a unit step ends up a shift of the
    whitened residual by the whitening's gain. The whitening here is made up (its order and
    scale are what matter), not fitted."""
    m = len(system.agent_ids)
    w = Whitening(np.zeros(m), np.array([[1.2] * m, [-0.3] * m]), np.full(m, 0.01))
    step, none = np.ones(4_000), np.zeros(4_000)
    for c, j in enumerate(system.agent_ids):
        plant = discretize(system.models[j], system.frame_period)
        theta = fault_signature(designs[j], plant, w, c, step, none)
        assert theta[0] == 0.0  # the position moves one cycle after the fault
        assert theta[-1] == pytest.approx(w.gain[c], rel=0.02)
        # Linear in the fault: twice the step, twice the signature; a sensor offset moves the
        # residual at once.
        np.testing.assert_allclose(
            fault_signature(designs[j], plant, w, c, 2 * step, none), 2 * theta, rtol=1e-9
        )
        assert fault_signature(designs[j], plant, w, c, none, step)[0] != 0.0


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: CusumSettings(order=0), r"cusum\.order: expected an integer 1\.\.64, got 0"),
        (lambda: CusumSettings(shifts=()), r"cusum\.shifts: expected residual shifts > 0"),
        (lambda: CusumSettings(shifts=(0.1, -1.0)), r"got \[0\.1, -1\.0\]"),
        (lambda: CusumSettings(oscillation_hz=(5.0, 0.0)), r"oscillation_hz: expected"),
        (lambda: CusumSettings(oscillation_time=0.0), r"oscillation_time: expected a time"),
        (lambda: Resonators.of((400.0, 600.0), 1.0, 0.001), r"half the frame rate, got \[0\.6\]"),
        (lambda: Resonators((0.1,), 1.0), r"time constant: expected at least 2 cycles"),
        (
            lambda: Whitening(np.zeros(2), np.zeros((3, 1)), np.ones(2)),
            r"expected mean \(m,\), ar \(order, m\) and sigma \(m,\), got \(2,\), \(3, 1\)",
        ),
        (lambda: Whitening(np.zeros(1), np.zeros((1, 1)), np.zeros(1)), "sigma > 0"),
        (lambda: fit_whitening([], 2), "at least one batch"),
        (lambda: fit_whitening([np.zeros((3, 1, 1))], 2), r"cycles > 4"),
        (lambda: fit_whitening([np.full((50, 1, 1), np.nan)], 2), "finite"),
        (lambda: lorden_delay(0.0, 100.0), "expected a shift > 0"),
        (lambda: signature_delay(np.ones(3), 1.0), "mean time to false alarm > 1 cycle"),
    ],
)
def test_bad_settings_are_refused_with_what_was_seen(make: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make()  # type: ignore[operator]
