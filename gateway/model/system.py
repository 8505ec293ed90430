"""The validated system configuration: models, topology, frame period, design parameters."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel, stable_hash
from gateway.model.topology import Topology


@dataclass(frozen=True, slots=True)
class PaperParameters:
    """Parameters of Theorem 1 (paper defaults: α = 0.1, φ = 5e6, λ1 = λ2 = λ3 = 1)."""

    alpha: float = 0.1
    phi: float = 5e6
    lambdas: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for name, value in (("alpha", self.alpha), ("phi", self.phi)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"paper.{name}: expected a finite positive number, got {value!r}")
        if len(self.lambdas) != 3 or not all(math.isfinite(v) and v > 0 for v in self.lambdas):
            raise ConfigError(
                f"paper.lambdas: expected three positive weights, got {list(self.lambdas)!r}"
            )


FRAME_PERIOD_RANGE = (1e-4, 1.0)
"""Frame periods a system may have, in s: 10 kHz (a 1 Mbit/s bus carries about 7,500 of its
frames per second) down to 1 Hz."""


@dataclass(frozen=True, slots=True)
class SystemConfig:
    """Everything a design depends on; its :attr:`model_hash` binds artifacts to it."""

    frame_period: float
    models: Mapping[int, AgentModel]
    topology: Topology
    reference_bandwidth_hz: Mapping[int, float]
    paper: PaperParameters = field(default_factory=PaperParameters)

    def __post_init__(self) -> None:
        low, high = FRAME_PERIOD_RANGE
        if not low <= self.frame_period <= high:
            raise ConfigError(
                f"frame_period: expected a period in [{low:g}, {high:g}] s,"
                f" got {self.frame_period!r}"
            )
        if set(self.models) != set(self.topology.agent_ids):
            raise ConfigError(
                f"topology: expected the agents {sorted(self.models)},"
                f" got {sorted(self.topology.agent_ids)}"
            )
        for j in self.models:
            bw = self.reference_bandwidth_hz.get(j)
            if bw is None or not 0 < bw < 0.5 / self.frame_period:
                raise ConfigError(
                    f"agents.{j}.reference_bandwidth_hz: expected a frequency in"
                    f" (0, {0.5 / self.frame_period:g}) Hz, got {bw!r}"
                )
        object.__setattr__(self, "models", dict(self.models))
        object.__setattr__(self, "reference_bandwidth_hz", dict(self.reference_bandwidth_hz))

    @property
    def agent_ids(self) -> tuple[int, ...]:
        return self.topology.agent_ids

    @property
    def model_hash(self) -> str:
        """SHA-256 over models, topology, frame period and reference bandwidths."""
        return stable_hash(
            {
                "frame_period": self.frame_period,
                "models": [self.models[j].as_dict() for j in sorted(self.models)],
                "topology": self.topology.as_dict(),
                "reference_bandwidth_hz": {
                    str(j): self.reference_bandwidth_hz[j] for j in sorted(self.models)
                },
            }
        )
