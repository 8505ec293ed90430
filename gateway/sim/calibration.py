"""Thresholds (41) calibrated on simulated fault-free runs: the sup and inf of each residual.

The threshold types and the band rule live in :mod:`gateway.fdi.thresholds` (the FDI core,
which runs no simulation); this module feeds them the residuals of :mod:`gateway.sim.simulate`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import CusumSettings, fit_whitening, statistic_after
from gateway.fdi.thresholds import (
    GatewayCusum,
    GatewayThresholds,
    Thresholds,
    band,
    design_fingerprint,
)
from gateway.model.agents import FloatArray
from gateway.sim.simulate import SimulationResult
from gateway.synthesis.design import FilterDesign


def calibrate(
    result: SimulationResult,
    designs: Mapping[int, FilterDesign],
    *,
    warmup: float,
    margin: float,
    persistence: Persistence,
    model_hash: str,
    cusum: CusumSettings | None = None,
) -> Thresholds:
    """Thresholds from fault-free runs (``result`` must have no fault in it); with ``cusum``,
    each gateway's sequential test too (:func:`sequential_calibration`)."""
    if np.any(result.signals.f != 0):
        raise ConfigError("calibrate: expected fault-free runs, got runs with faults")
    if not margin >= 0:
        raise ConfigError(f"margin: expected a number >= 0, got {margin!r}")
    dt = float(result.signals.t[1] - result.signals.t[0]) if result.signals.cycles > 1 else 1.0
    start = round(warmup / dt)
    if not 0 <= start < result.signals.cycles - 1:
        raise ConfigError(
            f"warmup: expected a time in [0, {result.signals.t[-1]:.3g}) s, got {warmup!r}"
        )
    gateways: dict[int, GatewayThresholds] = {}
    for i, r in result.residuals.items():
        upper, lower, sup, inf = band(r[start:], margin)
        gateways[i] = GatewayThresholds(
            agent_id=i,
            members=result.members[i],
            upper=upper,
            lower=lower,
            observed_sup=sup,
            observed_inf=inf,
            design_fingerprint=design_fingerprint(designs[i]),
            cusum=None if cusum is None else sequential_calibration(r, start, margin, cusum, dt),
        )
    return Thresholds(
        gateways=gateways,
        persistence=persistence,
        warmup=warmup,
        margin=margin,
        seeds=result.signals.seeds,
        duration=float(result.signals.t[-1] + dt),
        model_hash=model_hash,
    )


def sequential_calibration(
    r: FloatArray, start: int, margin: float, settings: CusumSettings, frame_period: float
) -> GatewayCusum:
    """One gateway's sequential test from its fault-free residuals ``r`` ``(cycles, runs, m)``:
    the whitening fitted after the warm-up ``start``, the statistic's sup over the runs from
    there, and the limit ``(1 + margin) sup`` (the band rule's widening, for a statistic that
    starts at 0)."""
    whitening = fit_whitening([r[start:]], settings.order)
    resonators = settings.resonators(frame_period)
    statistic = statistic_after(whitening, settings.shifts, r, start, resonators)
    sup = statistic[start:].max(axis=(0, 1))
    return GatewayCusum(
        whitening=whitening,
        shifts=settings.shifts,
        limit=(1.0 + margin) * np.maximum(sup, np.finfo(float).tiny),
        observed_sup=sup,
        resonators=resonators,
    )
