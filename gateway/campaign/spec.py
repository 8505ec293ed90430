"""A diagnosis-quality campaign: what to run, split into independent work units.

A campaign file (YAML, see ``campaigns/three.yaml``) names a system (a preset shipped in the
package, e.g. ``paper``, or a path relative to the file), the run length and fault onset, the
seeds, the fault families (kind x sizes) and the methods. It is parsed here into a frozen
:class:`Campaign`; :func:`work_units` splits it into :class:`Unit` s:

* ``calibration`` units: fault-free runs on the calibration seeds (chunks of ``chunk``
  seeds), what every method's bands are set from;
* ``validation`` units: fault-free runs on separate seeds (chunks of ``chunk`` seeds), the
  false alarms;
* one ``fault`` unit per (fault kind, size, faulty agent): all fault seeds at once, every
  method on the very same simulated runs (same seeds, disturbances and quantisation).

Sizes are in the fault's own units (:mod:`gateway.sim.scenario`), except ``sensor_bias``, whose
sizes are fractions of the agent's full-scale position (the agents' position scales differ by
six decades); ``jam`` has no size (one entry, 1, by convention).

No I/O here: :func:`gateway.store.config.load_campaign` parses the file and
:mod:`gateway.campaign.run` runs the units.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from gateway.campaign.baselines import METHODS, MethodName
from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import CusumSettings
from gateway.model.agents import stable_hash
from gateway.model.plant import POSITION_BITS
from gateway.model.system import SystemConfig
from gateway.sim.scenario import (
    FAULT_KINDS,
    MAX_DURATION,
    MAX_SAMPLES,
    AdmissibleSet,
    FaultKind,
    FaultSpec,
    Scenario,
)

UnitKind = Literal["calibration", "validation", "fault"]
Disturbance = Literal["clipped", "gaussian"]
DISTURBANCES: tuple[Disturbance, ...] = ("clipped", "gaussian")
MAX_SEEDS = 100_000
"""Most seeds of one seed set (the campaigns use at most 480)."""
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""A campaign's name: it names its output directory, ``runs/campaign-<name>``."""


def _run_length(value: float, where: str) -> None:
    if not (math.isfinite(value) and 0 < value <= MAX_DURATION):
        raise ConfigError(f"{where}: expected a time in (0, {MAX_DURATION:g}] s, got {value!r}")


