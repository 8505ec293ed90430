"""The electro-mechanical actuator (EMA), equations (10) and (11): parameters and builder."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gateway.model.actuators.common import check_type, column, validate_numbers
from gateway.model.agents import AgentModel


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
        validate_numbers(
            self,
            self._SECTION,
            positive=("L_EM", "R_EM", "K_EM", "K_m", "J_EM", "r"),
            nonnegative=("B_EM", "k_L"),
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
    check_type(agent_id, params, EMAParameters)
    p = params
    A = np.array(
        [
            [-p.R_EM / p.L_EM, -p.K_EM / p.L_EM, 0.0],
            [p.K_m / p.J_EM, -p.B_EM / p.J_EM, -p.r * p.k_L / p.J_EM],
            [0.0, p.r, 0.0],
        ],
        dtype=np.float64,
    )
    B_u = column(1.0 / p.L_EM, 0.0, 0.0)
    return AgentModel(
        agent_id=agent_id,
        kind="EMA",
        A=A,
        B_u=B_u,
        B_d=column(0.0, -1.0 / p.J_EM, 0.0),
        B_f=B_u.copy(),
        C=np.array([[0.0, 0.0, 1.0]]),
        position_resolution=position_resolution,
        disturbance_bound=disturbance_bound,
        name=name,
        require_stable=require_stable,
    )
