"""The electro-hydraulic servo actuator (EHSA), equations (3)-(6): parameters and builder."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Final

import numpy as np

from gateway.errors import ConfigError
from gateway.model.actuators.common import check_type, checked_number, validate_numbers
from gateway.model.agents import AgentModel

_SPOOL_ORDERS: Final = (1, 2)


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
        validate_numbers(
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
        zeta = checked_number(f"{section}.zeta_sv", self.zeta_sv, allow_zero=False)
        object.__setattr__(self, "zeta_sv", zeta)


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
    check_type(agent_id, params, EHSAParameters)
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
