"""Loading the system configuration (YAML) into validated, frozen values.

This module is the edge where files become values; the numeric core never imports ``yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from gateway.errors import ConfigError
from gateway.model.actuators import build_from_parameters, paper_parameters, scaled_parameters
from gateway.model.agents import ACTUATOR_KINDS, AgentModel
from gateway.model.system import PaperParameters, SystemConfig
from gateway.model.topology import Topology
from gateway.sim.bus_faults import RULE_FIELDS, BusFaultRule
from gateway.sim.scenario import AdmissibleSet, FaultSpec, Scenario, Sinusoid

DEFAULT_PRESET = "paper.yaml"


def read_yaml(path: Path | str) -> Any:
    """Parse a YAML file, turning I/O and syntax problems into :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from exc


def preset_path(name: str = DEFAULT_PRESET) -> Path:
    """Path of a preset shipped inside the package (``gateway/presets``)."""
    return Path(str(resources.files("gateway") / "presets" / name))


def load_system(path: Path | str | None = None) -> SystemConfig:
    """Load a system configuration; ``None`` loads the paper preset shipped in the package.

    A file may start from another with ``base: <file>`` (a path relative to it, or the name of
    a preset shipped in the package) and override top-level fields, e.g. ``frame_period``.
    """
    source = Path(path) if path is not None else preset_path()
    data = _with_base(source, read_yaml(source), depth=0)
    try:
        return system_from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


# The parameter that six.yaml varies between two actuators of one kind (a manufacturing tolerance).
_TOLERANCE_PARAMETER = {"EMA": "R_EM", "EHSA": "K_Q", "EHA": "R_EH"}
SWEEP_TOPOLOGIES = ("complete", "ring")


def replicated_system(agents: int, topology: str = "complete") -> SystemConfig:
    """``agents`` actuators made from ``six.yaml``'s six, for measuring how the design scales.

    Agent ``i`` is ``six.yaml``'s agent ``(i - 1) % 6 + 1``; in its ``r``-th repetition
    (``r = (i - 1) // 6``) the parameter that ``six.yaml`` varies for its kind (``R_EM``,
    ``K_Q`` or ``R_EH``) is multiplied by a further ``1 + 0.01 r``, so that no two agents are
    identical. ``topology`` is ``"complete"`` (every agent sees every other) or ``"ring"``
    (agent ``i`` sees ``i + 1`` and ``i - 1``, modulo ``agents``; with two agents, the other).
    """
    if isinstance(agents, bool) or not isinstance(agents, int) or agents < 2:
        raise ConfigError(f"agents: expected an integer of at least 2, got {agents!r}")
    if topology not in SWEEP_TOPOLOGIES:
        raise ConfigError(
            f"topology: expected one of {', '.join(SWEEP_TOPOLOGIES)}, got {topology!r}"
        )
    data = dict(read_yaml(preset_path("six.yaml")))
    templates = data["agents"]
    entries = []
    for i in range(1, agents + 1):
        entry = dict(templates[(i - 1) % len(templates)])
        repetition = (i - 1) // len(templates)
        if repetition:
            name = _TOLERANCE_PARAMETER[entry["kind"]]
            scale = dict(entry.get("parameter_scale", {}))
            scale[name] = float(scale.get(name, 1.0)) * (1.0 + 0.01 * repetition)
            entry["parameter_scale"] = scale
            entry["name"] = f"{entry['name']} #{repetition + 1}"
        entry["id"] = i
        entries.append(entry)
    data["agents"] = entries
    if topology == "complete":
        data.pop("topology", None)
    else:
        ring = {i: [i % agents + 1, (i - 2) % agents + 1] for i in range(1, agents + 1)}
        data["topology"] = {i: list(dict.fromkeys(seen)) for i, seen in ring.items()}
    return system_from_mapping(data)


def _with_base(source: Path, data: Any, depth: int) -> Any:
    if not isinstance(data, Mapping) or "base" not in data:
        return data
    if depth > 4:
        raise ConfigError(f"{source}: base: expected at most 5 levels of base files")
    name = str(data["base"])
    base_path = (source.parent / name) if (source.parent / name).exists() else preset_path(name)
    if not base_path.exists():
        raise ConfigError(
            f"{source}: base: expected a file next to it or a preset in the package, got {name!r}"
        )
    merged = dict(_with_base(base_path, read_yaml(base_path), depth + 1))
    merged.update({k: v for k, v in data.items() if k != "base"})
    return merged


