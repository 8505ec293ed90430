"""Diagnosis methods compared by the campaign: one interface, four strategies.

Every method reads the same record of a batch of runs (the commands ``u`` and the quantised
positions ``y`` the bus carries, ``(cycles, runs, agents)``) and returns one *residual* per
monitored agent, ``(cycles, runs, agents)``. Thresholds, persistence and metrics are then the
same for all of them (:func:`calibrate_bands`, :func:`alarm_states`):

* :class:`DeployedFilter` (``discrete``): the gateway's residual filter. Agent ``j``'s verdict
  is its own gateway's component ``j`` (gateway ``j`` monitors ``j`` first; the discrete
  blocks are shared by every gateway, so the others say the same).
* :class:`PaperFilter` (``paper``): Theorem 1's continuous filter (12), ``x̂' = A_C x̂ + B_C z``,
  ``r = H (z - C̄ x̂)``, discretised exactly for the frame period (ZOH: ``z`` is held over each
  period) and run on the same ``z_i``; own-gateway component as for ``discrete``. It does not
  take ``u`` (as printed), so commands reach its residual.
* :class:`BuiltInTest` (``bit``): the traditional limit check, per actuator its nominal
  discrete model driven open loop by the command, ``r = y_bus - y_model``.
* :class:`KalmanInnovation` (``kalman``): per agent a steady-state Kalman filter on its own
  model (command input; disturbance as white noise of variance ``(d_max / 3)²``, position
  quantisation ``LSB² / 12``), ``r = ν² / S``, the normalised innovation (chi-square, one
  degree of freedom, one sample: no window).
* :class:`SequentialDetector` (``cusum``): the deployed filter's residual, whitened, into a
  bank of two-sided CUSUMs (:mod:`gateway.fdi.sequential`); its "residual" is the bank's
  statistic, one-sided like the Kalman one, started at the end of the warm-up.

No I/O here: numpy and scipy only, vectorised over runs (one Python loop over cycles).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.fdi.decision import Persistence, alarms, exceedances
from gateway.fdi.filter import ResidualFilter
from gateway.fdi.sequential import CusumSettings, Whitening, statistic_after
from gateway.fdi.thresholds import band
from gateway.model.agents import FloatArray
from gateway.model.lti import balancing_scale, discretize
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.model.topology import relative_output_map
from gateway.synthesis.design import FilterDesign

MethodName = Literal["discrete", "paper", "bit", "kalman", "cusum"]
METHODS: tuple[MethodName, ...] = ("discrete", "paper", "bit", "kalman", "cusum")


@dataclass(frozen=True, slots=True)
class Record:
    """What a diagnosis method sees of a batch of runs: ``u`` and bus positions ``y``."""

    t: FloatArray
    agent_ids: tuple[int, ...]
    u: FloatArray
    y: FloatArray

    def __post_init__(self) -> None:
        if self.u.shape != self.y.shape or self.u.ndim != 3:
            raise ConfigError(
                f"record: expected u and y of one shape (cycles, runs, agents),"
                f" got {self.u.shape} and {self.y.shape}"
            )


class Detector(Protocol):
    """A diagnosis method: residuals per monitored agent, ``(cycles, runs, agents)``."""

    @property
    def name(self) -> MethodName: ...

    @property
    def one_sided(self) -> bool:
        """True for a statistic ``>= 0`` that alarms only when large (a chi-square)."""
        ...

    def residuals(self, record: Record) -> FloatArray: ...


def _filter_residuals(designs: Mapping[int, FilterDesign], record: Record) -> FloatArray:
    """Own-gateway component of each agent: ``r[:, :, j] = r_j[:, :, members_j.index(j)]``."""
    ids = record.agent_ids
    runs = record.u.shape[1]
    out = np.zeros(record.u.shape)
    for c, j in enumerate(ids):
        design = designs[j]
        cols = [ids.index(m) for m in design.members]
        q = design.members.index(j)
        filt = ResidualFilter(design, runs)
        z_map = relative_output_map(len(design.members)).T
        for k in range(record.u.shape[0]):
            z = record.y[k][:, cols] @ z_map
            out[k, :, c] = filt.step(z, record.u[k][:, cols])[:, q]
    return out


@dataclass(frozen=True, slots=True)
class DeployedFilter:
    """The deployed discrete residual filter of every gateway."""

    designs: Mapping[int, FilterDesign]
    name: MethodName = "discrete"
    one_sided: bool = False

    def residuals(self, record: Record) -> FloatArray:
        return _filter_residuals(self.designs, record)


def zoh_filter(design: FilterDesign, dt: float) -> FilterDesign:
    """A continuous filter ``x' = A x + B_z z (+ B_u u)`` discretised exactly with ``z``, ``u``
    held over each period: ``[[A_d, B_d], [0, I]] = expm([[A, B], [0, 0]] dt)``."""
    if design.dt is not None:
        raise ConfigError(
            f"design for agent {design.agent_id}: expected a continuous design, got dt={design.dt}"
        )
    b = np.hstack([design.B_z, design.B_u])
    s = balancing_scale(design.A, b, design.C)
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = design.A * (1.0 / s)[:, None] * s[None, :] * dt
    block[:n, n:] = b / s[:, None] * dt
    phi = sla.expm(block)
    a_d = phi[:n, :n] * s[:, None] * (1.0 / s)[None, :]
    b_d = phi[:n, n:] * s[:, None]
    nz = design.B_z.shape[1]
    return dataclasses.replace(design, dt=dt, A=a_d, B_z=b_d[:, :nz], B_u=b_d[:, nz:], A_coast=a_d)


@dataclass(frozen=True, slots=True)
class PaperFilter:
    """Theorem 1's filter, discretised exactly at the frame period (:func:`zoh_filter`)."""

    designs: Mapping[int, FilterDesign]
    name: MethodName = "paper"
    one_sided: bool = False

    @classmethod
    def from_continuous(cls, designs: Mapping[int, FilterDesign], dt: float) -> PaperFilter:
        return cls({i: zoh_filter(d, dt) for i, d in designs.items()})

    def residuals(self, record: Record) -> FloatArray:
        return _filter_residuals(self.designs, record)


