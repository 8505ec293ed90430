"""Shared by the three actuator modules: checks of datasheet numbers, of the parameter type.

Messages name the field, the expected value and the value seen
(``ehsa.V_H: expected a positive number, got -1.0``).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from gateway.errors import ConfigError
from gateway.model.agents import FloatArray


def checked_number(where: str, value: object, *, allow_zero: bool) -> float:
    """Return ``value`` as a finite float, positive (or non-negative with ``allow_zero``)."""
    expected = "a non-negative number" if allow_zero else "a positive number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    return number


def validate_numbers(
    params: object, section: str, positive: tuple[str, ...], nonnegative: tuple[str, ...]
) -> None:
    """Check and normalise (to ``float``) the named fields of a frozen parameter object."""
    for label in positive:
        number = checked_number(f"{section}.{label}", getattr(params, label), allow_zero=False)
        object.__setattr__(params, label, number)
    for label in nonnegative:
        number = checked_number(f"{section}.{label}", getattr(params, label), allow_zero=True)
        object.__setattr__(params, label, number)


def column(*values: float) -> FloatArray:
    """A column vector (``B_u``, ``B_d``) of the given entries."""
    return np.array(values, dtype=np.float64).reshape(-1, 1)


def check_type(agent_id: int, params: object, expected: type[Any]) -> None:
    """Refuse parameters of another kind than the builder's (named by ``agents.<id>``)."""
    if not isinstance(params, expected):
        raise ConfigError(
            f"agents.{agent_id}: expected {expected.__name__}, got {type(params).__name__}"
        )