def require(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in mapping:
        raise ConfigError(f"{where}: missing required field '{key}'")
    return mapping[key]


def as_number(value: Any, where: str) -> float:
    # PyYAML reads 1e10 (no dot, no exponent sign) as a string: accept numeric strings.
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)


AGENT_KEYS = {
    "id",
    "name",
    "kind",
    "A",
    "B_u",
    "B_d",
    "B_f",
    "C",
    "parameters",
    "parameter_scale",
    "position_resolution",
    "disturbance_bound",
    "reference_bandwidth_hz",
}


def system_from_mapping(data: Any) -> SystemConfig:
    """Validate a parsed configuration mapping into a :class:`SystemConfig`."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a mapping at the top level, got {type(data).__name__}")
    dt = as_number(require(data, "frame_period", "config"), "frame_period")
    raw_agents = require(data, "agents", "config")
    if not isinstance(raw_agents, list) or not raw_agents:
        raise ConfigError(f"agents: expected a non-empty list of agents, got {raw_agents!r}")
    models: dict[int, AgentModel] = {}
    bandwidth: dict[int, float] = {}
    for index, entry in enumerate(raw_agents):
        where = f"agents[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {entry!r}")
        agent_id = require(entry, "id", where)
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise ConfigError(f"{where}.id: expected a positive integer, got {agent_id!r}")
        where = f"agents.{agent_id}"
        if agent_id in models:
            raise ConfigError(f"{where}: duplicate agent id")
        unknown = sorted(set(entry) - AGENT_KEYS)
        if unknown:
            raise ConfigError(f"{where}: unknown fields {unknown}; known: {sorted(AGENT_KEYS)}")
        kind = require(entry, "kind", where)
        if kind not in ACTUATOR_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {kind!r}"
            )
        resolution = as_number(
            require(entry, "position_resolution", where), f"{where}.position_resolution"
        )
        bound = as_number(require(entry, "disturbance_bound", where), f"{where}.disturbance_bound")
        name = str(entry.get("name", f"{kind} {agent_id}"))
        if "parameters" in entry:
            if any(key in entry for key in ("A", "B_u", "B_d", "B_f", "C")):
                raise ConfigError(f"{where}: give either 'parameters' or matrices, not both")
            params = entry["parameters"]
            if params == "paper":
                params = paper_parameters(kind)
            elif not isinstance(params, Mapping):
                raise ConfigError(
                    f"{where}.parameters: expected a mapping of parameter names to numbers"
                    f" or 'paper', got {params!r}"
                )
            if "parameter_scale" in entry:
                params = scaled_parameters(params, entry["parameter_scale"], where=where)
            models[agent_id] = build_from_parameters(
                agent_id,
                kind,
                params,
                position_resolution=resolution,
                disturbance_bound=bound,
                name=name,
            )
        elif "parameter_scale" in entry:
            raise ConfigError(f"{where}.parameter_scale: only with 'parameters', not matrices")
        else:
            b_u = require(entry, "B_u", where)
            models[agent_id] = AgentModel(
                agent_id=agent_id,
                kind=kind,
                A=require(entry, "A", where),
                B_u=b_u,
                B_d=require(entry, "B_d", where),
                B_f=entry.get("B_f", b_u),  # the paper: B_f = B_u
                C=require(entry, "C", where),
                position_resolution=resolution,
                disturbance_bound=bound,
                name=name,
            )
        bandwidth[agent_id] = as_number(
            require(entry, "reference_bandwidth_hz", where), f"{where}.reference_bandwidth_hz"
        )
    topology = _topology(data.get("topology"), tuple(models))
    paper = _paper(data.get("paper", {}))
    return SystemConfig(dt, models, topology, bandwidth, paper)


def _topology(raw: Any, ids: tuple[int, ...]) -> Topology:
    if raw is None:
        return Topology.complete(ids)
    if not isinstance(raw, Mapping):
        raise ConfigError(
            f"topology: expected a mapping agent id -> list of agent ids, got {raw!r}"
        )
    neighbours: dict[int, tuple[int, ...]] = {}
    for key, value in raw.items():
        try:
            agent = int(key)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"topology: expected agent ids as keys, got {key!r}") from exc
        if not isinstance(value, list):
            raise ConfigError(f"topology.{agent}: expected a list of agent ids, got {value!r}")
        neighbours[agent] = tuple(value)
    return Topology(ids, neighbours)


def _paper(raw: Any) -> PaperParameters:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"paper: expected a mapping, got {raw!r}")
    defaults = PaperParameters()
    lambdas = raw.get("lambdas", list(defaults.lambdas))
    if not isinstance(lambdas, list) or len(lambdas) != 3:
        raise ConfigError(f"paper.lambdas: expected a list of three numbers, got {lambdas!r}")
    return PaperParameters(
        alpha=as_number(raw.get("alpha", defaults.alpha), "paper.alpha"),
        phi=as_number(raw.get("phi", defaults.phi), "paper.phi"),
        lambdas=(
            as_number(lambdas[0], "paper.lambdas[0]"),
            as_number(lambdas[1], "paper.lambdas[1]"),
            as_number(lambdas[2], "paper.lambdas[2]"),
        ),
    )


# --- scenarios -------------------------------------------------------------------------------

SCENARIO_KEYS = {
    "name",
    "description",
    "duration",
    "seed",
    "commands",
    "faults",
    "admissible",
    "bus_faults",
}
FAULT_KEYS = {"agent", "kind", "onset", "size", "ramp_time", "end", "frequency_hz"}


def load_scenario(path: Path | str | None = None) -> Scenario:
    """Load a scenario file; ``None`` loads the paper scenario shipped in the package."""
    source = Path(path) if path is not None else preset_path(DEFAULT_SCENARIO)
    try:
        return scenario_from_mapping(read_yaml(source))
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


DEFAULT_SCENARIO = "scenario_paper.yaml"


def scenario_from_mapping(data: Any) -> Scenario:
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a mapping at the top level, got {type(data).__name__}")
    unknown = sorted(set(data) - SCENARIO_KEYS)
    if unknown:
        raise ConfigError(f"unknown fields {unknown}; known: {sorted(SCENARIO_KEYS)}")
    duration = as_number(require(data, "duration", "scenario"), "duration")
    faults: list[FaultSpec] = []
    for index, entry in enumerate(data.get("faults") or []):
        where = f"faults[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {entry!r}")
        bad = sorted(set(entry) - FAULT_KEYS)
        if bad:
            raise ConfigError(f"{where}: unknown fields {bad}; known: {sorted(FAULT_KEYS)}")
        agent = require(entry, "agent", where)
        if isinstance(agent, bool) or not isinstance(agent, int):
            raise ConfigError(f"{where}.agent: expected an agent id, got {agent!r}")
        end = entry.get("end")
        faults.append(
            FaultSpec(
                agent=agent,
                kind=require(entry, "kind", where),
                onset=as_number(require(entry, "onset", where), f"{where}.onset"),
                size=as_number(require(entry, "size", where), f"{where}.size"),
                ramp_time=as_number(entry.get("ramp_time", 1.0), f"{where}.ramp_time"),
                end=None if end is None else as_number(end, f"{where}.end"),
                frequency_hz=as_number(entry.get("frequency_hz", 1.0), f"{where}.frequency_hz"),
            )
        )
    commands: dict[int, tuple[Sinusoid, ...]] = {}
    raw_commands = data.get("commands") or {}
    if not isinstance(raw_commands, Mapping):
        raise ConfigError(
            f"commands: expected a mapping agent id -> sinusoids, got {raw_commands!r}"
        )
    for key, parts in raw_commands.items():
        where = f"commands.{key}"
        if not isinstance(parts, list):
            raise ConfigError(f"{where}: expected a list of sinusoids, got {parts!r}")
        sines = []
        for n, part in enumerate(parts):
            if not isinstance(part, Mapping):
                raise ConfigError(f"{where}[{n}]: expected a mapping, got {part!r}")
            sines.append(
                Sinusoid(
                    amplitude=as_number(
                        require(part, "amplitude", f"{where}[{n}]"), f"{where}[{n}].amplitude"
                    ),
                    frequency_hz=as_number(
                        require(part, "frequency_hz", f"{where}[{n}]"),
                        f"{where}[{n}].frequency_hz",
                    ),
                    phase=as_number(part.get("phase", 0.0), f"{where}[{n}].phase"),
                )
            )
        commands[int(key)] = tuple(sines)
    raw_adm = data.get("admissible") or {}
    if not isinstance(raw_adm, Mapping):
        raise ConfigError(f"admissible: expected a mapping, got {raw_adm!r}")
    defaults = AdmissibleSet()
    band = raw_adm.get("command_band_hz", list(defaults.command_band_hz))
    if not isinstance(band, list) or len(band) != 2:
        raise ConfigError(f"admissible.command_band_hz: expected [low, high], got {band!r}")
    admissible = AdmissibleSet(
        command_amplitude=as_number(
            raw_adm.get("command_amplitude", defaults.command_amplitude),
            "admissible.command_amplitude",
        ),
        command_band_hz=(
            as_number(band[0], "admissible.command_band_hz[0]"),
            as_number(band[1], "admissible.command_band_hz[1]"),
        ),
        disturbance_bandwidth_hz=as_number(
            raw_adm.get("disturbance_bandwidth_hz", defaults.disturbance_bandwidth_hz),
            "admissible.disturbance_bandwidth_hz",
        ),
    )
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"seed: expected an integer, got {seed!r}")
    return Scenario(
        name=str(data.get("name", "scenario")),
        duration=duration,
        faults=tuple(faults),
        commands=commands,
        admissible=admissible,
        seed=seed,
        description=str(data.get("description", "")),
        bus_faults=bus_faults_from_list(data.get("bus_faults") or []),
    )


_RULE_INTS = {"from_cycle", "until_cycle", "every", "seed", "cycles", "copies", "alive", "xor"}
_RULE_NUMBERS = {"from_s", "until_s", "probability", "ms", "value", "rate_hz", "duration_s"}


def bus_faults_from_list(data: Any, where: str = "bus_faults") -> tuple[BusFaultRule, ...]:
    """The rules of a ``bus_faults:`` list (a scenario's, or ``hil-fdi inject --faults``).

    Each entry is a mapping with ``kind``, ``frame`` (a DBC name or an id, ``0x112`` or 274)
    and the fields of :class:`BusFaultRule`; a flood's ``payload`` is hex
    (``"DEADBEEF00000000"``, spaces allowed). Errors name the entry:
    ``bus_faults[1].delay ECU_Position_2.cycles: expected an integer >= 1, got 0``.
    """
    if not isinstance(data, list):
        raise ConfigError(f"{where}: expected a list of rules, got {data!r}")
    return tuple(bus_fault_rule(entry, f"{where}[{index}]") for index, entry in enumerate(data))


def bus_fault_rule(entry: Any, where: str) -> BusFaultRule:
    """One rule of a ``bus_faults:`` list (see :func:`bus_faults_from_list`)."""
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where}: expected a mapping with kind and frame, got {entry!r}")
    check_keys(entry, set(RULE_FIELDS), where)
    fields: dict[str, Any] = {}
    for key, raw in entry.items():
        value = raw
        if key in _RULE_NUMBERS and raw is not None:
            value = as_number(raw, f"{where}.{key}")
        elif key in _RULE_INTS and raw is not None:
            value = as_int(raw, f"{where}.{key}")
        elif key == "payload" and raw is not None:
            value = _payload(raw, f"{where}.payload")
        fields[str(key)] = value
    frame = require(entry, "frame", where)
    if isinstance(frame, str) and frame.lower().startswith("0x"):
        try:
            frame = int(frame, 16)
        except ValueError:
            raise ConfigError(
                f"{where}.frame: expected a hex id such as 0x112, got {frame!r}"
            ) from None
    fields["frame"] = frame
    require(entry, "kind", where)
    try:
        return BusFaultRule(**fields)
    except ConfigError as exc:
        text = str(exc)
        prefix = "bus_faults."
        text = f"{where}.{text[len(prefix) :]}" if text.startswith(prefix) else f"{where}: {text}"
        raise ConfigError(text) from exc


def load_bus_faults(path: Path | str) -> tuple[BusFaultRule, ...]:
    """The rules of a YAML file: a list of rules, or a mapping with a ``bus_faults:`` list (a
    scenario file works; its other fields are not read here)."""
    source = Path(path)
    data = read_yaml(source)
    if isinstance(data, Mapping):
        if "bus_faults" not in data:
            raise ConfigError(f"{source}: expected a list of rules or a bus_faults: list, got none")
        data = data["bus_faults"]
    try:
        return bus_faults_from_list(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def bus_fault_from_text(text: str, where: str = "--rule") -> BusFaultRule:
    """One rule written as a YAML flow mapping, ``{kind: drop, frame: ECU_Position_2}``."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: expected a YAML mapping, got {text!r}: {exc}") from exc
    return bus_fault_rule(data, where)


def _payload(value: Any, where: str) -> bytes:
    if not isinstance(value, str):
        # YAML reads 0102 as a number (octal 66): only a string says which bytes are meant.
        raise ConfigError(
            f"{where}: expected hex data bytes as a string, e.g. '0102' in quotes, got {value!r}"
        )
    text = value.replace(" ", "")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise ConfigError(
            f"{where}: expected hex data bytes such as 'DEADBEEF00000000', got {value!r}"
        ) from None


def as_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    return value


def as_mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return value


def check_keys(data: Mapping[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown fields {unknown}; known: {sorted(known)}")
