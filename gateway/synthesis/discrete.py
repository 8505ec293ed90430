"""The deployed design: a discrete-time residual generator at the CAN frame period.

As docs/paper.md (Errors in the paper and how the code handles them) and docs/numerics.md
explain, it departs from the paper's continuous filter (12) where the paper cannot work on a
rig, and says so:

* **Exact sampling.** Each agent is discretised by ZOH at the frame period (its lightly damped
  modes at 549 Hz and 46.5 kHz lie above the Nyquist frequency of a 1 kHz frame rate).
* **Known commands.** The commands are on the bus, so every residual block runs an observer of
  its agent driven by the command, ``x̂⁺ = A x̂ + B_u u + L (y - C x̂)``; its innovation
  ``ε = y - C x̂`` does not depend on ``u`` at all, so ``T_ru = 0`` by construction (with
  ``B_f = B_u`` the paper's filter, which does not take ``u``, has ``T_ru ≡ T_rf``).
* **Dynamic reference.** Component ``j`` of ``r`` tracks ``k_j M_j(z) f_j`` with
  ``M_j(z) = (1 - a_j) / (z - a_j)``, a first-order low-pass at the agent's reference
  bandwidth (a static ``K`` cannot be matched by a strictly proper ``T_rf``: ``γ1 ≥ 1``).
  ``k_j ≥ 1`` is a decision variable, as ``K ≥ I`` in (19).
* **One agent per LMI.** The virtual model is block-diagonal and ``z_i`` is an invertible map
  of the stacked positions, so the design separates by agent: a post-filter
  ``R_j = (A_F, B_F, C_F, D_F)`` on the innovation of agent ``j`` minimises
  ``||[T_rf - k M, T_rd]||∞`` (disturbance normalised by its admissible bound, sensor
  quantisation as a second disturbance). The gateway's filter is the block-diagonal assembly
  composed with ``Z_i⁻¹`` so that it takes the paper's ``z_i``.
* **LMI.** The full-order discrete H∞ filtering LMI with ``P = [[X, Z], [Z, Z]]``,
  ``Q = Z A_F``, ``F = Z B_F`` (convex and lossless for a full-order filter), bounded real
  lemma with γ entering linearly, solved with Clarabel on the balanced, output- and
  disturbance-scaled model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from gateway.errors import SynthesisError
from gateway.model.agents import AgentModel, FloatArray
from gateway.model.lti import balancing_scale, discretize, transfer_at
from gateway.model.topology import Topology, VirtualModel, virtual_model
from gateway.synthesis.design import FilterBlock, FilterDesign, Norms, Verification, frozen

ACCEPTED_STATUSES = ("optimal", "optimal_inaccurate")
LMI_MARGIN = 1e-9


@dataclass(frozen=True, slots=True)
class BlockDesign:
    """Residual generator of one agent, in its scaled coordinates.

    ``x_s = x / s`` (state scaling), ``y_s = y / g`` (output scaling by the fault-to-position
    gain at the reference bandwidth). Observer ``(A, B_u, C, L)`` and post-filter
    ``(A_F, B_F, C_F, D_F)`` act on ``y_s``.
    """

    agent_id: int
    dt: float
    s: FloatArray
    g: float
    A: FloatArray
    B_u: FloatArray
    C: FloatArray
    L: FloatArray
    A_F: FloatArray
    B_F: FloatArray
    C_F: FloatArray
    D_F: FloatArray
    k: float
    a: float
    gamma: float
    status: str
    solve_time: float

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0] + self.A_F.shape[0])


def design_block(model: AgentModel, dt: float, reference_bandwidth_hz: float) -> BlockDesign:
    """Design the residual block of one agent (see the module docstring)."""
    if not reference_bandwidth_hz > 0 or reference_bandwidth_hz >= 0.5 / dt:
        raise SynthesisError(
            f"agents.{model.agent_id}.reference_bandwidth_hz: expected a frequency in"
            f" (0, {0.5 / dt:g}) Hz (below Nyquist), got {reference_bandwidth_hz!r}"
        )
    plant = discretize(model, dt)
    n = plant.A.shape[0]
    omega_ref = 2.0 * np.pi * reference_bandwidth_hz * dt
    g = abs(transfer_at(plant.A, plant.B_f, plant.C, np.exp(1j * omega_ref)))
    if not g > 0:
        raise SynthesisError(f"agents.{model.agent_id}: the fault does not reach the position")
    b_d = plant.B_d * model.disturbance_bound
    s = balancing_scale(plant.A, np.hstack([plant.B_u, plant.B_f, b_d]), plant.C / g)
    a_s = plant.A * (1.0 / s)[:, None] * s[None, :]
    b_us = plant.B_u / s[:, None]
    b_fs = plant.B_f / s[:, None]
    b_ds = b_d / s[:, None]
    c_s = plant.C * s[None, :] / g
    sigma = model.position_resolution / np.sqrt(12.0) / g

    # Observer gain: steady-state Kalman gain with f and d as process noise. Any stabilising L
    # gives the same achievable γ (the innovation is an invertible stable map of y - G_u u
    # since A is stable); L only sets how fast the observer forgets a wrong initial state.
    q = b_fs @ b_fs.T + b_ds @ b_ds.T
    r_meas = np.array([[max(sigma**2, 1e-4)]])
    p = sla.solve_discrete_are(a_s.T, c_s.T, q, r_meas)
    gain = a_s @ p @ c_s.T @ np.linalg.inv(c_s @ p @ c_s.T + r_meas)
    a_e = a_s - gain @ c_s

    a_ref = float(np.exp(-omega_ref))
    na = n + 1
    a_aug = np.zeros((na, na))
    a_aug[:n, :n] = a_e
    a_aug[n, n] = a_ref
    # Inputs of the design plant: w = [f, d / d_max, n / σ_n].
    b_w = np.zeros((na, 3))
    b_w[:n, 0:1] = b_fs
    b_w[n, 0] = 1.0 - a_ref
    b_w[:n, 1:2] = b_ds
    b_w[:n, 2:3] = -gain * sigma
    d_w = np.array([[0.0, 0.0, sigma]])
    c_y = np.zeros((1, na))
    c_y[0, :n] = c_s

    x = cp.Variable((na, na), symmetric=True)
    z = cp.Variable((na, na), symmetric=True)
    q_var = cp.Variable((na, na))
    f_var = cp.Variable((na, 1))
    c_f = cp.Variable((1, na))
    d_f = cp.Variable((1, 1))
    k = cp.Variable()
    gamma = cp.Variable()
    target = cp.hstack([np.zeros((1, n)), cp.reshape(k, (1, 1), order="C")])
    m = b_w.shape[1]
    p_mat = cp.bmat([[x, z], [z, z]])
    pa = cp.bmat([[x @ a_aug + f_var @ c_y, q_var], [z @ a_aug + f_var @ c_y, q_var]])
    pb = cp.vstack([x @ b_w + f_var @ d_w, z @ b_w + f_var @ d_w])
    c_cl = cp.hstack([d_f @ c_y - target, c_f])
    d_cl = d_f @ d_w
    # Bounded real lemma, discrete time, γ linear:
    # [[P, P A, P B, 0], [*, P, 0, C'], [*, *, γ I, D'], [*, *, *, γ I]] > 0.
    lmi = cp.bmat(
        [
            [p_mat, pa, pb, np.zeros((2 * na, 1))],
            [pa.T, p_mat, np.zeros((2 * na, m)), c_cl.T],
            [pb.T, np.zeros((m, 2 * na)), gamma * np.eye(m), d_cl.T],
            [np.zeros((1, 2 * na)), c_cl, d_cl, gamma * np.eye(1)],
        ]
    )
    size = lmi.shape[0]
    constraints = [
        (lmi + lmi.T) / 2 >> LMI_MARGIN * np.eye(size),
        x - z >> LMI_MARGIN * np.eye(na),
        z >> LMI_MARGIN * np.eye(na),
        k >= 1.0,
    ]
    problem = cp.Problem(cp.Minimize(gamma), constraints)
    started = time.perf_counter()
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise SynthesisError(f"agent {model.agent_id}: Clarabel failed: {exc}") from exc
    solve_time = time.perf_counter() - started
    status = str(problem.status)
    if status not in ACCEPTED_STATUSES or gamma.value is None:
        raise SynthesisError(
            f"agent {model.agent_id}: discrete H∞ filter LMI not solved (Clarabel status {status})"
        )
    z_val = np.asarray(z.value)
    a_f = np.linalg.solve(z_val, np.asarray(q_var.value))
    b_f = np.linalg.solve(z_val, np.asarray(f_var.value))
    return BlockDesign(
        agent_id=model.agent_id,
        dt=dt,
        s=frozen(s),
        g=float(g),
        A=frozen(a_s),
        B_u=frozen(b_us),
        C=frozen(c_s),
        L=frozen(gain),
        A_F=frozen(a_f),
        B_F=frozen(b_f),
        C_F=frozen(np.asarray(c_f.value)),
        D_F=frozen(np.asarray(d_f.value)),
        k=float(k.value),
        a=a_ref,
        gamma=float(gamma.value),
        status=status,
        solve_time=solve_time,
    )


def assemble(
    vm: VirtualModel, blocks: dict[int, BlockDesign]
) -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, tuple[FilterBlock, ...]
]:
    """Assemble the gateway filter ``(A, B_z, B_u, C, D_z)`` that takes ``z_i`` and ``u_Ni``.

    Also returns ``A_coast``: the dynamics of a block whose measurements are missing, where the
    observer predicts from the commands alone (``x̂⁺ = A x̂ + B_u u``, no innovation) and the
    post-filter holds its state.
    """
    members = vm.members
    z_inv = np.linalg.inv(vm.Z)
    sizes = [blocks[j].n_states for j in members]
    total = sum(sizes)
    n_m = len(members)
    a = np.zeros((total, total))
    a_coast = np.eye(total)
    b_z = np.zeros((total, n_m))
    b_u = np.zeros((total, n_m))
    c = np.zeros((n_m, total))
    d_z = np.zeros((n_m, n_m))
    layout: list[FilterBlock] = []
    start = 0
    for q, j in enumerate(members):
        blk = blocks[j]
        n = blk.A.shape[0]
        stop = start + blk.n_states
        obs = slice(start, start + n)
        post = slice(start + n, stop)
        pick = z_inv[q : q + 1, :] / blk.g  # y_s,j = (Z⁻¹ z)_j / g
        a[obs, obs] = blk.A - blk.L @ blk.C
        a_coast[obs, obs] = blk.A
        a[post, obs] = -blk.B_F @ blk.C
        a[post, post] = blk.A_F
        b_z[obs, :] = blk.L @ pick
        b_z[post, :] = blk.B_F @ pick
        b_u[obs, q : q + 1] = blk.B_u
        c[q, obs] = -(blk.D_F @ blk.C)[0]
        c[q, post] = blk.C_F[0]
        d_z[q, :] = (blk.D_F @ pick)[0]
        layout.append(FilterBlock(agent_id=j, start=start, stop=stop, output=q))
        start = stop
    return (
        frozen(a),
        frozen(b_z),
        frozen(b_u),
        frozen(c),
        frozen(d_z),
        frozen(a_coast),
        tuple(layout),
    )


def design_blocks(
    models: dict[int, AgentModel], dt: float, reference_bandwidth_hz: dict[int, float]
) -> dict[int, BlockDesign]:
    """One block per agent (each is reused by every gateway that monitors that agent)."""
    return {j: design_block(models[j], dt, reference_bandwidth_hz[j]) for j in models}


def discrete_design(
    agent_id: int,
    models: dict[int, AgentModel],
    topology: Topology,
    dt: float,
    blocks: dict[int, BlockDesign],
    model_hash: str,
) -> FilterDesign:
    """The gateway filter of ``agent_id`` assembled from per-agent blocks (not yet verified)."""
    vm = virtual_model(agent_id, models, topology)
    a, b_z, b_u, c, d_z, a_coast, layout = assemble(vm, blocks)
    used = [blocks[j] for j in vm.members]
    gamma = max(b.gamma for b in used)
    return FilterDesign(
        method="discrete",
        agent_id=agent_id,
        members=vm.members,
        dt=dt,
        A=a,
        B_z=b_z,
        B_u=b_u,
        C=c,
        D_z=d_z,
        A_coast=a_coast,
        k=frozen([b.k for b in used]),
        reference_poles=frozen([b.a for b in used]),
        blocks=layout,
        certified=Norms(fault=gamma, disturbance=gamma, command=0.0, joint=gamma),
        verification=Verification.pending(),
        solver="CLARABEL",
        status="/".join(sorted({b.status for b in used})),
        solve_time=sum(b.solve_time for b in used),
        model_hash=model_hash,
        parameters={f"gamma.{b.agent_id}": b.gamma for b in used},
    )
