"""Threshold selection, equation (41): sup and inf of each residual over fault-free runs.

``T^u = sup r``, ``T^l = inf r`` over runs with admissible commands and disturbances and no
fault, after a stated warm-up; the band is then widened by ``margin`` times its half-width on
each side, because a finite Monte Carlo sample under-estimates the true sup.

A gateway calibrated for the sequential test (:mod:`gateway.fdi.sequential`) also carries its
whitening, the shifts of its CUSUM bank and the limit of its statistic, set by the same rule
(:class:`GatewayCusum`): the sup over the runs, widened by ``margin``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import Resonators, SequentialTest, Whitening
from gateway.model.agents import FloatArray, stable_hash
from gateway.synthesis.design import FilterDesign, frozen


def design_fingerprint(design: FilterDesign) -> str:
    """Hash of a design's filter matrices: thresholds are valid for this filter only."""
    return stable_hash(
        {
            "method": design.method,
            "agent": design.agent_id,
            "dt": design.dt,
            "matrices": [
                m.tolist()
                for m in (design.A, design.B_z, design.B_u, design.C, design.D_z, design.A_coast)
            ],
        }
    )


@dataclass(frozen=True, slots=True)
class GatewayCusum:
    """The sequential test of one gateway: its ``whitening`` (one component per monitored
    agent), the residual ``shifts`` of its CUSUM bank, its oscillation ``resonators``, and per
    component the ``limit`` its statistic is judged against, ``observed_sup`` widened by the
    margin."""

    whitening: Whitening
    shifts: tuple[float, ...]
    limit: FloatArray
    observed_sup: FloatArray
    resonators: Resonators | None = None  # the oscillation bank; None: CUSUMs alone

    def test(self) -> SequentialTest:
        """A fresh sequential test with this gateway's whitening, shifts and resonators."""
        return SequentialTest(self.whitening, self.shifts, self.resonators)

    def __post_init__(self) -> None:
        m = self.whitening.components
        for name in ("limit", "observed_sup"):
            value = frozen(getattr(self, name))
            if value.shape != (m,) or not np.all(np.isfinite(value)):
                raise ConfigError(f"cusum.{name}: expected {m} finite values, got {value.tolist()}")
            object.__setattr__(self, name, value)
        if not np.all(self.limit > 0):
            raise ConfigError(f"cusum.limit: expected limits > 0, got {self.limit.tolist()}")


@dataclass(frozen=True, slots=True)
class GatewayThresholds:
    """Thresholds of one gateway, one band per monitored agent (``members`` order)."""

    agent_id: int
    members: tuple[int, ...]
    upper: FloatArray
    lower: FloatArray
    observed_sup: FloatArray
    observed_inf: FloatArray
    design_fingerprint: str
    cusum: GatewayCusum | None = None  # None: judged by its bands alone

    def __post_init__(self) -> None:
        m = len(self.members)
        for name in ("upper", "lower", "observed_sup", "observed_inf"):
            value = frozen(getattr(self, name))
            if value.shape != (m,):
                raise ConfigError(
                    f"thresholds.{self.agent_id}.{name}: expected {m} values, got {value.shape}"
                )
            object.__setattr__(self, name, value)
        if not np.all(self.upper > self.lower):
            raise ConfigError(
                f"thresholds.{self.agent_id}: expected upper > lower, got upper"
                f" {self.upper.tolist()} and lower {self.lower.tolist()}"
            )
        if self.cusum is not None and self.cusum.whitening.components != m:
            raise ConfigError(
                f"thresholds.{self.agent_id}.cusum: expected a whitening of {m} components,"
                f" got {self.cusum.whitening.components}"
            )


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Calibrated thresholds of every gateway, with how they were obtained."""

    gateways: Mapping[int, GatewayThresholds]
    persistence: Persistence
    warmup: float
    margin: float
    seeds: tuple[int, ...]
    duration: float
    model_hash: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "gateways", dict(self.gateways))

    @property
    def sequential(self) -> bool:
        """Some gateway decides by the sequential test (the run's layout shows its view)."""
        return any(g.cusum is not None for g in self.gateways.values())

    def decision(self) -> str:
        """How its gateways decide, in words (what a gateway says when it starts)."""
        k, n = self.persistence.k, self.persistence.n
        tests = [g.cusum for g in self.gateways.values() if g.cusum is not None]
        if not tests:
            return f"each residual against its band, {k} of {n} cycles"
        shifts = sorted({s for c in tests for s in c.shifts})
        orders = sorted({c.whitening.order for c in tests})
        mixed = "" if len(tests) == len(self.gateways) else " (some gateways: their bands)"
        banks = {c.resonators for c in tests if c.resonators is not None}
        resonators = ""
        if banks:
            f = sorted({v for b in banks for v in b.frequencies})
            taus = sorted({b.time_constant for b in banks})
            resonators = (
                f" and {len(f)} oscillation resonators ({f[0]:.4g}..{f[-1]:.4g} per cycle,"
                f" time constant {'/'.join(f'{t:g}' for t in taus)} cycles)"
            )
        return (
            f"the CUSUM bank{resonators} on each whitened residual (order"
            f" {'/'.join(map(str, orders))}, shifts {', '.join(f'{v:g}' for v in shifts)}),"
            f" {k} of {n} cycles{mixed}"
        )


def band(
    window: FloatArray, margin: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Equation (41) widened: ``sup + margin·h``, ``inf - margin·h`` per last-axis component.

    ``window`` is ``(cycles, runs, m)`` of fault-free residuals after the warm-up; ``h`` is the
    larger of ``|sup|`` and ``|inf|``. Returns ``(upper, lower, sup, inf)``.
    """
    sup = window.max(axis=(0, 1))
    inf = window.min(axis=(0, 1))
    half = np.maximum(np.maximum(np.abs(sup), np.abs(inf)), np.finfo(float).tiny)
    return sup + margin * half, inf - margin * half, sup, inf
