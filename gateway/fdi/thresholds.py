"""Threshold selection, equation (41): sup and inf of each residual over fault-free runs.

``T^u = sup r``, ``T^l = inf r`` over runs with admissible commands and disturbances and no
fault, after a stated warm-up; the band is then widened by ``margin`` times its half-width on
each side, because a finite Monte Carlo sample under-estimates the true sup.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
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
class GatewayThresholds:
    """Thresholds of one gateway, one band per monitored agent (``members`` order)."""

    agent_id: int
    members: tuple[int, ...]
    upper: FloatArray
    lower: FloatArray
    observed_sup: FloatArray
    observed_inf: FloatArray
    design_fingerprint: str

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
