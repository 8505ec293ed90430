"""Loading the system configuration (YAML) into validated, frozen values.

This module is the edge where files become values; the numeric core never imports ``yaml``.
"""

from __future__ import annotations

import math
import reprlib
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
MAX_AGENT_ID = 255
"""Agent ids are 1..255 (the DBC names frames by agent; nothing needs more)."""


MAX_YAML_VALUES = 100_000
"""Values a YAML file may hold once its aliases are expanded. The project's files hold a few
hundred; a file of nested aliases (an "alias bomb") expands to billions and is refused before
anything is built from it."""


def read_text(path: Path | str, what: str = "file") -> str:
    """The UTF-8 text of ``path``; I/O problems and other encodings become :class:`ConfigError`
    naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the {what} ({exc.strerror})") from exc
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"{p}: expected UTF-8 text, got byte 0x{raw[exc.start]:02x} on line {line}"
            f" (offset {exc.start}): not a {what}?"
        ) from exc


def read_yaml(path: Path | str) -> Any:
    """Parse a YAML file (``yaml.safe_load``'s types), turning I/O, encoding and syntax problems
    into a one-line :class:`ConfigError`.

    Aliases are allowed, but the document is refused when it would expand to more than
    :data:`MAX_YAML_VALUES` values (counted on the composed node graph, without expanding it).
    """
    p = Path(path)
    text = read_text(p, "YAML file")
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        size = _expanded_size(node)
        if size > MAX_YAML_VALUES:
            raise ConfigError(
                f"{p}: expected at most {MAX_YAML_VALUES:,} values with its aliases expanded,"
                f" got {'a recursive alias' if size == math.inf else f'{size:,.0f}'}"
            )
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = " ".join(str(exc.problem or exc.context or "").split())
        raise ConfigError(f"{p}: not valid YAML{at}: {problem}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {' '.join(str(exc).split())}") from exc
    except RecursionError as exc:
        raise ConfigError(f"{p}: not valid YAML: nested too deeply") from exc
    finally:
        loader.dispose()


def _expanded_size(root: yaml.Node) -> float:
    """Values under ``root`` with every alias expanded (``inf`` for a recursive alias), in
    O(nodes): an aliased node is one object in the graph, sized once."""
    sizes: dict[int, float] = {}
    busy: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if key in sizes:
            continue
        children: list[yaml.Node] = []
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        if children_done:
            busy.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in children)
            continue
        if key in busy:  # reached again while its own children are pending: a cycle
            return math.inf
        busy.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in sizes)
    return sizes[id(root)]


_SHOWN = reprlib.Repr()
_SHOWN.maxstring = _SHOWN.maxother = 60
_SHOWN.maxlist = _SHOWN.maxtuple = _SHOWN.maxdict = _SHOWN.maxset = 6
_SHOWN.maxlevel = 3


def shown(value: Any) -> str:
    """``repr(value)``, shortened: what an error message shows of a value read from a file."""
    return _SHOWN.repr(value)


def preset_path(name: str = DEFAULT_PRESET) -> Path:
    """Path of a preset shipped inside the package (``gateway/presets``)."""
    return Path(str(resources.files("gateway") / "presets" / name))


SYSTEM_KEYS = {"frame_period", "agents", "topology", "paper"}
PAPER_KEYS = {"alpha", "phi", "lambdas"}


def load_system(path: Path | str | None = None) -> SystemConfig:
    """Load a system configuration; ``None`` loads the paper preset shipped in the package.

    A file may start from another with ``base: <file>`` (a path relative to it, or the name of
    a preset shipped in the package) and override top-level fields, e.g. ``frame_period``.
    Every file's top-level fields are checked: an unknown one (a typo) is refused, naming the
    file it is in.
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


def _with_base(source: Path, data: Any, depth: int) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{source}: expected a mapping of configuration fields at the top level,"
            f" got {type(data).__name__}"
        )
    try:
        check_keys(data, SYSTEM_KEYS | {"base"}, "config")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc
    if "base" not in data:
        return dict(data)
    if depth > 4:
        raise ConfigError(f"{source}: base: expected at most 5 levels of base files")
    name = data["base"]
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(
            f"{source}: base: expected the name of a preset or a file next to it, got {shown(name)}"
        )
    near = source.parent / name
    base_path = near if near.is_file() else preset_path(name)
    if not base_path.is_file():
        raise ConfigError(
            f"{source}: base: expected a file next to it or a preset in the package, got {name!r}"
        )
    merged = _with_base(base_path, read_yaml(base_path), depth + 1)
    merged.update({k: v for k, v in data.items() if k != "base"})
    return merged


