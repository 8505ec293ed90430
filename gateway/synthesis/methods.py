"""Residual filter synthesis strategies: one interface, two methods.

* ``discrete`` (:mod:`gateway.synthesis.discrete`): what the gateway runs.
* ``paper`` (:mod:`gateway.synthesis.paper`): Theorem 1 as printed, with its corrections.

Every design is verified independently (:mod:`gateway.synthesis.verify`) before it is returned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from gateway.model.system import PaperParameters, SystemConfig
from gateway.synthesis.design import FilterDesign, Method
from gateway.synthesis.discrete import BlockDesign, design_block, discrete_design
from gateway.synthesis.paper import paper_design
from gateway.synthesis.verify import SharedWork, verify

Progress = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class DesignOutcome:
    """What one synthesis gave for one gateway agent: a verified design, or why not."""

    agent_id: int
    method: Method
    design: FilterDesign | None
    status: str
    solve_time: float

    @property
    def accepted(self) -> bool:
        return self.design is not None and self.design.accepted


class Synthesis(Protocol):
    method: Method

    def design(
        self, system: SystemConfig, progress: Progress | None = None
    ) -> list[DesignOutcome]: ...


class DiscreteSynthesis:
    """One LMI per agent at the frame period, assembled per gateway (see module ``discrete``)."""

    method: Method = "discrete"

    def design(self, system: SystemConfig, progress: Progress | None = None) -> list[DesignOutcome]:
        return self.gateways(system, self.blocks(system, progress), progress)

    @staticmethod
    def blocks(system: SystemConfig, progress: Progress | None = None) -> dict[int, BlockDesign]:
        """The LMIs: one block per agent."""
        blocks = {}
        for j in system.agent_ids:
            if progress:
                progress(f"discrete LMI for agent {j}")
            blocks[j] = design_block(
                system.models[j], system.frame_period, system.reference_bandwidth_hz[j]
            )
        return blocks

    @staticmethod
    def gateways(
        system: SystemConfig,
        blocks: dict[int, BlockDesign],
        progress: Progress | None = None,
    ) -> list[DesignOutcome]:
        """Every gateway's filter assembled from ``blocks`` and verified independently."""
        outcomes = []
        shared = SharedWork.of(system.models, system.frame_period)
        for i in system.agent_ids:
            if progress:
                progress(f"verifying the filter of gateway {i}")
            d = discrete_design(
                i,
                dict(system.models),
                system.topology,
                system.frame_period,
                blocks,
                system.model_hash,
            )
            d = verify(d, system.models, system.paper.lambdas, shared)
            outcomes.append(DesignOutcome(i, "discrete", d, d.status, d.solve_time))
        return outcomes


class PaperSynthesis:
    """Theorem 1 per gateway agent on its whole virtual model (continuous time)."""

    method: Method = "paper"

    def __init__(self, parameters: PaperParameters | None = None) -> None:
        self.parameters = parameters

    def design(self, system: SystemConfig, progress: Progress | None = None) -> list[DesignOutcome]:
        params = self.parameters or system.paper
        outcomes = []
        for i in system.agent_ids:
            if progress:
                progress(f"Theorem 1 LMIs for agent {i} (α={params.alpha:g}, φ={params.phi:g})")
            result = paper_design(i, system, params)
            design = result.design
            if design is not None:
                design = verify(design, system.models, params.lambdas)
            outcomes.append(DesignOutcome(i, "paper", design, result.status, result.solve_time))
        return outcomes


def synthesis(method: Method, parameters: PaperParameters | None = None) -> Synthesis:
    if method == "paper":
        return PaperSynthesis(parameters)
    return DiscreteSynthesis()


__all__ = [
    "DesignOutcome",
    "DiscreteSynthesis",
    "PaperSynthesis",
    "Synthesis",
    "synthesis",
]
