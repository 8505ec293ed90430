"""Loading the system configuration (YAML) into validated, frozen values.

This module is the edge where files become values; the numeric core never imports ``yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from gateway.baselines import METHODS
from gateway.builders import build_from_parameters, paper_parameters, scaled_parameters
from gateway.campaign import Campaign, FaultFamily, SeedSet
from gateway.decision import Persistence
from gateway.errors import ConfigError
from gateway.models import ACTUATOR_KINDS, AgentModel
from gateway.scenario import FAULT_KINDS, AdmissibleSet, FaultSpec, Scenario, Sinusoid
from gateway.system import PaperParameters, SystemConfig
from gateway.topology import Topology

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


def _require(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in mapping:
        raise ConfigError(f"{where}: missing required field '{key}'")
    return mapping[key]


def _number(value: Any, where: str) -> float:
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
    dt = _number(_require(data, "frame_period", "config"), "frame_period")
    raw_agents = _require(data, "agents", "config")
    if not isinstance(raw_agents, list) or not raw_agents:
        raise ConfigError(f"agents: expected a non-empty list of agents, got {raw_agents!r}")
    models: dict[int, AgentModel] = {}
    bandwidth: dict[int, float] = {}
    for index, entry in enumerate(raw_agents):
        where = f"agents[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {entry!r}")
        agent_id = _require(entry, "id", where)
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise ConfigError(f"{where}.id: expected a positive integer, got {agent_id!r}")
        where = f"agents.{agent_id}"
        if agent_id in models:
            raise ConfigError(f"{where}: duplicate agent id")
        unknown = sorted(set(entry) - AGENT_KEYS)
        if unknown:
            raise ConfigError(f"{where}: unknown fields {unknown}; known: {sorted(AGENT_KEYS)}")
        kind = _require(entry, "kind", where)
        if kind not in ACTUATOR_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {kind!r}"
            )
        resolution = _number(
            _require(entry, "position_resolution", where), f"{where}.position_resolution"
        )
        bound = _number(_require(entry, "disturbance_bound", where), f"{where}.disturbance_bound")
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
            b_u = _require(entry, "B_u", where)
            models[agent_id] = AgentModel(
                agent_id=agent_id,
                kind=kind,
                A=_require(entry, "A", where),
                B_u=b_u,
                B_d=_require(entry, "B_d", where),
                B_f=entry.get("B_f", b_u),  # the paper: B_f = B_u
                C=_require(entry, "C", where),
                position_resolution=resolution,
                disturbance_bound=bound,
                name=name,
            )
        bandwidth[agent_id] = _number(
            _require(entry, "reference_bandwidth_hz", where), f"{where}.reference_bandwidth_hz"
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
        alpha=_number(raw.get("alpha", defaults.alpha), "paper.alpha"),
        phi=_number(raw.get("phi", defaults.phi), "paper.phi"),
        lambdas=(
            _number(lambdas[0], "paper.lambdas[0]"),
            _number(lambdas[1], "paper.lambdas[1]"),
            _number(lambdas[2], "paper.lambdas[2]"),
        ),
    )


# --- scenarios -------------------------------------------------------------------------------

SCENARIO_KEYS = {"name", "description", "duration", "seed", "commands", "faults", "admissible"}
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
    duration = _number(_require(data, "duration", "scenario"), "duration")
    faults: list[FaultSpec] = []
    for index, entry in enumerate(data.get("faults") or []):
        where = f"faults[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {entry!r}")
        bad = sorted(set(entry) - FAULT_KEYS)
        if bad:
            raise ConfigError(f"{where}: unknown fields {bad}; known: {sorted(FAULT_KEYS)}")
        agent = _require(entry, "agent", where)
        if isinstance(agent, bool) or not isinstance(agent, int):
            raise ConfigError(f"{where}.agent: expected an agent id, got {agent!r}")
        end = entry.get("end")
        faults.append(
            FaultSpec(
                agent=agent,
                kind=_require(entry, "kind", where),
                onset=_number(_require(entry, "onset", where), f"{where}.onset"),
                size=_number(_require(entry, "size", where), f"{where}.size"),
                ramp_time=_number(entry.get("ramp_time", 1.0), f"{where}.ramp_time"),
                end=None if end is None else _number(end, f"{where}.end"),
                frequency_hz=_number(entry.get("frequency_hz", 1.0), f"{where}.frequency_hz"),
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
                    amplitude=_number(
                        _require(part, "amplitude", f"{where}[{n}]"), f"{where}[{n}].amplitude"
                    ),
                    frequency_hz=_number(
                        _require(part, "frequency_hz", f"{where}[{n}]"),
                        f"{where}[{n}].frequency_hz",
                    ),
                    phase=_number(part.get("phase", 0.0), f"{where}[{n}].phase"),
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
        command_amplitude=_number(
            raw_adm.get("command_amplitude", defaults.command_amplitude),
            "admissible.command_amplitude",
        ),
        command_band_hz=(
            _number(band[0], "admissible.command_band_hz[0]"),
            _number(band[1], "admissible.command_band_hz[1]"),
        ),
        disturbance_bandwidth_hz=_number(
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
    )


CAMPAIGN_KEYS = {
    "name",
    "description",
    "system",
    "duration",
    "onset",
    "fault_duration",
    "warmup",
    "margin",
    "false_alarm_target",
    "disturbance",
    "persistence",
    "seeds",
    "faults",
    "agents",
    "methods",
    "paper",
}
FAMILY_KEYS = {"kind", "sizes", "ramp_time", "frequency_hz"}
SEED_KEYS = {"first", "count", "duration"}


# --- campaigns ------------------------------------------------------------------------------------


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    return value


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return value


def _keys(data: Mapping[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown fields {unknown}; known: {sorted(known)}")


def _seed_set(raw: Any, where: str, default_duration: float) -> SeedSet:
    data = _mapping(raw, where)
    _keys(data, SEED_KEYS, where)
    for key in ("first", "count"):
        if key not in data:
            raise ConfigError(f"{where}: missing required field '{key}'")
    count = _int(data["count"], f"{where}.count")
    if count < 1:
        raise ConfigError(f"{where}.count: expected at least 1 seed, got {count}")
    duration = _number(data.get("duration", default_duration), f"{where}.duration")
    if not duration > 0:
        raise ConfigError(f"{where}.duration: expected a positive time in s, got {duration!r}")
    return SeedSet(_int(data["first"], f"{where}.first"), count, duration)


def _family(raw: Any, where: str) -> FaultFamily:
    data = _mapping(raw, where)
    _keys(data, FAMILY_KEYS, where)
    kind = data.get("kind")
    if kind not in FAULT_KINDS:
        raise ConfigError(f"{where}.kind: expected one of {list(FAULT_KINDS)}, got {kind!r}")
    sizes_raw = data.get("sizes")
    if not isinstance(sizes_raw, list) or not sizes_raw:
        raise ConfigError(f"{where}.sizes: expected a non-empty list of sizes, got {sizes_raw!r}")
    sizes = tuple(_number(s, f"{where}.sizes[{n}]") for n, s in enumerate(sizes_raw))
    if len(set(sizes)) != len(sizes):
        raise ConfigError(f"{where}.sizes: expected distinct sizes, got {list(sizes)}")
    return FaultFamily(
        kind=kind,
        sizes=sizes,
        ramp_time=_number(data.get("ramp_time", 1.0), f"{where}.ramp_time"),
        frequency_hz=_number(data.get("frequency_hz", 1.0), f"{where}.frequency_hz"),
    )


def load_campaign(path: Path | str) -> Campaign:
    """Load a campaign file (``hil-fdi evaluate CAMPAIGN.yaml``)."""
    source = Path(path)
    try:
        return campaign_from_mapping(read_yaml(source))
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def resolve_system(campaign: Campaign, campaign_path: Path | str | None) -> Path:
    """The campaign's ``system:``: a file relative to the campaign file, or a preset name."""
    name = campaign.system
    if campaign_path is not None:
        near = Path(campaign_path).parent / name
        if near.is_file():
            return near
    for candidate in (preset_path(name), preset_path(name + ".yaml")):
        if candidate.is_file():
            return candidate
    if Path(name).is_file():
        return Path(name)
    raise ConfigError(
        f"system: expected a preset name (e.g. 'paper') or a file next to the campaign,"
        f" got {name!r}"
    )


