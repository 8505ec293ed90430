"""Scenarios: commands, disturbances and faults, generated for any number of runs at once.

All signals are sampled at the frame period and held over each period (the ECU applies the
command of cycle k until the next one; the discretised models assume the same).

* Commands ``u_j``: a sum of sinusoids; the scenario's own, or random ones drawn from the
  admissible set (total amplitude ≤ ``command_amplitude``, frequencies in ``command_band_hz``).
* Disturbances ``d_j``: white Gaussian noise through a 2nd-order Butterworth low-pass at
  ``disturbance_bandwidth_hz``, scaled to a standard deviation of a third of the agent's
  bound and clipped to ``±bound`` (the admissible set of equation (41) is ``|d_j| ≤ bound``).
  The paper shows its disturbances only as figures (Fig. 4); this shape is our choice.
* Faults: the library of :class:`FaultSpec` kinds, each active on ``onset <= t < end``
  (``end`` optional: to the end of the run). With ``t0 = onset``, ``b = size``:

  ==========================  ==============================================================
  ``step`` (bias)             ``f(t) = b`` (additive on the command, ``B_f = B_u``)
  ``ramp`` (drift)            ``f(t) = b · min((t - t0) / ramp_time, 1)``
  ``oscillation``             ``f(t) = b · sin(2π frequency_hz (t - t0))`` (oscillatory failure)
  ``loss_of_effectiveness``   ``u_applied = (1 - b) u``, i.e. additive ``f(t) = -b · u(t)``;
                              ``size`` is the *lost* fraction ``b = 1 - g`` in (0, 1], so a
                              bigger size is a bigger fault, as for the other kinds
  ``jam`` (lock-in-place)     ``x[k+1] = x[k]``: the actuator's state (and so its position) is
                              frozen from the onset; not additive, ``size`` is not used
  ``sensor_bias``             ``y_bus = y + b``: only the measured position the bus carries, not
                              the plant (applied after the plant, before quantisation)
  ==========================  ==============================================================

  Additive kinds go into ``Signals.f``, ``jam`` into the mask ``Signals.jam`` and
  ``sensor_bias`` into ``Signals.sensor``; the ECU simulation and the offline simulation
  apply all three the same way.
* Bus faults (``bus_faults``): what happens to the frames on the embedded bus (dropped,
  delayed, duplicated, alive counter frozen, CRC corrupted, a value replaced, a flood),
  :class:`gateway.sim.bus_faults.BusFaultRule`; the offline simulation has no bus and ignores
  them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.model.agents import FloatArray
from gateway.sim.bus_faults import BusFaultRule

FaultKind = Literal["step", "ramp", "oscillation", "loss_of_effectiveness", "jam", "sensor_bias"]
FAULT_KINDS: tuple[FaultKind, ...] = (
    "step",
    "ramp",
    "oscillation",
    "loss_of_effectiveness",
    "jam",
    "sensor_bias",
)
ADDITIVE_KINDS: tuple[FaultKind, ...] = ("step", "ramp", "oscillation", "loss_of_effectiveness")

MAX_DURATION = 86_400.0
"""Longest run a scenario may ask for, in s (a day; at 1 ms that is 86.4 M cycles)."""

MAX_SAMPLES = 100_000_000
"""Most samples (cycles x runs x agents) :func:`generate` makes at once: each of its signals
is then at most 0.8 GB of float64. The campaigns' largest batch (180 calibration runs of
61 s on six agents) is 66 M."""


def _finite(value: float, where: str, expected: str) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")


@dataclass(frozen=True, slots=True)
class Sinusoid:
    """``amplitude · sin(2π frequency_hz t + phase)``, a part of a command."""

    amplitude: float
    frequency_hz: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        _finite(self.amplitude, "commands.amplitude", "a finite amplitude")
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz >= 0):
            raise ConfigError(
                f"commands.frequency_hz: expected a finite frequency >= 0 Hz,"
                f" got {self.frequency_hz!r}"
            )
        _finite(self.phase, "commands.phase", "a finite phase in rad")


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault of agent ``agent``, of kind ``kind`` (equations in the module docstring).

    Active on ``onset <= t < end`` (``end=None``: to the end of the run). ``frequency_hz`` is
    used by ``oscillation`` only, ``ramp_time`` by ``ramp`` only.
    """

    agent: int
    kind: FaultKind
    onset: float
    size: float
    ramp_time: float = 1.0
    end: float | None = None
    frequency_hz: float = 1.0

    def __post_init__(self) -> None:
        where = f"faults.agent {self.agent}"
        if self.kind not in FAULT_KINDS:
            raise ConfigError(
                f"{where}.kind: expected one of {list(FAULT_KINDS)}, got {self.kind!r}"
            )
        if not (math.isfinite(self.onset) and self.onset >= 0):
            raise ConfigError(f"{where}.onset: expected a time >= 0 s, got {self.onset!r}")
        _finite(self.size, f"{where}.size", "a finite size")
        if not (math.isfinite(self.ramp_time) and self.ramp_time > 0):
            raise ConfigError(
                f"{where}.ramp_time: expected a positive time, got {self.ramp_time!r}"
            )
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise ConfigError(
                f"{where}.frequency_hz: expected a positive frequency, got {self.frequency_hz!r}"
            )
        if self.kind == "loss_of_effectiveness" and not 0 < self.size <= 1:
            raise ConfigError(
                f"{where}.size: expected the lost fraction of effectiveness 1 - g in (0, 1]"
                f" for loss_of_effectiveness, got {self.size!r}"
            )
        if self.end is not None and not (math.isfinite(self.end) and self.end > self.onset):
            raise ConfigError(
                f"{where}.end: expected a time after the onset {self.onset} s, got {self.end!r}"
            )

    def active(self, t: FloatArray) -> NDArray[np.bool_]:
        """Where the fault is present: ``onset <= t < end``."""
        active = t >= self.onset
        if self.end is not None:
            active &= t < self.end
        return np.asarray(active)

    def signal(self, t: FloatArray, u: FloatArray | None = None) -> FloatArray:
        """The additive fault ``f(t)`` (zero for ``jam`` and ``sensor_bias``).

        ``u`` (same shape as ``t``, or ``(cycles, runs)``) is the command; only
        ``loss_of_effectiveness`` needs it.
        """
        active = self.active(t)
        tau = t - self.onset
        if self.kind == "step":
            shape = np.ones_like(t)
        elif self.kind == "ramp":
            shape = np.clip(tau / self.ramp_time, 0.0, 1.0)
        elif self.kind == "oscillation":
            shape = np.sin(2 * np.pi * self.frequency_hz * tau)
        elif self.kind == "loss_of_effectiveness":
            if u is None:
                raise ConfigError(
                    f"faults.agent {self.agent}: loss_of_effectiveness needs the command u"
                )
            mask = active.reshape(active.shape + (1,) * (u.ndim - 1))
            return np.asarray(np.where(mask, -self.size * u, 0.0), dtype=np.float64)
        else:
            shape = np.zeros_like(t)
        return np.where(active, self.size * shape, 0.0)

    def sensor_offset(self, t: FloatArray) -> FloatArray:
        """``y_bus - y`` of a ``sensor_bias`` fault (zero for the other kinds)."""
        if self.kind != "sensor_bias":
            return np.zeros_like(t)
        return np.where(self.active(t), self.size, 0.0)

    def jammed(self, t: FloatArray) -> NDArray[np.bool_]:
        """Cycles on which a ``jam`` fault holds the actuator's state."""
        if self.kind != "jam":
            return np.zeros(t.shape, dtype=bool)
        return self.active(t)


