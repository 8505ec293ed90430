"""The FDI core is sans I/O: importing it loads no simulation, campaign, CLI, Rerun or YAML module.

lint-imports checks the static import graph (pyproject.toml); this checks what a fresh
interpreter actually loads, function-local and lazy imports included.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

FORBIDDEN_PREFIXES = (
    "gateway.sim",
    "gateway.campaign",
    "gateway.cli",
    "gateway.workflows",
    "gateway.store",
    "gateway.runtime",
    "gateway.logs",
    "sim_ecus",
    "rerun",
    "yaml",
    "can",
    "cantools",
    "matplotlib",
    "cvxpy",
)


def _loaded_after(statement: str) -> list[str]:
    code = f"import sys, json; {statement}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    loaded: list[str] = json.loads(out)
    return loaded


@pytest.mark.parametrize(
    "module",
    [
        "gateway.fdi.monitor",
        "gateway.fdi.filter",
        "gateway.fdi.decision",
        "gateway.fdi.thresholds",
        "gateway.fdi.sequential",
    ],
)
def test_fdi_core_loads_no_io_or_upper_layer(module: str) -> None:
    loaded = _loaded_after(f"import {module}")
    assert module in loaded
    bad = [m for m in loaded if any(m == p or m.startswith(p + ".") for p in FORBIDDEN_PREFIXES)]
    assert bad == []


def test_the_check_sees_a_forbidden_module() -> None:
    """The probe itself works: importing the config loader does load YAML."""
    loaded = _loaded_after("import gateway.store.config")
    assert "yaml" in loaded