def campaign_from_mapping(data: Any) -> Campaign:
    """Validate a parsed campaign file."""
    top = _mapping(data, "campaign")
    _keys(top, CAMPAIGN_KEYS, "campaign")
    for key in ("system", "duration", "onset", "seeds", "faults"):
        if key not in top:
            raise ConfigError(f"campaign: missing required field '{key}'")
    duration = _number(top["duration"], "duration")
    seeds = _mapping(top["seeds"], "seeds")
    _keys(seeds, {"faults", "calibration", "validation"}, "seeds")
    for key in ("faults", "calibration", "validation"):
        if key not in seeds:
            raise ConfigError(f"seeds: missing required field '{key}'")
    faults_raw = top["faults"]
    if not isinstance(faults_raw, list):
        raise ConfigError(f"faults: expected a list of fault families, got {faults_raw!r}")
    methods_raw = top.get("methods", list(METHODS))
    if not isinstance(methods_raw, list) or not methods_raw:
        raise ConfigError(f"methods: expected a list out of {list(METHODS)}, got {methods_raw!r}")
    for m in methods_raw:
        if m not in METHODS:
            raise ConfigError(f"methods: expected names out of {list(METHODS)}, got {m!r}")
    agents_raw = top.get("agents")
    agents: tuple[int, ...] | None = None
    if agents_raw is not None:
        if not isinstance(agents_raw, list):
            raise ConfigError(f"agents: expected a list of agent ids, got {agents_raw!r}")
        agents = tuple(_int(a, f"agents[{n}]") for n, a in enumerate(agents_raw))
    persistence_raw = str(top.get("persistence", "3/5"))
    try:
        k, n = (int(v) for v in persistence_raw.split("/"))
    except ValueError as exc:
        raise ConfigError(
            f"persistence: expected K/N such as 3/5, got {persistence_raw!r}"
        ) from exc
    paper = _mapping(top.get("paper", {}), "paper")
    _keys(paper, {"alpha", "phi"}, "paper")
    fault_duration = top.get("fault_duration")
    if "margin" in top and "false_alarm_target" in top:
        raise ConfigError(
            "campaign: expected one threshold rule, 'margin' (sup/inf widened) or"
            " 'false_alarm_target' (alarms per hour), got both"
        )
    target = top.get("false_alarm_target")
    return Campaign(
        name=str(top.get("name", "campaign")),
        description=str(top.get("description", "")),
        system=str(top["system"]),
        duration=duration,
        onset=_number(top["onset"], "onset"),
        fault_duration=None
        if fault_duration is None
        else _number(fault_duration, "fault_duration"),
        warmup=_number(top.get("warmup", 1.0), "warmup"),
        margin=_number(top.get("margin", 0.25), "margin"),
        false_alarm_target=None if target is None else _number(target, "false_alarm_target"),
        disturbance=top.get("disturbance", "clipped"),
        persistence=Persistence(k, n),
        faults=tuple(_family(f, f"faults[{n}]") for n, f in enumerate(faults_raw)),
        fault_seeds=_seed_set(seeds["faults"], "seeds.faults", duration),
        calibration=_seed_set(seeds["calibration"], "seeds.calibration", duration),
        validation=_seed_set(seeds["validation"], "seeds.validation", duration),
        methods=tuple(methods_raw),
        agents=agents,
        paper_alpha=_number(paper.get("alpha", 0.01), "paper.alpha"),
        paper_phi=_number(paper.get("phi", 5e6), "paper.phi"),
    )