@dataclass(frozen=True, slots=True)
class AdmissibleSet:
    """The set ``C`` of equation (41): what the commands and disturbances may be."""

    command_amplitude: float = 1.0
    command_band_hz: tuple[float, float] = (0.05, 2.0)
    disturbance_bandwidth_hz: float = 20.0
    # Band-limited Gaussian disturbance with sigma = d_max / 3, clipped at +-d_max (bounded as
    # the paper's set C); False leaves the 0.27 % of samples beyond 3 sigma unclipped. The
    # clip puts an atom at +-d_max (0.3 % of cycles), which a one-step innovation test reads.
    disturbance_clipped: bool = True

    def __post_init__(self) -> None:
        low, high = self.command_band_hz
        if not (math.isfinite(self.command_amplitude) and self.command_amplitude > 0):
            raise ConfigError(
                f"admissible.command_amplitude: expected a positive number,"
                f" got {self.command_amplitude!r}"
            )
        if not (0 < low <= high and math.isfinite(high)):
            raise ConfigError(
                f"admissible.command_band_hz: expected [low, high] with 0 < low <= high,"
                f" got {list(self.command_band_hz)}"
            )
        if not (math.isfinite(self.disturbance_bandwidth_hz) and self.disturbance_bandwidth_hz > 0):
            raise ConfigError(
                f"admissible.disturbance_bandwidth_hz: expected a positive frequency,"
                f" got {self.disturbance_bandwidth_hz!r}"
            )