def require(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in mapping:
        raise ConfigError(f"{where}: missing required field '{key}'")
    return mapping[key]


def as_number(value: Any, where: str) -> float:
    """A finite number (an int or a float; NaN and infinities are refused)."""
    # PyYAML reads 1e10 (no dot, no exponent sign) as a string: accept numeric strings.
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the floats
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{where}: expected a finite number, got {shown(value)}")
    return number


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
    check_keys(data, SYSTEM_KEYS, "config")
    dt = as_number(require(data, "frame_period", "config"), "frame_period")
    raw_agents = require(data, "agents", "config")
    if not isinstance(raw_agents, list) or not raw_agents:
        raise ConfigError(f"agents: expected a non-empty list of agents, got {shown(raw_agents)}")
    models: dict[int, AgentModel] = {}
    bandwidth: dict[int, float] = {}
    for index, entry in enumerate(raw_agents):
        where = f"agents[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {shown(entry)}")
        agent_id = require(entry, "id", where)
        if (
            isinstance(agent_id, bool)
            or not isinstance(agent_id, int)
            or not 1 <= agent_id <= MAX_AGENT_ID
        ):
            raise ConfigError(
                f"{where}.id: expected an integer 1..{MAX_AGENT_ID}, got {shown(agent_id)}"
            )
        where = f"agents.{agent_id}"
        if agent_id in models:
            raise ConfigError(f"{where}: duplicate agent id")
        check_keys(entry, AGENT_KEYS, where)
        kind = require(entry, "kind", where)
        if not isinstance(kind, str) or kind not in ACTUATOR_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {shown(kind)}"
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
                    f" or 'paper', got {shown(params)}"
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
            f"topology: expected a mapping agent id -> list of agent ids, got {shown(raw)}"
        )
    neighbours: dict[int, tuple[int, ...]] = {}
    for key, value in raw.items():
        agent = _agent_key(key, "topology")
        if not isinstance(value, list):
            raise ConfigError(f"topology.{agent}: expected a list of agent ids, got {shown(value)}")
        neighbours[agent] = tuple(value)
    return Topology(ids, neighbours)


def _agent_key(key: Any, where: str) -> int:
    """A mapping key that names an agent: an integer (``1:``) or its digits (``"1":``)."""
    if isinstance(key, str) and key.strip().isdigit():
        key = int(key)
    if isinstance(key, bool) or not isinstance(key, int) or not 1 <= key <= MAX_AGENT_ID:
        raise ConfigError(
            f"{where}: expected agent ids 1..{MAX_AGENT_ID} as keys, got {shown(key)}"
        )
    return key


def _paper(raw: Any) -> PaperParameters:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"paper: expected a mapping, got {shown(raw)}")
    check_keys(raw, PAPER_KEYS, "paper")
    defaults = PaperParameters()
    lambdas = raw.get("lambdas", list(defaults.lambdas))
    if not isinstance(lambdas, list) or len(lambdas) != 3:
        raise ConfigError(f"paper.lambdas: expected a list of three numbers, got {shown(lambdas)}")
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
SINUSOID_KEYS = {"amplitude", "frequency_hz", "phase"}
ADMISSIBLE_KEYS = {"command_amplitude", "command_band_hz", "disturbance_bandwidth_hz"}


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
    check_keys(data, SCENARIO_KEYS, "scenario")
    duration = as_number(require(data, "duration", "scenario"), "duration")
    faults: list[FaultSpec] = []
    raw_faults = data.get("faults") or []
    if not isinstance(raw_faults, list):
        raise ConfigError(f"faults: expected a list of faults, got {shown(raw_faults)}")
    for index, entry in enumerate(raw_faults):
        where = f"faults[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {shown(entry)}")
        check_keys(entry, FAULT_KEYS, where)
        agent = require(entry, "agent", where)
        if isinstance(agent, bool) or not isinstance(agent, int):
            raise ConfigError(f"{where}.agent: expected an agent id, got {shown(agent)}")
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
            f"commands: expected a mapping agent id -> sinusoids, got {shown(raw_commands)}"
        )
    for key, parts in raw_commands.items():
        agent = _agent_key(key, "commands")
        where = f"commands.{agent}"
        if not isinstance(parts, list):
            raise ConfigError(f"{where}: expected a list of sinusoids, got {shown(parts)}")
        sines = []
        for n, part in enumerate(parts):
            if not isinstance(part, Mapping):
                raise ConfigError(f"{where}[{n}]: expected a mapping, got {shown(part)}")
            check_keys(part, SINUSOID_KEYS, f"{where}[{n}]")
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
        commands[agent] = tuple(sines)
    raw_adm = data.get("admissible") or {}
    if not isinstance(raw_adm, Mapping):
        raise ConfigError(f"admissible: expected a mapping, got {shown(raw_adm)}")
    check_keys(raw_adm, ADMISSIBLE_KEYS, "admissible")
    defaults = AdmissibleSet()
    band = raw_adm.get("command_band_hz", list(defaults.command_band_hz))
    if not isinstance(band, list) or len(band) != 2:
        raise ConfigError(f"admissible.command_band_hz: expected [low, high], got {shown(band)}")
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
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {shown(seed)}")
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
        raise ConfigError(f"{where}: expected a list of rules, got {shown(data)}")
    return tuple(bus_fault_rule(entry, f"{where}[{index}]") for index, entry in enumerate(data))


def bus_fault_rule(entry: Any, where: str) -> BusFaultRule:
    """One rule of a ``bus_faults:`` list (see :func:`bus_faults_from_list`)."""
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where}: expected a mapping with kind and frame, got {shown(entry)}")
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
        raise ConfigError(f"{where}: expected an integer, got {shown(value)}")
    return value


def as_mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {shown(value)}")
    return value


def check_keys(data: Mapping[Any, Any], known: set[str], where: str) -> None:
    """Refuse the fields of ``data`` that are not ``known`` (typos are never ignored)."""
    unknown = sorted(shown(k) if not isinstance(k, str) else k for k in data if k not in known)
    if unknown:
        raise ConfigError(f"{where}: unknown fields {unknown}; known: {sorted(known)}")
