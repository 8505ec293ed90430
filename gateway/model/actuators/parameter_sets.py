"""Parameter sets: the paper's (Section 5, one per kind) and scaled variants of a set."""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from dataclasses import fields

from gateway.errors import ConfigError
from gateway.model.actuators.common import checked_number
from gateway.model.actuators.eha import EHAParameters
from gateway.model.actuators.ehsa import EHSAParameters
from gateway.model.actuators.ema import EMAParameters
from gateway.model.actuators.kinds import ActuatorParameters
from gateway.model.agents import ACTUATOR_KINDS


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
        scaled[name] = float(value) * checked_number(
            f"{prefix}parameter_scale.{name}", factor, allow_zero=False
        )
    return scaled
