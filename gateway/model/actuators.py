"""Agent models from datasheet parameters (Section 3, equations (3)-(11)).

A rig engineer enters the physical parameters of an actuator (inductance, inertia, piston
area, bulk modulus, ...) instead of the matrices of equation (1). Each actuator type has a
frozen, validated parameter type and a builder that returns an
:class:`~gateway.model.agents.AgentModel`:

=========  ========================  ===================  ======================================
kind       parameters                builder              states (in this order)
=========  ========================  ===================  ======================================
``EMA``    :class:`EMAParameters`    :func:`build_ema`    current, motor speed, position
``EHSA``   :class:`EHSAParameters`   :func:`build_ehsa`   position, velocity, load pressure, spool
``EHA``    :class:`EHAParameters`    :func:`build_eha`    current, motor speed, position,
                                                          velocity, load pressure
=========  ========================  ===================  ======================================

:func:`build_from_parameters` does the same from a plain mapping (a configuration file), and
``paper_parameters_<kind>()`` returns parameters that reproduce the matrices of Section 5.

Conventions shared by all three builders (all in SI units):

* The output ``y = C x`` is the actuator position (the only measured signal, Section 5).
* ``B_f = B_u``: the fault enters where the command does, as in the paper.
* The disturbance ``d`` is the external load: a torque on the motor shaft (EMA, N m) or a force
  on the piston (EHSA, EHA, N). The paper's ``B_d`` columns are exactly ``-1/J`` and ``-1/m``.
* The paper's numbers contain a stiffness term on the position in the force (torque) balance
  that equations (6), (9) and (10) do not show; the builders model the load as a spring plus
  the disturbance, ``F = k_L x + d``, with ``k_L = 0`` allowed (then the position is a free
  integrator and the model is only marginally stable, see ``require_stable``).

The core does no I/O: nothing here reads files or prints.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, fields
from typing import Any, ClassVar, Final

import numpy as np

from gateway.errors import ConfigError
from gateway.model.agents import ACTUATOR_KINDS, AgentModel, FloatArray

__all__ = [
    "ActuatorParameters",
    "EHAParameters",
    "EHSAParameters",
    "EMAParameters",
    "build_eha",
    "build_ehsa",
    "build_ema",
    "build_from_parameters",
    "paper_parameters",
    "paper_parameters_eha",
    "paper_parameters_ehsa",
    "paper_parameters_ema",
    "parameters_from_mapping",
    "scaled_parameters",
]

_SPOOL_ORDERS: Final = (1, 2)


def _number(where: str, value: object, *, allow_zero: bool) -> float:
    """Return ``value`` as a finite float, positive (or non-negative with ``allow_zero``)."""
    expected = "a non-negative number" if allow_zero else "a positive number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    return number


def _validate_numbers(
    params: object, section: str, positive: tuple[str, ...], nonnegative: tuple[str, ...]
) -> None:
    """Check and normalise (to ``float``) the named fields of a frozen parameter object."""
    for label in positive:
        number = _number(f"{section}.{label}", getattr(params, label), allow_zero=False)
        object.__setattr__(params, label, number)
    for label in nonnegative:
        number = _number(f"{section}.{label}", getattr(params, label), allow_zero=True)
        object.__setattr__(params, label, number)


@dataclass(frozen=True, slots=True)
class EMAParameters:
    """Datasheet parameters of an electro-mechanical actuator, equations (10) and (11).

    BLDC motor (armature circuit and shaft) driving the surface through a reduction ``r``:

    .. math::

        U = K_{EM}\\,\\omega + L_{EM}\\,\\dot i + R_{EM}\\,i, \\qquad
        K_m\\,i = J_{EM}\\,\\dot\\omega + B_{EM}\\,\\omega + T_{EM}, \\qquad
        \\dot x = r\\,\\omega, \\qquad T_{EM} = r\\,k_L\\,x + d.

    Two readings of the paper are made explicit here:

    * Equation (10) writes the same symbol ``K_EM`` for the back-EMF constant and the torque
      coefficient, but the paper's ``A1`` implies different values (``0.161`` V s/rad from
      ``A1[0,1]`` and ``0.64`` N m/A from ``A1[1,0]``), so they are separate parameters here,
      ``K_EM`` and ``K_m`` (the name equation (7) uses for the torque coefficient).
    * Equation (11) is printed as ``x = r dω/dt``; ``A1[2,1] = 0.0009`` is the kinematic
      relation ``dx/dt = r ω`` used here.

    Parameters
    ----------
    L_EM:
        Armature inductance (H), positive.
    R_EM:
        Armature resistance (Ohm), positive.
    K_EM:
        Back-EMF constant (V s/rad), positive.
    K_m:
        Torque coefficient (N m/A), positive.
    J_EM:
        Inertia of motor shaft and everything referred to it (kg m^2), positive.
    B_EM:
        Viscous damping of the motor shaft (N m s/rad), non-negative.
    r:
        Reduction ratio: output position per radian of motor (m/rad or rad/rad), positive.
    k_L:
        Load (hinge) stiffness at the output, force or torque per unit output position;
        reflected to the motor shaft through ``r`` as the torque ``r k_L x``. Non-negative.
    """

    _SECTION: ClassVar[str] = "ema"

    L_EM: float
    R_EM: float
    K_EM: float
    K_m: float
    J_EM: float
    B_EM: float
    r: float
    k_L: float  # noqa: N815 (paper's load-stiffness symbol)

    def __post_init__(self) -> None:
        _validate_numbers(
            self,
            self._SECTION,
            positive=("L_EM", "R_EM", "K_EM", "K_m", "J_EM", "r"),
            nonnegative=("B_EM", "k_L"),
        )


@dataclass(frozen=True, slots=True)
class EHSAParameters:
    """Datasheet parameters of an electro-hydraulic servo actuator, equations (3)-(6).

    .. math::

        \\text{valve:}\\ \\dot x_{sv} = \\omega_{sv}\\,(K_{sv}\\,i_{sv} - x_{sv})
        \\quad\\text{(spool_order=1)}, \\qquad
        Q_H = K_Q\\,x_{sv} - K_c\\,P_H,

        Q_H = A_H\\,\\dot x_H + \\frac{V_H}{4\\beta_H}\\,\\dot P_H + C_H\\,P_H, \\qquad
        A_H\\,P_H = m_H\\,\\ddot x_H + B_H\\,\\dot x_H + k_L\\,x_H + d.

    Equation (3) models the spool as second order, ``K_sv / (s^2/ω_sv^2 + 2 ζ_sv s/ω_sv^2 + 1)``
    (it is printed with ``di_sv`` in the denominator; the current ``i_sv`` is meant). The
    paper's ``A2`` is nevertheless 4x4 with ``A2[3,3] = -1000`` and ``B_u2[3] = 3.04``: a first
    order spool with bandwidth ``ω_sv = 1000`` rad/s and gain ``K_sv = 3.04/1000``. The default
    ``spool_order=1`` is that reading and matches the preset's 4 states. ``spool_order=2`` is
    equation (3) as written; it adds the spool velocity as a fifth state, so the model no longer
    has the preset's 4 states (designs and thresholds of the 4-state agent do not apply to it).

    Parameters
    ----------
    K_sv:
        Servo-valve opening/current gain (m/A), positive.
    omega_sv:
        Spool bandwidth (first order) or natural frequency (second order) (rad/s), positive.
    K_Q:
        Flow/opening gain at null pressure drop (m^2/s), positive.
    K_c:
        Flow/pressure gain of the valve (m^3/(s Pa)), non-negative.
    A_H:
        Piston area (m^2), positive.
    V_H:
        Total chamber volume (m^3), positive.
    beta_H:
        Effective bulk modulus of the fluid (Pa), positive.
    C_H:
        External leakage coefficient of the cylinder (m^3/(s Pa)), non-negative.
    m_H:
        Lumped piston (and load) mass (kg), positive.
    B_H:
        Viscous resistance in the cylinder (N s/m), non-negative.
    k_L:
        Load stiffness on the piston (N/m), non-negative.
    spool_order:
        ``1`` (default, the paper's numbers) or ``2`` (equation (3), one more state).
    zeta_sv:
        Spool damping ratio, positive; required when ``spool_order == 2``, must be left out
        (``None``) when ``spool_order == 1``.
    """

    _SECTION: ClassVar[str] = "ehsa"

    K_sv: float
    omega_sv: float
    K_Q: float
    K_c: float
    A_H: float
    V_H: float
    beta_H: float  # noqa: N815 (paper's symbol)
    C_H: float
    m_H: float  # noqa: N815 (paper's symbol)
    B_H: float
    k_L: float  # noqa: N815 (paper's load-stiffness symbol)
    spool_order: int = 1
    zeta_sv: float | None = None

    def __post_init__(self) -> None:
        section = self._SECTION
        _validate_numbers(
            self,
            section,
            positive=("K_sv", "omega_sv", "K_Q", "A_H", "V_H", "beta_H", "m_H"),
            nonnegative=("K_c", "C_H", "B_H", "k_L"),
        )
        order: object = self.spool_order
        if isinstance(order, bool) or order not in _SPOOL_ORDERS:
            raise ConfigError(f"{section}.spool_order: expected 1 or 2, got {order!r}")
        if self.spool_order == 1:
            if self.zeta_sv is not None:
                raise ConfigError(
                    f"{section}.zeta_sv: expected no value with spool_order 1 (a first-order"
                    f" spool has no damping ratio), got {self.zeta_sv!r}"
                )
            return
        if self.zeta_sv is None:
            raise ConfigError(
                f"{section}.zeta_sv: expected a positive number (required with spool_order 2),"
                f" got None"
            )
        zeta = _number(f"{section}.zeta_sv", self.zeta_sv, allow_zero=False)
        object.__setattr__(self, "zeta_sv", zeta)


@dataclass(frozen=True, slots=True)
class EHAParameters:
    """Datasheet parameters of an electro-hydrostatic actuator, equations (7)-(9).

    .. math::

        U = K_{EH}\\,\\omega + L_{EH}\\,\\dot i + R_{EH}\\,i, \\qquad
        K_m\\,i + K_{direct}\\,U = J_m\\,\\dot\\omega + B_m\\,\\omega + D_p\\,P_{EH},

        D_p\\,\\omega = A_{EH}\\,\\dot x + \\frac{V_{EH}}{2\\beta_{EH}}\\,\\dot P_{EH}
        + C_{EH}\\,P_{EH}, \\qquad
        A_{EH}\\,P_{EH} = m_{EH}\\,\\ddot x + B_{EH}\\,\\dot x + k_L\\,x + d.

    The shaft load torque ``T_EH`` of equation (7) is the pump's reaction ``D_p P_EH``.

    **Structurally odd entries of the paper's A3 and B_u3, and how they map here.** Equation (7)
    makes the current drive the speed through the torque coefficient, ``A3[1,0] = K_m/J_m``, and
    the voltage act only on the current, ``B_u3 = [1/L_EH, 0, 0, 0, 0]``. The paper's numbers do
    the opposite: ``A3[1,0] = 0`` (no torque from the current; the current state then feeds
    nothing and is unobservable from the position) and ``B_u3[1] = 6.630`` (the voltage
    accelerates the shaft directly). ``B_u3`` is printed garbled as ``[297.62456.630 0 0]`` for a
    5-vector; the project reads it as ``[297.6245, 6.630, 0, 0, 0]``, which is a reading, not a
    certainty. Both paths are explicit parameters, neither hidden:

    * ``K_m`` (N m/A) gives ``A[1,0] = K_m / J_m``; a real motor has ``K_m > 0``. The paper's
      structure needs ``K_m = 0``.
    * ``K_direct`` (N m/V, default ``0``) gives ``B_u[1] = K_direct / J_m``: a direct
      voltage-to-shaft-torque path that equation (7) does not contain. The paper's structure
      needs ``K_direct > 0``.

    At least one of the two must be positive, otherwise the input cannot move the actuator.
    ``B_f = B_u``, so the fault also enters through both paths.

    Parameters
    ----------
    L_EH:
        Armature inductance (H), positive.
    R_EH:
        Armature resistance (Ohm), positive.
    K_EH:
        Back-EMF constant (V s/rad), positive.
    K_m:
        Torque coefficient (N m/A), non-negative (``0`` for the paper's structure).
    J_m:
        Inertia of motor and pump shaft (kg m^2), positive.
    B_m:
        Viscous damping of the shaft (N m s/rad), non-negative.
    D_p:
        Pump displacement (m^3/rad), positive.
    A_EH:
        Piston area (m^2), positive.
    V_EH:
        Total chamber volume (m^3), positive.
    beta_EH:
        Effective bulk modulus of the fluid (Pa), positive.
    C_EH:
        External leakage coefficient of the cylinder (m^3/(s Pa)), non-negative.
    m_EH:
        Lumped piston (and load) mass (kg), positive.
    B_EH:
        Viscous resistance in the cylinder (N s/m), non-negative.
    k_L:
        Load stiffness on the piston (N/m), non-negative.
    K_direct:
        Direct voltage-to-shaft-torque gain (N m/V), non-negative, default ``0`` (not in
        equation (7); the paper's numbers need it, see above).
    """

    _SECTION: ClassVar[str] = "eha"

    L_EH: float
    R_EH: float
    K_EH: float
    K_m: float
    J_m: float
    B_m: float
    D_p: float
    A_EH: float
    V_EH: float
    beta_EH: float  # noqa: N815 (paper's symbol)
    C_EH: float
    m_EH: float  # noqa: N815 (paper's symbol)
    B_EH: float
    k_L: float  # noqa: N815 (paper's load-stiffness symbol)
    K_direct: float = 0.0

    def __post_init__(self) -> None:
        section = self._SECTION
        _validate_numbers(
            self,
            section,
            positive=("L_EH", "R_EH", "K_EH", "J_m", "D_p", "A_EH", "V_EH", "beta_EH", "m_EH"),
            nonnegative=("K_m", "B_m", "C_EH", "B_EH", "k_L", "K_direct"),
        )
        if self.K_m == 0.0 and self.K_direct == 0.0:
            raise ConfigError(
                f"{section}.K_m: expected K_m or K_direct to be positive (otherwise the input"
                f" voltage cannot move the motor), got K_m=0.0 and K_direct=0.0"
            )


ActuatorParameters = EMAParameters | EHSAParameters | EHAParameters

_PARAMETER_TYPES: Final[
    dict[str, type[EMAParameters] | type[EHSAParameters] | type[EHAParameters]]
] = {"EMA": EMAParameters, "EHSA": EHSAParameters, "EHA": EHAParameters}


def _column(*values: float) -> FloatArray:
    return np.array(values, dtype=np.float64).reshape(-1, 1)


def _check_type(agent_id: int, params: object, expected: type[Any]) -> None:
    if not isinstance(params, expected):
        raise ConfigError(
            f"agents.{agent_id}: expected {expected.__name__}, got {type(params).__name__}"
        )


def build_ema(
    agent_id: int,
    params: EMAParameters,
    *,
    position_resolution: float,
    disturbance_bound: float,
    name: str = "",
    require_stable: bool = True,
) -> AgentModel:
    """Build the EMA agent of equations (10)-(11); states ``[i, ω, x]``.

    .. math::

        A = \\begin{bmatrix} -R_{EM}/L_{EM} & -K_{EM}/L_{EM} & 0 \\\\
            K_m/J_{EM} & -B_{EM}/J_{EM} & -r k_L/J_{EM} \\\\ 0 & r & 0 \\end{bmatrix},\\quad
        B_u = B_f = \\begin{bmatrix} 1/L_{EM} \\\\ 0 \\\\ 0 \\end{bmatrix},\\quad
        B_d = \\begin{bmatrix} 0 \\\\ -1/J_{EM} \\\\ 0 \\end{bmatrix},\\quad
        C = [0\\ 0\\ 1].

    Parameters
    ----------
    agent_id:
        The agent's number, 1-based as in the paper.
    params:
        Datasheet values, see :class:`EMAParameters`.
    position_resolution, disturbance_bound, name:
        Passed to :class:`~gateway.model.agents.AgentModel`.
    require_stable:
        Passed to :class:`~gateway.model.agents.AgentModel`; with ``k_L = 0`` the position is a free
        integrator and ``A`` is only marginally stable.

    Returns
    -------
    AgentModel
        The agent, ``kind="EMA"``, 3 states.

    Raises
    ------
    ConfigError
        If ``params`` is not :class:`EMAParameters`, or the model is invalid (e.g. unstable).
    """
    _check_type(agent_id, params, EMAParameters)
    p = params
    A = np.array(
        [
            [-p.R_EM / p.L_EM, -p.K_EM / p.L_EM, 0.0],
            [p.K_m / p.J_EM, -p.B_EM / p.J_EM, -p.r * p.k_L / p.J_EM],
            [0.0, p.r, 0.0],
        ],
        dtype=np.float64,
    )
    B_u = _column(1.0 / p.L_EM, 0.0, 0.0)
    return AgentModel(
        agent_id=agent_id,
        kind="EMA",
        A=A,
        B_u=B_u,
        B_d=_column(0.0, -1.0 / p.J_EM, 0.0),
        B_f=B_u.copy(),
        C=np.array([[0.0, 0.0, 1.0]]),
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )


def build_ehsa(
    agent_id: int,
    params: EHSAParameters,
    *,
    position_resolution: float,
    disturbance_bound: float,
    name: str = "",
    require_stable: bool = True,
) -> AgentModel:
    """Build the EHSA agent of equations (3)-(6); states ``[x_H, ẋ_H, P_H, x_sv]``.

    With ``k_h = 4 β_H / V_H`` (equation (5)) and the first-order spool:

    .. math::

        A = \\begin{bmatrix} 0 & 1 & 0 & 0 \\\\
            -k_L/m_H & -B_H/m_H & A_H/m_H & 0 \\\\
            0 & -k_h A_H & -k_h (K_c + C_H) & k_h K_Q \\\\
            0 & 0 & 0 & -\\omega_{sv} \\end{bmatrix},\\quad
        B_u = B_f = \\begin{bmatrix} 0 \\\\ 0 \\\\ 0 \\\\ K_{sv}\\omega_{sv} \\end{bmatrix},\\quad
        B_d = \\begin{bmatrix} 0 \\\\ -1/m_H \\\\ 0 \\\\ 0 \\end{bmatrix},\\quad
        C = [1\\ 0\\ 0\\ 0].

    With ``spool_order=2`` a fifth state ``ẋ_sv`` follows, the last two rows being
    ``[0 0 0 0 1]`` and ``[0 0 0 -ω_sv² -2 ζ_sv ω_sv]`` and ``B_u[4] = K_sv ω_sv²`` (equation
    (3)); this model has 5 states, not the preset's 4.

    Parameters
    ----------
    agent_id:
        The agent's number, 1-based as in the paper.
    params:
        Datasheet values, see :class:`EHSAParameters`.
    position_resolution, disturbance_bound, name:
        Passed to :class:`~gateway.model.agents.AgentModel`.
    require_stable:
        Passed to :class:`~gateway.model.agents.AgentModel`.

    Returns
    -------
    AgentModel
        The agent, ``kind="EHSA"``, 4 states (5 with ``spool_order=2``).

    Raises
    ------
    ConfigError
        If ``params`` is not :class:`EHSAParameters`, or the model is invalid.
    """
    _check_type(agent_id, params, EHSAParameters)
    p = params
    k_h = 4.0 * p.beta_H / p.V_H
    n = 4 if p.spool_order == 1 else 5
    A = np.zeros((n, n), dtype=np.float64)
    A[0, 1] = 1.0
    A[1, 0:3] = (-p.k_L / p.m_H, -p.B_H / p.m_H, p.A_H / p.m_H)
    A[2, 1:4] = (-k_h * p.A_H, -k_h * (p.K_c + p.C_H), k_h * p.K_Q)
    B_u = np.zeros((n, 1), dtype=np.float64)
    if p.spool_order == 1:
        A[3, 3] = -p.omega_sv
        B_u[3, 0] = p.K_sv * p.omega_sv
    else:
        zeta = p.zeta_sv
        if zeta is None:  # excluded by EHSAParameters; kept for the type checker
            raise ConfigError("ehsa.zeta_sv: expected a positive number, got None")
        A[3, 4] = 1.0
        A[4, 3:5] = (-(p.omega_sv**2), -2.0 * zeta * p.omega_sv)
        B_u[4, 0] = p.K_sv * p.omega_sv**2
    B_d = np.zeros((n, 1), dtype=np.float64)
    B_d[1, 0] = -1.0 / p.m_H
    C = np.zeros((1, n), dtype=np.float64)
    C[0, 0] = 1.0
    return AgentModel(
        agent_id=agent_id,
        kind="EHSA",
        A=A,
        B_u=B_u,
        B_d=B_d,
        B_f=B_u.copy(),
        C=C,
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )


def build_eha(
    agent_id: int,
    params: EHAParameters,
    *,
    position_resolution: float,
    disturbance_bound: float,
    name: str = "",
    require_stable: bool = True,
) -> AgentModel:
    """Build the EHA agent of equations (7)-(9); states ``[i, ω, x, ẋ, P_EH]``.

    With ``k_e = 2 β_EH / V_EH`` (equation (8)):

    .. math::

        A = \\begin{bmatrix} -R_{EH}/L_{EH} & -K_{EH}/L_{EH} & 0 & 0 & 0 \\\\
            K_m/J_m & -B_m/J_m & 0 & 0 & -D_p/J_m \\\\
            0 & 0 & 0 & 1 & 0 \\\\
            0 & 0 & -k_L/m_{EH} & -B_{EH}/m_{EH} & A_{EH}/m_{EH} \\\\
            0 & k_e D_p & 0 & -k_e A_{EH} & -k_e C_{EH} \\end{bmatrix},

        B_u = B_f = [1/L_{EH},\\ K_{direct}/J_m,\\ 0,\\ 0,\\ 0]^T,\\quad
        B_d = [0,\\ 0,\\ 0,\\ -1/m_{EH},\\ 0]^T,\\quad C = [0\\ 0\\ 1\\ 0\\ 0].

    The paper's ``A3[1,0] = 0`` and ``B_u3[1] = 6.630`` come out of ``K_m = 0`` and
    ``K_direct > 0``; see :class:`EHAParameters` for why these two entries are odd.

    Parameters
    ----------
    agent_id:
        The agent's number, 1-based as in the paper.
    params:
        Datasheet values, see :class:`EHAParameters`.
    position_resolution, disturbance_bound, name:
        Passed to :class:`~gateway.model.agents.AgentModel`.
    require_stable:
        Passed to :class:`~gateway.model.agents.AgentModel`.

    Returns
    -------
    AgentModel
        The agent, ``kind="EHA"``, 5 states.

    Raises
    ------
    ConfigError
        If ``params`` is not :class:`EHAParameters`, or the model is invalid.
    """
    _check_type(agent_id, params, EHAParameters)
    p = params
    k_e = 2.0 * p.beta_EH / p.V_EH
    A = np.array(
        [
            [-p.R_EH / p.L_EH, -p.K_EH / p.L_EH, 0.0, 0.0, 0.0],
            [p.K_m / p.J_m, -p.B_m / p.J_m, 0.0, 0.0, -p.D_p / p.J_m],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, -p.k_L / p.m_EH, -p.B_EH / p.m_EH, p.A_EH / p.m_EH],
            [0.0, k_e * p.D_p, 0.0, -k_e * p.A_EH, -k_e * p.C_EH],
        ],
        dtype=np.float64,
    )
    B_u = _column(1.0 / p.L_EH, p.K_direct / p.J_m, 0.0, 0.0, 0.0)
    return AgentModel(
        agent_id=agent_id,
        kind="EHA",
        A=A,
        B_u=B_u,
        B_d=_column(0.0, 0.0, 0.0, -1.0 / p.m_EH, 0.0),
        B_f=B_u.copy(),
        C=np.array([[0.0, 0.0, 1.0, 0.0, 0.0]]),
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )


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


# --- Section 5: parameters that reproduce the paper's matrices ------------------------------


def paper_parameters_ema() -> EMAParameters:
    """Parameters that reproduce ``A1``, ``B_u1``, ``B_d1``, ``C1`` of Section 5.

    Back-solved from the printed numbers (so the builder reproduces them to rounding error,
    not the rounded physical values behind them): ``L_EM = 1/242.1307506`` (``B_u1[0]``, about
    4.13 mH), ``R_EM = 130.7506 L_EM`` (about 0.54 Ohm), ``K_EM = 38.9831 L_EM`` (about
    0.161 V s/rad), ``J_EM = 1/880.281690140845`` (``B_d1[1]``, 1.136e-3 kg m^2),
    ``K_m = 563.3803 J_EM`` (about 0.64 N m/A), ``B_EM = 3.5211 J_EM`` (about 4e-3 N m s/rad),
    ``r = 0.0009`` (``A1[2,1]``) and ``k_L = 1.3204e10 J_EM / r`` (about 1.67e10 per unit
    output position, a very stiff load; that is what ``A1[1,2]`` implies).

    Every parameter is determined by the numbers; none is chosen freely. ``K_EM != K_m``
    although equation (10) uses one symbol for both (see :class:`EMAParameters`).
    """
    L_EM = 1.0 / 242.1307506  # noqa: N806 (paper's symbol)
    J_EM = 1.0 / 880.281690140845  # noqa: N806 (paper's symbol)
    r = 0.0009
    return EMAParameters(
        L_EM=L_EM,
        R_EM=130.7506 * L_EM,
        K_EM=38.9831 * L_EM,
        K_m=563.3803 * J_EM,
        J_EM=J_EM,
        B_EM=3.5211 * J_EM,
        r=r,
        k_L=1.3204e10 * J_EM / r,
    )


def paper_parameters_ehsa() -> EHSAParameters:
    """Parameters that reproduce ``A2``, ``B_u2``, ``B_d2``, ``C2`` of Section 5.

    The spool is first order (``spool_order=1``), as the paper's 4x4 ``A2`` implies.

    Determined by the printed numbers: ``m_H = 1/0.018181818`` (``B_d2[1]``, about 55 kg),
    ``B_H = 181.8182 m_H`` (about 1.0e4 N s/m), ``k_L = 1.8182e6 m_H`` (about 1.0e8 N/m),
    ``A_H = 2.673e-5 m_H`` (``A2[1,2]``, about 1.47e-3 m^2), ``ω_sv = 1000`` rad/s
    (``A2[3,3]``), ``K_sv = 3.04/1000`` m/A (``B_u2[3]``), and, once ``A_H`` is known, the
    chamber stiffness ``4 β_H / V_H = 3.2e10 / A_H`` (``A2[2,1]``, about 2.18e13 Pa/m^3),
    ``K_Q = 5.8776e13 / (4 β_H / V_H)`` (about 2.70 m^2/s) and
    ``K_c + C_H = 598.6395 / (4 β_H / V_H)`` (about 2.75e-11 m^3/(s Pa)).

    Not determined, fixed here at plausible values:

    * ``beta_H = 7.0e8`` Pa (a usual effective bulk modulus of mineral oil); only
      ``β_H / V_H`` is determined, so ``V_H = 4 β_H A_H / 3.2e10`` (about 1.29e-4 m^3) follows.
    * ``C_H = 0`` (no external leakage); only ``K_c + C_H`` is determined, so all of it is the
      valve's flow/pressure gain ``K_c``.
    """
    m_H = 1.0 / 0.018181818  # noqa: N806 (paper's symbol)
    A_H = 2.673e-5 * m_H
    beta_H = 7.0e8  # noqa: N806 (paper's symbol)
    k_h = 3.2e10 / A_H
    omega_sv = 1000.0
    return EHSAParameters(
        K_sv=3.04 / omega_sv,
        omega_sv=omega_sv,
        K_Q=5.8776e13 / k_h,
        K_c=598.6395 / k_h,
        A_H=A_H,
        V_H=4.0 * beta_H / k_h,
        beta_H=beta_H,
        C_H=0.0,
        m_H=m_H,
        B_H=181.8182 * m_H,
        k_L=1.8182e6 * m_H,
    )


def paper_parameters_eha() -> EHAParameters:
    """Parameters that reproduce ``A3``, ``B_u3``, ``B_d3``, ``C3`` of Section 5.

    ``B_u3`` is taken as ``[297.6245, 6.630, 0, 0, 0]`` (the paper prints it garbled). The
    paper's structure needs ``K_m = 0`` (``A3[1,0] = 0``) and a direct voltage-to-torque gain
    ``K_direct > 0`` (``B_u3[1] = 6.630``); see :class:`EHAParameters`.

    Determined by the printed numbers: ``L_EH = 1/297.6245`` (about 3.36 mH),
    ``R_EH = 72.9167 L_EH`` (about 0.245 Ohm), ``K_EH = 63.9881 L_EH`` (about 0.215 V s/rad),
    ``m_EH = 1/0.0182`` (``B_d3[3]``, about 54.9 kg), ``B_EH = 181.8182 m_EH``,
    ``k_L = 1.8182e6 m_EH``, ``A_EH = 2.67e-5 m_EH`` (about 1.47e-3 m^2), then the chamber
    stiffness ``2 β_EH / V_EH = 3.2e15 / A_EH`` (``A3[4,3]``, about 2.18e18 Pa/m^3),
    ``D_p = 3464597.4010 / (2 β_EH / V_EH)`` (about 1.59e-12 m^3/rad),
    ``C_EH = 435.3741 / (2 β_EH / V_EH)``, ``J_m = D_p / 9.95e-5`` (``A3[1,4]``, about
    1.6e-8 kg m^2), ``B_m = 98.5510 J_m`` and ``K_direct = 6.630 J_m``.

    Not determined, fixed here: ``beta_EH = 7.0e8`` Pa (as for the EHSA); only
    ``β_EH / V_EH`` is determined, so ``V_EH = 2 β_EH A_EH / 3.2e15`` follows, about
    6.4e-10 m^3. That volume, and the tiny ``D_p`` and ``J_m``, are not physical: ``A3[4,3]``
    is five orders of magnitude larger than the EHSA's ``A2[2,1] = -3.2e10`` for a piston of
    nearly the same area. They are what the printed numbers imply, and are reproduced as
    printed.
    """
    m_EH = 1.0 / 0.0182  # noqa: N806 (paper's symbol)
    A_EH = 2.67e-5 * m_EH
    beta_EH = 7.0e8  # noqa: N806 (paper's symbol)
    k_e = 3.2e15 / A_EH
    D_p = 3464597.4010 / k_e
    J_m = D_p / 9.95e-5  # noqa: N806 (paper's symbol)
    L_EH = 1.0 / 297.6245  # noqa: N806 (paper's symbol)
    return EHAParameters(
        L_EH=L_EH,
        R_EH=72.9167 * L_EH,
        K_EH=63.9881 * L_EH,
        K_m=0.0,
        J_m=J_m,
        B_m=98.5510 * J_m,
        D_p=D_p,
        A_EH=A_EH,
        V_EH=2.0 * beta_EH / k_e,
        beta_EH=beta_EH,
        C_EH=435.3741 / k_e,
        m_EH=m_EH,
        B_EH=181.8182 * m_EH,
        k_L=1.8182e6 * m_EH,
        K_direct=6.630 * J_m,
    )


def paper_parameters(kind: str) -> dict[str, object]:
    """The Section 5 parameters of actuator ``kind`` as a plain mapping (field name to value).

    A configuration file uses this as ``parameters: paper``, optionally with
    ``parameter_scale`` to make a second actuator of the same kind that is not a bit-identical
    twin of the first (see :func:`scaled_parameters`).
    """
    makers: dict[str, Callable[[], ActuatorParameters]] = {
        "EMA": paper_parameters_ema,
        "EHSA": paper_parameters_ehsa,
        "EHA": paper_parameters_eha,
    }
    if kind not in makers:
        raise ConfigError(f"kind: expected one of {', '.join(ACTUATOR_KINDS)}, got {kind!r}")
    params = makers[kind]()
    return {f.name: getattr(params, f.name) for f in fields(params)}


def scaled_parameters(
    params_mapping: Mapping[str, object], scale: Mapping[str, object], *, where: str = ""
) -> dict[str, object]:
    """``params_mapping`` with the named parameters multiplied by their factors.

    Used for a manufacturing tolerance between two actuators of one kind, e.g.
    ``{"R_EM": 1.05}`` for a winding resistance 5 % above nominal.
    """
    prefix = f"{where}." if where else ""
    if not isinstance(scale, Mapping):
        raise ConfigError(
            f"{prefix}parameter_scale: expected a mapping of parameter names to factors,"
            f" got {scale!r}"
        )
    scaled = dict(params_mapping)
    for name, factor in scale.items():
        value = scaled.get(name)
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise ConfigError(
                f"{prefix}parameter_scale.{name}: expected one of the numeric parameters"
                f" {', '.join(k for k, v in scaled.items() if isinstance(v, float))}, got {name!r}"
            )
        scaled[name] = float(value) * _number(
            f"{prefix}parameter_scale.{name}", factor, allow_zero=False
        )
    return scaled