@dataclass(frozen=True, slots=True)
class BuiltInTest:
    """Command-model position against measured position, per actuator (open loop)."""

    system: SystemConfig
    name: MethodName = "bit"
    one_sided: bool = False

    def residuals(self, record: Record) -> FloatArray:
        cycles, runs, _ = record.u.shape
        out = np.zeros(record.u.shape)
        zero = np.zeros(runs)
        for c, j in enumerate(record.agent_ids):
            model = ActuatorPlant(self.system.models[j], self.system.frame_period, runs)
            for k in range(cycles):
                out[k, :, c] = record.y[k, :, c] - model.step(record.u[k, :, c], zero, zero)
        return out


@dataclass(frozen=True, slots=True)
class KalmanGains:
    """Steady-state predictor of one agent in scaled coordinates (``y`` in LSBs)."""

    A: FloatArray
    B_u: FloatArray
    C: FloatArray
    L: FloatArray  # measurement update gain
    S: float  # innovation variance, LSB²
    lsb: float


def kalman_gains(system: SystemConfig, agent_id: int) -> KalmanGains:
    """Solve the filter DARE for agent ``agent_id`` on its exact discrete model.

    States are balanced (:func:`gateway.model.lti.balancing_scale`) and the output counted in
    LSBs so that the Riccati equation is solved on entries of moderate size (docs/numerics.md,
    Scaling).
    """
    model = system.models[agent_id]
    disc = discretize(model, system.frame_period)
    lsb = model.position_resolution
    s = balancing_scale(disc.A, np.hstack([disc.B_u, disc.B_d]), disc.C / lsb)
    a = disc.A * (1.0 / s)[:, None] * s[None, :]
    b_u = disc.B_u / s[:, None]
    b_d = disc.B_d / s[:, None]
    c = disc.C * s[None, :] / lsb
    sigma_d = model.disturbance_bound / 3.0
    q = (b_d @ b_d.T) * sigma_d**2
    # A little process noise on every state keeps the pair stabilisable (exactly zero
    # noise on a state makes the DARE singular); 1e-9 of the disturbance's own scale.
    q = q + 1e-9 * max(float(np.trace(q)), 1e-12) * np.eye(a.shape[0])
    r = np.array([[1.0 / 12.0]])
    try:
        p = sla.solve_discrete_are(a.T, c.T, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(
            f"kalman: agent {agent_id}: the filter Riccati equation failed: {exc}"
        ) from exc
    innovation = float((c @ p @ c.T + r).item())
    gain = (p @ c.T) / innovation
    return KalmanGains(A=a, B_u=b_u, C=c, L=gain, S=innovation, lsb=lsb)


@dataclass(frozen=True, slots=True)
class KalmanInnovation:
    """Normalised innovation ``ν² / S`` of a steady-state Kalman filter per agent."""

    gains: Mapping[int, KalmanGains]
    name: MethodName = "kalman"
    one_sided: bool = True

    @classmethod
    def for_system(cls, system: SystemConfig) -> KalmanInnovation:
        return cls({j: kalman_gains(system, j) for j in system.agent_ids})

    def residuals(self, record: Record) -> FloatArray:
        cycles, runs, _ = record.u.shape
        out = np.zeros(record.u.shape)
        for c, j in enumerate(record.agent_ids):
            g = self.gains[j]
            a_t, bu_t, c_row, l_row = g.A.T, g.B_u.T, g.C[0], g.L[:, 0]
            x = np.zeros((runs, g.A.shape[0]))  # prediction x̂[k | k-1]
            for k in range(cycles):
                nu = record.y[k, :, c] / g.lsb - x @ c_row
                out[k, :, c] = nu * nu / g.S
                x = (x + nu[:, None] * l_row[None, :]) @ a_t + record.u[k, :, c, None] @ bu_t
        return out


@dataclass(frozen=True, slots=True)
class SequentialDetector:
    """The bank of CUSUMs and oscillation resonators on the deployed filter's residual
    (own-gateway component of each agent), whitened by ``whitening`` (fitted on fault-free
    runs of the same filter), from the end of the ``warmup_cycles``
    (:func:`gateway.fdi.sequential.statistic_after`)."""

    designs: Mapping[int, FilterDesign]
    whitening: Whitening
    settings: CusumSettings
    warmup_cycles: int
    frame_period: float
    name: MethodName = "cusum"
    one_sided: bool = True

    def residuals(self, record: Record) -> FloatArray:
        return self.statistic(_filter_residuals(self.designs, record))

    def statistic(self, r: FloatArray) -> FloatArray:
        """The statistic of the deployed residuals ``r`` ``(cycles, runs, agents)``."""
        return statistic_after(
            self.whitening,
            self.settings.shifts,
            r,
            self.warmup_cycles,
            self.settings.resonators(self.frame_period),
        )


def residuals_by_method(
    dets: Sequence[Detector], record: Record, deployed: dict[int, FloatArray] | None = None
) -> dict[str, FloatArray]:
    """Every detector's residual of ``record``, by name; the deployed filter's residual is
    computed once for the deployed method and the CUSUM bank on it. ``deployed``: the deployed
    residuals of ``record`` already computed, by the identity of their designs (filled in)."""
    out: dict[str, FloatArray] = {}
    deployed = {} if deployed is None else deployed
    for det in dets:
        if isinstance(det, DeployedFilter | SequentialDetector):
            key = id(det.designs)
            if key not in deployed:
                deployed[key] = _filter_residuals(det.designs, record)
            r = deployed[key]
            out[det.name] = r if isinstance(det, DeployedFilter) else det.statistic(r)
        else:
            out[det.name] = det.residuals(record)
    return out


# --- thresholds and alarms, the same for every method -------------------------------------------


@dataclass(frozen=True, slots=True)
class Bands:
    """Thresholds of one method, one band per agent (``agent_ids`` order)."""

    upper: FloatArray
    lower: FloatArray


def calibrate_bands(residuals: FloatArray, warmup_cycles: int, margin: float) -> Bands:
    """Bands of one method from its residuals on fault-free calibration runs."""
    upper, lower, _, _ = band(residuals[warmup_cycles:], margin)
    return Bands(upper=upper, lower=lower)


def alarm_states(
    residuals: FloatArray, bands: Bands, warmup_cycles: int, persistence: Persistence
) -> NDArray[np.bool_]:
    """Alarm per cycle, run and agent: exceedances after the warm-up, ``k`` of ``n``."""
    exceed = exceedances(residuals, bands.upper, bands.lower)
    exceed[:warmup_cycles] = False
    return alarms(exceed, persistence)