@dataclass(frozen=True, slots=True)
class FaultFamily:
    """One fault kind at several sizes."""

    kind: FaultKind
    sizes: tuple[float, ...]
    ramp_time: float = 1.0
    frequency_hz: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ConfigError(f"kind: expected one of {list(FAULT_KINDS)}, got {self.kind!r}")
        bad = [s for s in self.sizes if not math.isfinite(s)]
        if not self.sizes or bad:
            raise ConfigError(
                f"sizes: expected a non-empty list of finite sizes, got {list(self.sizes)}"
            )
        for name, value in (("ramp_time", self.ramp_time), ("frequency_hz", self.frequency_hz)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: expected a finite number > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class SeedSet:
    first: int
    count: int
    duration: float

    def __post_init__(self) -> None:
        if self.first < 0:
            raise ConfigError(f"first: expected a seed >= 0, got {self.first!r}")
        if not 1 <= self.count <= MAX_SEEDS:
            raise ConfigError(f"count: expected 1..{MAX_SEEDS:,} seeds, got {self.count!r}")
        _run_length(self.duration, "duration")

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(range(self.first, self.first + self.count))


@dataclass(frozen=True, slots=True)
class Campaign:
    """A validated campaign (see the module docstring and ``campaigns/three.yaml``)."""

    name: str
    system: str
    duration: float
    onset: float
    faults: tuple[FaultFamily, ...]
    fault_seeds: SeedSet
    calibration: SeedSet
    validation: SeedSet
    methods: tuple[MethodName, ...] = METHODS
    agents: tuple[int, ...] | None = None  # None: every agent of the system
    fault_duration: float | None = None  # None: to the end of the run
    warmup: float = 1.0
    margin: float = 0.25  # the sup/inf rule, used when false_alarm_target is None
    false_alarm_target: float | None = None  # alarms per fault-free hour, any agent
    disturbance: Disturbance = "clipped"  # AdmissibleSet.disturbance_clipped
    persistence: Persistence = field(default_factory=Persistence)
    paper_alpha: float = 0.01
    paper_phi: float = 5e6
    cusum: CusumSettings = field(default_factory=CusumSettings)
    description: str = ""

    def __post_init__(self) -> None:
        if NAME.fullmatch(self.name) is None:
            raise ConfigError(
                f"name: expected letters, digits, '.', '_' or '-' (it names the output"
                f" directory), got {self.name!r}"
            )
        _run_length(self.duration, "duration")
        if not 0 <= self.warmup < self.onset < self.duration:
            raise ConfigError(
                f"onset: expected warmup <= onset < duration ({self.warmup} <= . <"
                f" {self.duration} s), got {self.onset!r}"
            )
        overlap = sorted(set(self.calibration.seeds) & set(self.validation.seeds))
        if overlap:
            raise ConfigError(
                f"seeds.validation: expected seeds not used by the calibration, got {overlap}"
            )
        if not self.faults:
            raise ConfigError("faults: expected at least one fault family, got none")
        if self.disturbance not in DISTURBANCES:
            raise ConfigError(
                f"disturbance: expected one of {list(DISTURBANCES)}, got {self.disturbance!r}"
            )
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ConfigError(f"margin: expected a finite number >= 0, got {self.margin!r}")
        if self.fault_duration is not None and not (
            math.isfinite(self.fault_duration) and self.fault_duration > 0
        ):
            raise ConfigError(f"fault_duration: expected a time > 0 s, got {self.fault_duration!r}")
        target = self.false_alarm_target
        if target is not None and not (math.isfinite(target) and target > 0):
            raise ConfigError(f"false_alarm_target: expected alarms per hour > 0, got {target!r}")

    def calibration_hours(self) -> float:
        """Fault-free hours of the calibration runs after the warm-up."""
        return calibration_unit(self).hours(self.warmup)

    def fault_end(self) -> float | None:
        return None if self.fault_duration is None else self.onset + self.fault_duration


@dataclass(frozen=True, slots=True)
class Unit:
    """One independent piece of work: a batch of runs, all methods on it."""

    kind: UnitKind
    seeds: tuple[int, ...]
    duration: float
    fault: FaultSpec | None = None
    family_size: float | None = None  # the size as the campaign file gives it
    disturbance: Disturbance = "clipped"

    @property
    def label(self) -> str:
        if self.fault is None:
            return f"{self.kind} seeds {self.seeds[0]}..{self.seeds[-1]}"
        return f"{self.fault.kind} {self.family_size:g} on agent {self.fault.agent}"

    def scenario(self) -> Scenario:
        """Random admissible commands per seed (as the calibration runs), the unit's fault."""
        faults = () if self.fault is None else (self.fault,)
        admissible = AdmissibleSet(disturbance_clipped=self.disturbance == "clipped")
        return Scenario(self.label, self.duration, faults, admissible=admissible)

    def hours(self, warmup: float) -> float:
        """Hours of operation in the unit's runs after the warm-up (what alarms are rated by)."""
        return len(self.seeds) * (self.duration - warmup) / 3600.0

    def key(self) -> dict[str, Any]:
        fault = None
        if self.fault is not None:
            f = self.fault
            fault = [f.agent, f.kind, f.onset, f.size, f.ramp_time, f.end, f.frequency_hz]
        return {
            "kind": self.kind,
            "seeds": list(self.seeds),
            "duration": self.duration,
            "fault": fault,
            "disturbance": self.disturbance,
        }

    def digest(self, context_fingerprint: str) -> str:
        return stable_hash({"unit": self.key(), "context": context_fingerprint})[:16]


def full_scale(system: SystemConfig, agent_id: int) -> float:
    """Largest position the bus encodes for ``agent_id`` (sensor-bias sizes are fractions)."""
    return float(system.models[agent_id].position_resolution * (2 ** (POSITION_BITS - 1) - 1))


def monitored_agents(campaign: Campaign, system: SystemConfig) -> tuple[int, ...]:
    if campaign.agents is None:
        return system.agent_ids
    unknown = sorted(set(campaign.agents) - set(system.agent_ids))
    if unknown:
        raise ConfigError(f"agents: {unknown} are not agents of the system {system.agent_ids}")
    return campaign.agents


def check_size(campaign: Campaign, system: SystemConfig, chunk: int = 40) -> None:
    """Refuse, before any work, a campaign whose largest batch of runs is more than
    :func:`gateway.sim.scenario.generate` makes at once (:data:`MAX_SAMPLES`)."""
    agents = len(system.agent_ids)
    for where, seeds, duration in (
        (
            "seeds.calibration",
            min(chunk, campaign.calibration.count),
            campaign.calibration.duration,
        ),
        ("seeds.validation", min(chunk, campaign.validation.count), campaign.validation.duration),
        ("seeds.faults", campaign.fault_seeds.count, campaign.duration),
    ):
        cycles = round(duration / system.frame_period)
        if cycles * seeds * agents > MAX_SAMPLES:
            raise ConfigError(
                f"{where}: expected at most {MAX_SAMPLES:,} samples (cycles x runs x agents) in"
                f" one batch, got {cycles:,} cycles x {seeds:,} runs x {agents} agents"
            )


def calibration_unit(campaign: Campaign) -> Unit:
    """Every calibration run as one unit (what the calibration hours are counted on)."""
    c = campaign.calibration
    return Unit("calibration", c.seeds, c.duration, disturbance=campaign.disturbance)


def calibration_units(campaign: Campaign, chunk: int = 40) -> list[Unit]:
    """The calibration runs in units of ``chunk`` seeds, in seed order (run in parallel; each
    keeps only its exceedances, :mod:`gateway.campaign.fa_target`)."""
    c = campaign.calibration
    return [
        Unit(
            "calibration",
            c.seeds[start : start + chunk],
            c.duration,
            disturbance=campaign.disturbance,
        )
        for start in range(0, c.count, chunk)
    ]


def work_units(campaign: Campaign, system: SystemConfig, chunk: int = 40) -> list[Unit]:
    """Validation and fault units (the calibration unit comes first, on its own)."""
    units: list[Unit] = []
    v = campaign.validation
    for start in range(0, v.count, chunk):
        seeds = v.seeds[start : start + chunk]
        units.append(Unit("validation", seeds, v.duration, disturbance=campaign.disturbance))
    end = campaign.fault_end()
    for family in campaign.faults:
        for size in family.sizes:
            for j in monitored_agents(campaign, system):
                actual = size * full_scale(system, j) if family.kind == "sensor_bias" else size
                spec = FaultSpec(
                    agent=j,
                    kind=family.kind,
                    onset=campaign.onset,
                    size=actual,
                    ramp_time=family.ramp_time,
                    end=end,
                    frequency_hz=family.frequency_hz,
                )
                seeds = campaign.fault_seeds.seeds
                units.append(
                    Unit("fault", seeds, campaign.duration, spec, size, campaign.disturbance)
                )
    return units
