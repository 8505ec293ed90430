"""Actuator models of the paper, equation (1): ``x' = A x + B_d d + B_f f + B_u u``, ``y = C x``.

The paper sets ``B_f = B_u`` and ``D_d = D_f = 0`` for every agent; a model here may still
carry a ``B_f`` of its own (a builder from physical parameters can place the fault elsewhere),
but the default preset follows the paper.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gateway.errors import ConfigError

ActuatorKind = Literal["EMA", "EHSA", "EHA"]
ACTUATOR_KINDS: tuple[ActuatorKind, ...] = ("EMA", "EHSA", "EHA")

FloatArray = NDArray[np.float64]


def frozen_matrix(where: str, value: ArrayLike, shape: tuple[int | None, int | None]) -> FloatArray:
    """Return ``value`` as a read-only 2-D float array, checking its shape.

    ``None`` in ``shape`` accepts any size on that axis. ``where`` names the field in the
    error message, e.g. ``agents.3.B_f``.
    """
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: expected a matrix of numbers, got {value!r}") from exc
    if array.ndim == 1 and shape[1] == 1:
        array = array.reshape(-1, 1)
    elif array.ndim == 1 and shape[0] == 1:
        array = array.reshape(1, -1)
    if array.ndim != 2:
        raise ConfigError(
            f"{where}: expected a 2-D matrix, got an array of {array.ndim} dimensions"
        )
    for axis, (want, got) in enumerate(zip(shape, array.shape, strict=True)):
        if want is not None and want != got:
            raise ConfigError(
                f"{where}: expected shape {_shape_text(shape)},"
                f" got {array.shape[0]}x{array.shape[1]} (axis {axis})"
            )
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{where}: expected finite numbers, got {array.tolist()!r}")
    array.setflags(write=False)
    return array


def _shape_text(shape: tuple[int | None, int | None]) -> str:
    return "x".join("n" if s is None else str(s) for s in shape)


@dataclass(frozen=True, slots=True)
class AgentModel:
    """One agent (actuator) of the multi-agent system, continuous time.

    Parameters
    ----------
    agent_id:
        The agent's number, 1-based as in the paper.
    kind:
        ``"EMA"``, ``"EHSA"`` or ``"EHA"``.
    A, B_u, B_d, B_f, C:
        Matrices of equation (1); ``C`` has one row (one position per agent).
    position_resolution:
        Least significant bit of the position on the bus (output units). Quantisation is part
        of what the thresholds are calibrated on.
    disturbance_bound:
        Admissible amplitude of ``d`` (the set :math:`\\mathbb{C}` of equation (41)); the
        discrete design normalises ``d`` by it.
    name:
        Free text for tables and plots.
    """

    agent_id: int
    kind: ActuatorKind
    A: FloatArray
    B_u: FloatArray
    B_d: FloatArray
    B_f: FloatArray
    C: FloatArray
    position_resolution: float
    disturbance_bound: float
    name: str = ""
    require_stable: bool = field(default=True, compare=False)

    def __post_init__(self) -> None:
        where = f"agents.{self.agent_id}"
        if (
            not isinstance(self.agent_id, int)
            or isinstance(self.agent_id, bool)
            or self.agent_id < 1
        ):
            raise ConfigError(
                f"agents: expected a positive integer agent id, got {self.agent_id!r}"
            )
        if self.kind not in ACTUATOR_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {self.kind!r}"
            )
        a = frozen_matrix(f"{where}.A", self.A, (None, None))
        n = a.shape[0]
        if a.shape != (n, n):
            raise ConfigError(f"{where}.A: expected a square matrix, got {a.shape[0]}x{a.shape[1]}")
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "B_u", frozen_matrix(f"{where}.B_u", self.B_u, (n, 1)))
        object.__setattr__(self, "B_d", frozen_matrix(f"{where}.B_d", self.B_d, (n, 1)))
        object.__setattr__(self, "B_f", frozen_matrix(f"{where}.B_f", self.B_f, (n, 1)))
        object.__setattr__(self, "C", frozen_matrix(f"{where}.C", self.C, (1, n)))
        for label, value in (
            ("position_resolution", self.position_resolution),
            ("disturbance_bound", self.disturbance_bound),
        ):
            if not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{where}.{label}: expected a positive number, got {value!r}")
        if self.require_stable:
            eigenvalues = np.linalg.eigvals(a)
            worst = float(np.max(eigenvalues.real))
            if worst >= 0.0:
                raise ConfigError(
                    f"{where}.A: expected a stable matrix (all eigenvalues with negative real"
                    f" part; the paper assumes stable agents), got an eigenvalue with real part"
                    f" {worst:.6g}"
                )

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def dc_gain(self, which: Literal["u", "d", "f"] = "u") -> float:
        """Steady-state position per unit of ``u``, ``d`` or ``f`` (``-C A^-1 B``)."""
        b = {"u": self.B_u, "d": self.B_d, "f": self.B_f}[which]
        return float((-self.C @ np.linalg.solve(self.A, b)).item())

    def as_dict(self) -> dict[str, object]:
        """Plain-data form (used for hashing and artifacts)."""
        return {
            "agent_id": self.agent_id,
            "kind": self.kind,
            "A": self.A.tolist(),
            "B_u": self.B_u.tolist(),
            "B_d": self.B_d.tolist(),
            "B_f": self.B_f.tolist(),
            "C": self.C.tolist(),
            "position_resolution": self.position_resolution,
            "disturbance_bound": self.disturbance_bound,
        }


def stable_hash(payload: object) -> str:
    """SHA-256 of the canonical JSON of ``payload`` (sorted keys, repr-exact floats)."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