@dataclass(frozen=True, slots=True)
class Scenario:
    """A run: its duration, commands (or random admissible ones), faults and seed.

    ``bus_faults`` apply on the embedded bus only (``hil-fdi demo``; on a real bus
    ``hil-fdi inject`` applies the same rules).
    """

    name: str
    duration: float
    faults: tuple[FaultSpec, ...] = ()
    commands: Mapping[int, tuple[Sinusoid, ...]] = field(default_factory=dict)
    admissible: AdmissibleSet = field(default_factory=AdmissibleSet)
    seed: int = 0
    description: str = ""
    bus_faults: tuple[BusFaultRule, ...] = ()

    def __post_init__(self) -> None:
        if not 0 < self.duration <= MAX_DURATION:
            raise ConfigError(
                f"duration: expected a time in (0, {MAX_DURATION:g}] s, got {self.duration!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed: expected an integer >= 0, got {self.seed!r}")
        for fault in self.faults:
            if fault.onset >= self.duration:
                raise ConfigError(
                    f"faults.agent {fault.agent}.onset: expected a time before the end of the"
                    f" run ({self.duration} s), got {fault.onset}"
                )
        object.__setattr__(self, "commands", dict(self.commands))
        object.__setattr__(self, "bus_faults", tuple(self.bus_faults))
        for index, rule in enumerate(self.bus_faults):
            if not isinstance(rule, BusFaultRule):
                raise ConfigError(
                    f"bus_faults[{index}]: expected a BusFaultRule, got {type(rule).__name__}"
                )

    def without_faults(self) -> Scenario:
        """The same run with no fault of the actuators and none on the bus."""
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
    """Sampled inputs of a batch of runs: arrays of shape ``(cycles, runs, agents)``.

    ``f`` is the additive fault on the command, ``jam`` where the actuator's state is held
    (``x[k+1] = x[k]``), ``sensor`` the offset added to the measured position
    (``y_bus = y + sensor``), ``loss`` the lost fraction ``b`` of a loss of effectiveness.
    ``f`` includes that fault as ``-loss · u`` with these commands ``u``; an ECU that applies
    the command it received instead uses :meth:`additive_without_loss` and ``loss``.
    ``present`` is where a fault is active by its specification (``onset <= t < end``), the
    truth that a diagnosis is judged against: an oscillation or a loss of effectiveness passes
    through zero while it is present. ``jam``, ``sensor``, ``loss`` and ``present`` default to
    none.
    """

    t: FloatArray
    agent_ids: tuple[int, ...]
    u: FloatArray
    d: FloatArray
    f: FloatArray
    seeds: tuple[int, ...]
    jam: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0, 0), dtype=bool))
    sensor: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    loss: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    present: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0, 0), dtype=bool))

    def __post_init__(self) -> None:
        shape = self.u.shape
        for name, empty in (
            ("jam", np.zeros(shape, dtype=bool)),
            ("present", np.zeros(shape, dtype=bool)),
            ("sensor", np.zeros(shape)),
            ("loss", np.zeros(shape)),
        ):
            value = getattr(self, name)
            if value.size == 0 and value.shape != shape:
                value = empty
                value.setflags(write=False)
                object.__setattr__(self, name, value)
            elif value.shape != shape:
                raise ConfigError(
                    f"signals.{name}: expected shape {shape} like u, got {value.shape}"
                )

    @property
    def faulty(self) -> NDArray[np.bool_]:
        """Where any fault is present, ``(cycles, runs, agents)``: its specified window, and
        wherever the signals carry one (for signals made without :func:`generate`)."""
        return np.asarray(self.present | (np.abs(self.f) > 0) | self.jam | (self.sensor != 0))

    def additive_without_loss(self) -> FloatArray:
        """``f`` without the loss-of-effectiveness term ``-loss · u``."""
        return np.asarray(self.f + self.loss * self.u)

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
    n: int, dt: float, rng: np.random.Generator, bound: float, bandwidth_hz: float, clipped: bool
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
    if not clipped:
        return np.asarray(coloured, dtype=np.float64)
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
    unknown = sorted(set(scenario.commands) - set(ids))
    if unknown:
        raise ConfigError(f"commands: agents {unknown} are not in the system {list(ids)}")
    negative = [s for s in seeds if s < 0]
    if negative:
        raise ConfigError(f"seeds: expected integers >= 0, got {negative[:5]}")
    cycles = round(scenario.duration / dt)
    if cycles < 1:
        raise ConfigError(
            f"duration: expected at least one frame period ({dt:g} s), got {scenario.duration!r}"
        )
    samples = cycles * len(seeds) * len(ids)
    if samples > MAX_SAMPLES:
        raise ConfigError(
            f"duration x runs: expected at most {MAX_SAMPLES:,} samples (cycles x runs x agents),"
            f" got {cycles:,} cycles ({scenario.duration:g} s at {dt:g} s) x {len(seeds):,}"
            f" runs x {len(ids)} agents = {samples:,}"
        )
    t: FloatArray = np.arange(cycles, dtype=np.float64) * dt
    shape = (cycles, len(seeds), len(ids))
    u, d, f = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    jam, sensor, loss = np.zeros(shape, dtype=bool), np.zeros(shape), np.zeros(shape)
    present = np.zeros(shape, dtype=bool)
    adm = scenario.admissible
    for r, seed in enumerate(seeds):
        for c, j in enumerate(ids):
            rng = np.random.default_rng([seed, j])
            u[:, r, c] = _commands(t, rng, scenario.commands.get(j), adm)
            d[:, r, c] = _disturbance(
                cycles,
                dt,
                rng,
                disturbance_bounds[j],
                adm.disturbance_bandwidth_hz,
                adm.disturbance_clipped,
            )
    if with_faults:
        for fault in scenario.faults:
            c = ids.index(fault.agent)
            if fault.kind == "loss_of_effectiveness":
                f[:, :, c] += fault.signal(t, u[:, :, c])
                loss[:, :, c] += np.where(fault.active(t), fault.size, 0.0)[:, None]
            else:
                f[:, :, c] += fault.signal(t)[:, None]
            jam[:, :, c] |= fault.jammed(t)[:, None]
            sensor[:, :, c] += fault.sensor_offset(t)[:, None]
            present[:, :, c] |= fault.active(t)[:, None]
    for a in (t, u, d, f, jam, sensor, loss, present):
        a.setflags(write=False)
    return Signals(
        t=t,
        agent_ids=ids,
        u=u,
        d=d,
        f=f,
        seeds=tuple(int(s) for s in seeds),
        jam=jam,
        sensor=sensor,
        loss=loss,
        present=present,
    )
