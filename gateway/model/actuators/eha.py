"""The electro-hydrostatic actuator (EHA), equations (7)-(9): parameters and builder."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gateway.errors import ConfigError
from gateway.model.actuators.common import check_type, column, validate_numbers
from gateway.model.agents import AgentModel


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
        validate_numbers(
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
    check_type(agent_id, params, EHAParameters)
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
    B_u = column(1.0 / p.L_EH, p.K_direct / p.J_m, 0.0, 0.0, 0.0)
    return AgentModel(
        agent_id=agent_id,
        kind="EHA",
        A=A,
        B_u=B_u,
        B_d=column(0.0, 0.0, 0.0, -1.0 / p.m_EH, 0.0),
        B_f=B_u.copy(),
        C=np.array([[0.0, 0.0, 1.0, 0.0, 0.0]]),
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )
