"""Independent verification of a residual filter design.

Nothing here uses the LMI or its variables: the closed loop is rebuilt from the design's final
matrices and the plant models (exactly discretised for a discrete design), its eigenvalues are
computed, and every H∞ norm is recomputed by :func:`gateway.synthesis.hinf.hinf_norm`
(frequency grid refined by a Hamiltonian bisection). A design is rejected when a verified norm
exceeds its certified bound by more than 1 %, when the loop is not stable, or when it does not
beat the trivial filter ``r = 0``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla

from gateway.errors import ConfigError
from gateway.model.agents import AgentModel, FloatArray
from gateway.model.lti import DiscreteAgent, balancing_scale, discretize
from gateway.model.topology import relative_output_map
from gateway.synthesis.design import FilterDesign, Norms, Verification
from gateway.synthesis.hinf import BlockCache, hinf_norm, spectral_abscissa, spectral_radius

RELATIVE_TOLERANCE = 0.01
# A channel certified to be exactly zero (T_ru of the discrete design) may show rounding only.
ZERO_TOLERANCE = 1e-8


@dataclass(frozen=True, slots=True)
class ClosedLoop:
    """Plant + filter + reference, with input groups f, d, n, u and output ``r - K M f``.

    ``C_r`` / ``D_r`` give ``r`` itself; ``C_e`` / ``D_e`` give ``r - K M f``.
    """

    dt: float | None
    A: FloatArray
    B: dict[str, FloatArray]
    C_r: FloatArray
    C_e: FloatArray
    D_r: dict[str, FloatArray]
    D_e: dict[str, FloatArray]


@dataclass(frozen=True, slots=True)
class SharedWork:
    """What verifying the gateways of one system can share, made by :meth:`of`.

    With all-to-all monitoring every agent is a member of every gateway's closed loop (N
    gateways, N² member blocks). ``sampled`` holds each agent sampled once at the frame period
    (N matrix exponentials instead of N²); ``blocks`` the norm of each distinct closed-loop
    block (an agent's block is the same, bit for bit, in every gateway that monitors it).
    """

    dt: float | None
    sampled: Mapping[int, DiscreteAgent]
    blocks: BlockCache

    @classmethod
    def of(cls, models: Mapping[int, AgentModel], dt: float | None) -> SharedWork:
        """Sample every agent at ``dt`` (``None``: a continuous design, nothing to sample)."""
        sampled = {} if dt is None else {j: discretize(m, dt) for j, m in models.items()}
        return cls(dt, sampled, BlockCache())


def closed_loop(
    design: FilterDesign,
    models: Mapping[int, AgentModel],
    shared: SharedWork | None = None,
) -> ClosedLoop:
    """Closed loop of ``design`` with the virtual model of its members.

    Plant states are balanced per agent (a similarity: norms do not change). For the discrete
    method the disturbance is normalised by each agent's bound and quantisation noise is an
    input (unit variance-equivalent ``n / σ_n``); the paper's design is verified in its own
    terms (raw ``d``, no sensor noise). With ``shared`` (made for the design's period) the
    members are not sampled again.
    """
    if shared is not None and shared.dt != design.dt:
        raise ConfigError(
            f"shared.dt: expected the design's period {design.dt!r}, got {shared.dt!r}"
        )
    members = design.members
    discrete = design.dt is not None
    blocks_a, blocks_bf, blocks_bd, blocks_bu, blocks_c = [], [], [], [], []
    noise = []
    for j in members:
        model = models[j]
        if discrete:
            assert design.dt is not None
            d = shared.sampled[j] if shared is not None else discretize(model, design.dt)
            a, b_u, b_d, b_f, c = d.A, d.B_u, d.B_d, d.B_f, d.C
            b_d = b_d * model.disturbance_bound
            noise.append(model.position_resolution / np.sqrt(12.0))
        else:
            a, b_u, b_d, b_f, c = model.A, model.B_u, model.B_d, model.B_f, model.C
        s = balancing_scale(a, np.hstack([b_u, b_d, b_f]), c / np.abs(c).max())
        blocks_a.append(a * (1.0 / s)[:, None] * s[None, :])
        blocks_bf.append(b_f / s[:, None])
        blocks_bd.append(b_d / s[:, None])
        blocks_bu.append(b_u / s[:, None])
        blocks_c.append(c * s[None, :])
    a_p = sla.block_diag(*blocks_a)
    c_y = sla.block_diag(*blocks_c)
    z_map = relative_output_map(len(members))
    n_p, n_f, m = a_p.shape[0], design.n_states, len(members)
    if discrete:
        poles = np.asarray(design.reference_poles)
        a_m, b_m, c_m, d_m = np.diag(poles), np.diag(1.0 - poles), np.eye(m), np.zeros((m, m))
    else:
        a_m, b_m = np.zeros((0, 0)), np.zeros((0, m))
        c_m, d_m = np.zeros((m, 0)), np.eye(m)
    n_m = a_m.shape[0]
    k = np.diag(design.k)
    total = n_p + n_f + n_m
    a_cl = np.zeros((total, total))
    a_cl[:n_p, :n_p] = a_p
    a_cl[n_p : n_p + n_f, :n_p] = design.B_z @ z_map @ c_y
    a_cl[n_p : n_p + n_f, n_p : n_p + n_f] = design.A
    a_cl[n_p + n_f :, n_p + n_f :] = a_m

    def stack(top: FloatArray, mid: FloatArray, low: FloatArray) -> FloatArray:
        return np.vstack([top, mid, low])

    zeros_m = np.zeros((n_m, m))
    b = {
        "f": stack(sla.block_diag(*blocks_bf), np.zeros((n_f, m)), b_m),
        "d": stack(sla.block_diag(*blocks_bd), np.zeros((n_f, m)), zeros_m),
        "u": stack(sla.block_diag(*blocks_bu), design.B_u, zeros_m),
    }
    c_r = np.hstack([design.D_z @ z_map @ c_y, design.C, np.zeros((m, n_m))])
    c_e = np.hstack([design.D_z @ z_map @ c_y, design.C, -k @ c_m])
    zero = np.zeros((m, m))
    d_r = {"f": zero, "d": zero, "u": zero}
    d_e = {"f": -k @ d_m, "d": zero, "u": zero}
    if discrete:
        # (B_z Z) first, as in A: Z has entries 0 and ±1, so B_z Z keeps the exact zeros between
        # the agents' blocks; B_z (Z diag(σ)) would leave rounding residues (1e-20) there,
        # which join the blocks (gateway.synthesis.hinf_blocks) and cost the dense computation.
        noise_in = np.diag(noise)
        b["n"] = stack(np.zeros((n_p, m)), design.B_z @ z_map @ noise_in, zeros_m)
        d_r["n"] = design.D_z @ z_map @ noise_in
        d_e["n"] = d_r["n"]
    return ClosedLoop(design.dt, a_cl, b, c_r, c_e, d_r, d_e)


def channel_norm(
    loop: ClosedLoop,
    inputs: tuple[str, ...],
    *,
    matched: bool,
    blocks: BlockCache | None = None,
) -> float:
    """H∞ norm from the input groups ``inputs`` to ``r - K M f`` (matched) or to ``r``.

    ``blocks``: the norms of closed-loop blocks already computed (see :class:`SharedWork`).
    """
    present = [g for g in inputs if g in loop.B]
    b = np.hstack([loop.B[g] for g in present])
    c = loop.C_e if matched else loop.C_r
    d_src = loop.D_e if matched else loop.D_r
    d = np.hstack([d_src[g] for g in present])
    return hinf_norm(loop.A, b, c, d, loop.dt, cache=blocks).value


def verify(
    design: FilterDesign,
    models: Mapping[int, AgentModel],
    lambdas: tuple[float, float, float] = (1.0, 1.0, 1.0),
    shared: SharedWork | None = None,
) -> FilterDesign:
    """Return ``design`` with its :class:`Verification` filled in.

    A design that fails is returned with the reasons, never raised. ``shared`` is the work
    shared with the other gateways' verification (:class:`SharedWork`, made for the design's
    period; for another period it is a :class:`~gateway.errors.ConfigError`).
    """
    loop = closed_loop(design, models, shared)
    blocks = shared.blocks if shared is not None else None
    reasons: list[str] = []
    if design.dt is not None:
        radius = spectral_radius(loop.A)
        loop_margin = 1.0 - radius
        margin = 1.0 - spectral_radius(design.A)
    else:
        radius = spectral_abscissa(loop.A)
        loop_margin = -radius
        margin = -spectral_abscissa(design.A)
    stable = loop_margin > 0 and margin > 0
    if not stable:
        reasons.append(
            f"not stable (filter margin {margin:.3g}, closed-loop margin {loop_margin:.3g})"
        )
    alpha = design.parameters.get("alpha")
    if design.dt is None and alpha is not None and not radius < -alpha / 2:
        # Theorem 1's α P term places every closed-loop eigenvalue left of -α/2, the plant's
        # own modes included: a "solution" that does not is solver tolerance, not a proof.
        reasons.append(
            f"violates its own pole region: a closed-loop eigenvalue has real part"
            f" {radius:.4g}, the LMIs require < -α/2 = {-alpha / 2:.4g}"
        )
    if not stable:
        nan = float("nan")
        verified = Norms(nan, nan, nan, nan)
        objective = trivial = float("inf")
    else:
        disturbance = ("d", "n")
        verified = Norms(
            fault=channel_norm(loop, ("f",), matched=True, blocks=blocks),
            disturbance=channel_norm(loop, disturbance, matched=False, blocks=blocks),
            command=channel_norm(loop, ("u",), matched=False, blocks=blocks),
            joint=channel_norm(loop, ("f", *disturbance), matched=True, blocks=blocks),
        )
        for name in ("fault", "disturbance", "command", "joint"):
            got = getattr(verified, name)
            bound = getattr(design.certified, name)
            allowed = max(bound * (1.0 + RELATIVE_TOLERANCE), ZERO_TOLERANCE)
            if not got <= allowed:
                reasons.append(
                    f"verified {name} norm {got:.6g} exceeds the certified bound {bound:.6g}"
                    f" by more than {RELATIVE_TOLERANCE:.0%}"
                )
        # The trivial filter r = 0 has T_rf - K M = -K M, T_rd = T_ru = 0.
        k_m = max(float(np.max(design.k)), 0.0)
        trivial = lambdas[0] * k_m
        objective = verified.objective(lambdas)
    margin_trivial = 1.0 - objective / trivial if np.isfinite(trivial) and trivial > 0 else -1.0
    if not margin_trivial > 0:
        reasons.append(
            f"does not beat the trivial filter r = 0 (cost {objective:.6g} against {trivial:.6g})"
        )
    verification = Verification(
        norms=verified,
        spectral_radius=radius,
        stability_margin=margin,
        trivial_objective=trivial,
        objective=objective,
        margin_over_trivial=margin_trivial,
        accepted=not reasons,
        reasons=tuple(reasons),
    )
    return replace(design, verification=verification)
