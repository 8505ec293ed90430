"""The three actuator kinds by name: parameters and agents from a plain mapping (a file)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, fields
from typing import Any, Final

from gateway.errors import ConfigError
from gateway.model.actuators.eha import EHAParameters, build_eha
from gateway.model.actuators.ehsa import EHSAParameters, build_ehsa
from gateway.model.actuators.ema import EMAParameters, build_ema
from gateway.model.agents import ACTUATOR_KINDS, AgentModel

ActuatorParameters = EMAParameters | EHSAParameters | EHAParameters

_PARAMETER_TYPES: Final[
    dict[str, type[EMAParameters] | type[EHSAParameters] | type[EHAParameters]]
] = {"EMA": EMAParameters, "EHSA": EHSAParameters, "EHA": EHAParameters}


def parameters_from_mapping(
    kind: str, params_mapping: Mapping[str, object], *, where: str = ""
) -> ActuatorParameters:
    """Build the parameter object of actuator ``kind`` from a plain mapping.

    Parameters
    ----------
    kind:
        ``"EMA"``, ``"EHSA"`` or ``"EHA"``.
    params_mapping:
        Parameter name to value, with exactly the field names of the parameter type (fields
        with a default may be left out).
    where:
        Prefix for error messages, e.g. ``"agents.2"``; messages then read
        ``agents.2.ehsa.V_H: expected a positive number, got -1.0``.

    Returns
    -------
    EMAParameters | EHSAParameters | EHAParameters
        The validated parameters.

    Raises
    ------
    ConfigError
        Unknown kind (the message lists the known kinds), a mapping that is not one, unknown or
        missing keys (named in the message), or an invalid value.
    """
    prefix = f"{where}." if where else ""
    if not isinstance(kind, str) or kind not in _PARAMETER_TYPES:
        raise ConfigError(
            f"{prefix}kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {kind!r}"
        )
    params_type = _PARAMETER_TYPES[kind]
    section = f"{prefix}{params_type._SECTION}"
    if not isinstance(params_mapping, Mapping):
        raise ConfigError(
            f"{section}: expected a mapping of parameter names to numbers, got {params_mapping!r}"
        )
    known = [f.name for f in fields(params_type)]
    required = [
        f.name for f in fields(params_type) if f.default is MISSING and f.default_factory is MISSING
    ]
    unknown = [key for key in params_mapping if key not in known]
    if unknown:
        raise ConfigError(
            f"{section}: expected parameters among {', '.join(known)}, got unknown"
            f" {', '.join(repr(key) for key in unknown)}"
        )
    missing = [label for label in required if label not in params_mapping]
    if missing:
        raise ConfigError(
            f"{section}: expected parameters {', '.join(required)}, missing {', '.join(missing)}"
        )
    arguments: dict[str, Any] = dict(params_mapping)
    try:
        return params_type(**arguments)
    except ConfigError as exc:
        if not prefix:
            raise
        raise ConfigError(f"{prefix}{exc}") from exc


def build_from_parameters(
    agent_id: int,
    kind: str,
    params_mapping: Mapping[str, object],
    *,
    position_resolution: float,
    disturbance_bound: float,
    name: str = "",
    require_stable: bool = True,
) -> AgentModel:
    """Build an agent of actuator ``kind`` from a plain mapping of datasheet values.

    Parameters
    ----------
    agent_id:
        The agent's number, 1-based as in the paper; error messages start with
        ``agents.<agent_id>``.
    kind:
        ``"EMA"``, ``"EHSA"`` or ``"EHA"``.
    params_mapping:
        Field names of :class:`EMAParameters`, :class:`EHSAParameters` or
        :class:`EHAParameters` to values.
    position_resolution, disturbance_bound, name, require_stable:
        Passed to :class:`~gateway.model.agents.AgentModel`.

    Returns
    -------
    AgentModel
        The agent built by :func:`build_ema`, :func:`build_ehsa` or :func:`build_eha`.

    Raises
    ------
    ConfigError
        See :func:`parameters_from_mapping`; also if the model is invalid (e.g. unstable).
    """
    params = parameters_from_mapping(kind, params_mapping, where=f"agents.{agent_id}")
    if isinstance(params, EMAParameters):
        return build_ema(
            agent_id,
            params,
            position_resolution=position_resolution,
            disturbance_bound=disturbance_bound,
            name=name,
            require_stable=require_stable,
        )
    if isinstance(params, EHSAParameters):
        return build_ehsa(
            agent_id,
            params,
            position_resolution=position_resolution,
            disturbance_bound=disturbance_bound,
            name=name,
            require_stable=require_stable,
        )
    return build_eha(
        agent_id,
        params,
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )
