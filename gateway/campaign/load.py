"""Loading a campaign file (``hil-fdi evaluate CAMPAIGN.yaml``) into a validated :class:`Campaign`.

The system and scenario files are read by :mod:`gateway.store.config`; a campaign names its
system, and that is resolved here, so loading a system never loads the campaign layer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gateway.campaign.baselines import METHODS
from gateway.campaign.spec import Campaign, FaultFamily, SeedSet
from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import (
    DEFAULT_ORDER,
    DEFAULT_OSCILLATION_HZ,
    DEFAULT_OSCILLATION_TIME,
    DEFAULT_SHIFTS,
    CusumSettings,
)
from gateway.sim.scenario import FAULT_KINDS
from gateway.store.config import (
    as_int,
    as_mapping,
    as_number,
    check_keys,
    preset_path,
    read_yaml,
    shown,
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
    "cusum",
}
FAMILY_KEYS = {"kind", "sizes", "ramp_time", "frequency_hz"}
SEED_KEYS = {"first", "count", "duration"}


def _seed_set(raw: Any, where: str, default_duration: float) -> SeedSet:
    data = as_mapping(raw, where)
    check_keys(data, SEED_KEYS, where)
    for key in ("first", "count"):
        if key not in data:
            raise ConfigError(f"{where}: missing required field '{key}'")
    count = as_int(data["count"], f"{where}.count")
    duration = as_number(data.get("duration", default_duration), f"{where}.duration")
    try:
        return SeedSet(as_int(data["first"], f"{where}.first"), count, duration)
    except ConfigError as exc:
        raise ConfigError(f"{where}.{exc}") from exc


def _family(raw: Any, where: str) -> FaultFamily:
    data = as_mapping(raw, where)
    check_keys(data, FAMILY_KEYS, where)
    kind = data.get("kind")
    if kind not in FAULT_KINDS:
        raise ConfigError(f"{where}.kind: expected one of {list(FAULT_KINDS)}, got {shown(kind)}")
    sizes_raw = data.get("sizes")
    if not isinstance(sizes_raw, list) or not sizes_raw:
        raise ConfigError(
            f"{where}.sizes: expected a non-empty list of sizes, got {shown(sizes_raw)}"
        )
    sizes = tuple(as_number(s, f"{where}.sizes[{n}]") for n, s in enumerate(sizes_raw))
    if len(set(sizes)) != len(sizes):
        raise ConfigError(f"{where}.sizes: expected distinct sizes, got {list(sizes)}")
    try:
        return FaultFamily(
            kind=kind,
            sizes=sizes,
            ramp_time=as_number(data.get("ramp_time", 1.0), f"{where}.ramp_time"),
            frequency_hz=as_number(data.get("frequency_hz", 1.0), f"{where}.frequency_hz"),
        )
    except ConfigError as exc:
        raise ConfigError(f"{where}.{exc}") from exc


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
    top = as_mapping(data, "campaign")
    check_keys(top, CAMPAIGN_KEYS, "campaign")
    for key in ("system", "duration", "onset", "seeds", "faults"):
        if key not in top:
            raise ConfigError(f"campaign: missing required field '{key}'")
    duration = as_number(top["duration"], "duration")
    seeds = as_mapping(top["seeds"], "seeds")
    check_keys(seeds, {"faults", "calibration", "validation"}, "seeds")
    for key in ("faults", "calibration", "validation"):
        if key not in seeds:
            raise ConfigError(f"seeds: missing required field '{key}'")
    faults_raw = top["faults"]
    if not isinstance(faults_raw, list):
        raise ConfigError(f"faults: expected a list of fault families, got {shown(faults_raw)}")
    methods_raw = top.get("methods", list(METHODS))
    if not isinstance(methods_raw, list) or not methods_raw:
        raise ConfigError(
            f"methods: expected a list out of {list(METHODS)}, got {shown(methods_raw)}"
        )
    for m in methods_raw:
        if not isinstance(m, str) or m not in METHODS:
            raise ConfigError(f"methods: expected names out of {list(METHODS)}, got {shown(m)}")
    agents_raw = top.get("agents")
    agents: tuple[int, ...] | None = None
    if agents_raw is not None:
        if not isinstance(agents_raw, list):
            raise ConfigError(f"agents: expected a list of agent ids, got {shown(agents_raw)}")
        agents = tuple(as_int(a, f"agents[{n}]") for n, a in enumerate(agents_raw))
    persistence_raw = str(top.get("persistence", "3/5"))
    try:
        k, n = (int(v) for v in persistence_raw.split("/"))
    except ValueError as exc:
        raise ConfigError(
            f"persistence: expected K/N such as 3/5, got {shown(persistence_raw)}"
        ) from exc
    paper = as_mapping(top.get("paper", {}), "paper")
    check_keys(paper, {"alpha", "phi"}, "paper")
    cusum = as_mapping(top.get("cusum", {}), "cusum")
    check_keys(cusum, {"order", "shifts", "oscillation_hz", "oscillation_time"}, "cusum")
    shifts_raw = cusum.get("shifts", list(DEFAULT_SHIFTS))
    hz_raw = cusum.get("oscillation_hz", list(DEFAULT_OSCILLATION_HZ))
    for key, value in (("shifts", shifts_raw), ("oscillation_hz", hz_raw)):
        if not isinstance(value, list):
            raise ConfigError(f"cusum.{key}: expected a list of numbers, got {shown(value)}")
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
        onset=as_number(top["onset"], "onset"),
        fault_duration=None
        if fault_duration is None
        else as_number(fault_duration, "fault_duration"),
        warmup=as_number(top.get("warmup", 1.0), "warmup"),
        margin=as_number(top.get("margin", 0.25), "margin"),
        false_alarm_target=None if target is None else as_number(target, "false_alarm_target"),
        disturbance=top.get("disturbance", "clipped"),
        persistence=Persistence(k, n),
        faults=tuple(_family(f, f"faults[{n}]") for n, f in enumerate(faults_raw)),
        fault_seeds=_seed_set(seeds["faults"], "seeds.faults", duration),
        calibration=_seed_set(seeds["calibration"], "seeds.calibration", duration),
        validation=_seed_set(seeds["validation"], "seeds.validation", duration),
        methods=tuple(methods_raw),
        agents=agents,
        paper_alpha=as_number(paper.get("alpha", 0.01), "paper.alpha"),
        paper_phi=as_number(paper.get("phi", 5e6), "paper.phi"),
        cusum=CusumSettings(
            order=as_int(cusum.get("order", DEFAULT_ORDER), "cusum.order"),
            shifts=tuple(as_number(v, f"cusum.shifts[{n}]") for n, v in enumerate(shifts_raw)),
            oscillation_hz=tuple(
                as_number(v, f"cusum.oscillation_hz[{n}]") for n, v in enumerate(hz_raw)
            ),
            oscillation_time=as_number(
                cusum.get("oscillation_time", DEFAULT_OSCILLATION_TIME), "cusum.oscillation_time"
            ),
        ),
    )
