"""Scenarios: commands, disturbances and faults, generated for any number of runs at once.

All signals are sampled at the frame period and held over each period (the ECU applies the
command of cycle k until the next one; the discretised models assume the same).

* Commands ``u_j``: a sum of sinusoids; the scenario's own, or random ones drawn from the
  admissible set (total amplitude ≤ ``command_amplitude``, frequencies in ``command_band_hz``).
* Disturbances ``d_j``: white Gaussian noise through a 2nd-order Butterworth low-pass at
  ``disturbance_bandwidth_hz``, scaled to a standard deviation of a third of the agent's
  bound and clipped to ``±bound`` (the admissible set of equation (41) is ``|d_j| ≤ bound``).
  The paper shows its disturbances only as figures (Fig. 4); this shape is our choice.
* Faults ``f_j`` (additive on the command, ``B_f = B_u``): ``step`` (bias of ``size`` from
  ``onset``) and ``ramp`` (from 0 at ``onset`` to ``size`` after ``ramp_time``, then held),
  optionally ending at ``end``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gateway.errors import ConfigError
from gateway.models import FloatArray

FaultKind = Literal["step", "ramp"]
FAULT_KINDS: tuple[FaultKind, ...] = ("step", "ramp")


@dataclass(frozen=True, slots=True)
class Sinusoid:
    amplitude: float
    frequency_hz: float
    phase: float = 0.0


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault: ``f_agent(t)`` of the given shape."""

    agent: int
    kind: FaultKind
    onset: float
    size: float
    ramp_time: float = 1.0
    end: float | None = None

    def __post_init__(self) -> None:
        where = f"faults.agent {self.agent}"
        if self.kind not in FAULT_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {list(FAULT_KINDS)}, got {self.kind!r}"
            )
        if self.onset < 0:
            raise ConfigError(f"{where}.onset: expected a time >= 0 s, got {self.onset!r}")
        if self.ramp_time <= 0:
            raise ConfigError(
                f"{where}.ramp_time: expected a positive time, got {self.ramp_time!r}"
            )
        if self.end is not None and self.end <= self.onset:
            raise ConfigError(
                f"{where}.end: expected a time after the onset {self.onset} s, got {self.end!r}"
            )

    def signal(self, t: FloatArray) -> FloatArray:
        active = t >= self.onset
        if self.end is not None:
            active &= t < self.end
        if self.kind == "step":
            shape = np.ones_like(t)
        else:
            shape = np.clip((t - self.onset) / self.ramp_time, 0.0, 1.0)
        return np.where(active, self.size * shape, 0.0)


@dataclass(frozen=True, slots=True)
class AdmissibleSet:
    """The set ``C`` of equation (41): what the commands and disturbances may be."""

    command_amplitude: float = 1.0
    command_band_hz: tuple[float, float] = (0.05, 2.0)
    disturbance_bandwidth_hz: float = 20.0

    def __post_init__(self) -> None:
        low, high = self.command_band_hz
        if not self.command_amplitude > 0:
            raise ConfigError(
                f"admissible.command_amplitude: expected a positive number,"
                f" got {self.command_amplitude!r}"
            )
        if not 0 < low <= high:
            raise ConfigError(
                f"admissible.command_band_hz: expected [low, high] with 0 < low <= high,"
                f" got {list(self.command_band_hz)}"
            )
        if not self.disturbance_bandwidth_hz > 0:
            raise ConfigError(
                f"admissible.disturbance_bandwidth_hz: expected a positive frequency,"
                f" got {self.disturbance_bandwidth_hz!r}"
            )


@dataclass(frozen=True, slots=True)
class Scenario:
    """A run: its duration, commands (or random admissible ones), faults and seed."""

    name: str
    duration: float
    faults: tuple[FaultSpec, ...] = ()
    commands: Mapping[int, tuple[Sinusoid, ...]] = field(default_factory=dict)
    admissible: AdmissibleSet = field(default_factory=AdmissibleSet)
    seed: int = 0
    description: str = ""

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ConfigError(f"duration: expected a positive time in s, got {self.duration!r}")
        for fault in self.faults:
            if fault.onset >= self.duration:
                raise ConfigError(
                    f"faults.agent {fault.agent}.onset: expected a time before the end of the"
                    f" run ({self.duration} s), got {fault.onset}"
                )
        object.__setattr__(self, "commands", dict(self.commands))

    def without_faults(self) -> Scenario:
        return Scenario(
            self.name + " (fault-free)",
            self.duration,
            (),
            self.commands,
            self.admissible,
            self.seed,
            self.description,
        )

    def fault_onsets(self) -> dict[int, float]:
        """Earliest onset per faulty agent."""
        onsets: dict[int, float] = {}
        for fault in self.faults:
            onsets[fault.agent] = min(onsets.get(fault.agent, np.inf), fault.onset)
        return onsets


