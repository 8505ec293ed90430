"""Shared fixtures: the paper preset and its deployed design (computed once per session)."""

from __future__ import annotations

import pytest

from gateway.config import load_system
from gateway.synthesis import DiscreteSynthesis
from gateway.synthesis.design import FilterDesign
from gateway.system import SystemConfig


@pytest.fixture(scope="session")
def system() -> SystemConfig:
    return load_system()


@pytest.fixture(scope="session")
def designs(system: SystemConfig) -> dict[int, FilterDesign]:
    outcomes = DiscreteSynthesis().design(system)
    result = {}
    for o in outcomes:
        assert o.design is not None, o.status
        result[o.agent_id] = o.design
    return result