@dataclass(frozen=True, slots=True)
class Signals:
    """Sampled inputs of a batch of runs: arrays of shape ``(cycles, runs, agents)``."""

    t: FloatArray
    agent_ids: tuple[int, ...]
    u: FloatArray
    d: FloatArray
    f: FloatArray
    seeds: tuple[int, ...]

    @property
    def cycles(self) -> int:
        return int(self.t.shape[0])

    @property
    def runs(self) -> int:
        return int(self.u.shape[1])

    def column(self, agent_id: int) -> int:
        return self.agent_ids.index(agent_id)


def _commands(
    t: FloatArray,
    rng: np.random.Generator,
    given: tuple[Sinusoid, ...] | None,
    admissible: AdmissibleSet,
) -> FloatArray:
    if given:
        parts = given
    else:
        low, high = admissible.command_band_hz
        weights = rng.dirichlet(np.ones(3))
        parts = tuple(
            Sinusoid(
                amplitude=float(admissible.command_amplitude * w),
                frequency_hz=float(rng.uniform(low, high)),
                phase=float(rng.uniform(0, 2 * np.pi)),
            )
            for w in weights
        )
    u = np.zeros_like(t)
    for p in parts:
        u += p.amplitude * np.sin(2 * np.pi * p.frequency_hz * t + p.phase)
    return u


def _disturbance(
    n: int, dt: float, rng: np.random.Generator, bound: float, bandwidth_hz: float
) -> FloatArray:
    import scipy.signal as sps  # noqa: PLC0415 (half a second to import; only here)

    nyquist = 0.5 / dt
    b, a = sps.butter(2, min(bandwidth_hz / nyquist, 0.99))
    # Run the filter 1 s ahead so the disturbance is stationary from t = 0.
    lead = round(1.0 / dt)
    white = rng.standard_normal(n + lead)
    coloured = sps.lfilter(b, a, white)[lead:]
    std = float(np.std(coloured))
    if std > 0:
        coloured = coloured * (bound / 3.0 / std)
    return np.asarray(np.clip(coloured, -bound, bound), dtype=np.float64)


def generate(
    scenario: Scenario,
    agent_ids: Sequence[int],
    dt: float,
    disturbance_bounds: Mapping[int, float],
    seeds: Sequence[int],
    *,
    with_faults: bool = True,
) -> Signals:
    """Signals of ``len(seeds)`` runs of ``scenario``; each seed gives its own noise.

    Commands given by the scenario are the same in every run; missing ones are drawn from
    the admissible set per seed. Run ``r`` is reproducible from ``(seeds[r], agent id)``.
    """
    ids = tuple(agent_ids)
    unknown = sorted({f.agent for f in scenario.faults} - set(ids))
    if unknown:
        raise ConfigError(f"faults: agents {unknown} are not in the system {list(ids)}")
    cycles = round(scenario.duration / dt)
    t: FloatArray = np.arange(cycles, dtype=np.float64) * dt
    shape = (cycles, len(seeds), len(ids))
    u, d, f = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for r, seed in enumerate(seeds):
        for c, j in enumerate(ids):
            rng = np.random.default_rng([seed, j])
            u[:, r, c] = _commands(t, rng, scenario.commands.get(j), scenario.admissible)
            d[:, r, c] = _disturbance(
                cycles, dt, rng, disturbance_bounds[j], scenario.admissible.disturbance_bandwidth_hz
            )
    if with_faults:
        for fault in scenario.faults:
            f[:, :, ids.index(fault.agent)] += fault.signal(t)[:, None]
    for a in (t, u, d, f):
        a.setflags(write=False)
    return Signals(t=t, agent_ids=ids, u=u, d=d, f=f, seeds=tuple(int(s) for s in seeds))
