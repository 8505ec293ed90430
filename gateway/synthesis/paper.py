"""Theorem 1 of Cao et al. as printed, with the typographical corrections written down.

Filter (12), continuous time: ``x̂' = A_C x̂ + B_C z``, ``ẑ = C̄ x̂``, ``r = H (z - ẑ)``,
with ``C̄ = C̃`` (the LMIs treat ``C̄`` as given and use ``C̃`` in its place) and no command
input. Closed loop (13): ``A_t = [[Ã, 0], [B_C C̃, A_C]]``, ``B_t = [B̃; 0]``,
``C_t = [H C̃, -H C̃]``, ``D̂_tf = -K`` (``D_f = 0``).

LMIs (19)-(23) with the slack ``X = [[X1, -X2], [-X2, X2]]`` (33), ``S = X2ᵀ A_C`` and
``R = X2ᵀ B_C``; for each channel ``(B, D) ∈ {(B̃_f, -K), (B̃_d, 0), (B̃_u, 0)}``::

    [[α P + φ Herm(Γ11),  P + Γ11 - φ Xᵀ,  φ Xᵀ B_t,  C_tᵀ],
     [*,                  -Herm(X),        Xᵀ B_t,    0   ],
     [*,                  *,               -γ² I,     Dᵀ  ],
     [*,                  *,               *,         -I  ]]  < 0,
    Γ11 = A_tᵀ X = [[Ãᵀ X1 - C̃ᵀ Rᵀ, -Ãᵀ X2 + C̃ᵀ Rᵀ], [-Sᵀ, Sᵀ]].

Corrections to the printed text (each re-derived from (25)-(33)):

1. (22) prints ``-γ_i1² I`` in the disturbance LMI; it is ``-γ_i2² I``.
2. (27) lost its γ: ``N_c = [[-γ_i1² I, 0], [0, I]]``; (24)'s ``λ_1i`` (and (38)/(39)'s
   ``λ_2i``, ``λ_3i``) are the bounds ``γ_i1`` (``γ_i2``, ``γ_i3``), not the weights.
3. The (2,2) block is printed ``Γ_i22 = Herm(X_i)``; Finsler's lemma with ``V = [φI, I, 0]``
   (31)-(32) gives ``-Herm(X_i)`` ((34) shows ``-X_i``, having lost the Herm and a factor).
4. The (1,2) block is ``P + Γ11 - φ Xᵀ``; the paper's ``Γ12 = Γ11 - φX`` is the same only
   when ``X`` is symmetric, which (33) does not impose.
5. (37)'s ``P_i1+i2`` is ``P_i1 + Γ_i12`` and ``-2/i1`` is ``-γ_i1²``; several blocks lost
   their subscripts (``σ``/``Γ``/``Π``/``Ω`` are the same blocks for the three channels).
6. The printed objective ``λ1γ1 + λ2γ2 + λ3γ3`` is not convex in variables where ``γ²``
   enters the LMIs and the three LMIs share ``X, R, S, H``; we minimise ``Σ λ_k γ_k²``
   (linear in ``γ_k²``) and report ``γ_k``.
7. Strict inequalities are imposed with a small margin; ``I - K < 0`` (19) as ``K ≥ I``.

The LMIs are invariant under a state similarity of the virtual model and an invertible map
of ``z`` (``P``, ``X``, ``R``, ``S``, ``H`` absorb them), so they are solved on the balanced
model with ``z`` mapped to positions normalised by their DC fault gains: this changes only the
conditioning, not the problem. Faults, disturbances and commands keep the paper's units.
"""

from __future__ import annotations

import time
from typing import Any

import cvxpy as cp
import numpy as np

from gateway.model.lti import balancing_scale
from gateway.model.system import PaperParameters, SystemConfig
from gateway.model.topology import virtual_model
from gateway.synthesis.design import FilterDesign, Norms, Verification, frozen

LMI_MARGIN = 1e-8
SOLVED = ("optimal", "optimal_inaccurate")


class PaperResult:
    """Outcome of one Theorem 1 solve: a design, or the solver's reason for ``NO``."""

    def __init__(self, design: FilterDesign | None, status: str, solve_time: float) -> None:
        self.design = design
        self.status = status
        self.solve_time = solve_time

    @property
    def feasible(self) -> bool:
        return self.design is not None


def paper_design(
    agent_id: int,
    system: SystemConfig,
    parameters: PaperParameters | None = None,
    *,
    feasibility_only: bool = False,
    time_limit: float | None = None,
) -> PaperResult:
    """Solve Theorem 1 for gateway ``agent_id`` (continuous time); not yet verified.

    ``feasibility_only`` drops the objective (the paper's Tables 1-2 ask only whether the LMIs
    have a solution); ``time_limit`` bounds each solver's run, in seconds.
    """
    params = parameters or system.paper
    vm = virtual_model(agent_id, system.models, system.topology)
    members = vm.members
    m = len(members)
    # State scaling per agent and output map W: z -> normalised positions (see module doc).
    scales = []
    gains = []
    for j in members:
        model = system.models[j]
        gain = abs(model.dc_gain("f"))
        scales.append(balancing_scale(model.A, np.hstack([model.B_u, model.B_d]), model.C / gain))
        gains.append(gain)
    s = np.concatenate(scales)
    w = np.diag(1.0 / np.array(gains)) @ np.linalg.inv(vm.Z)
    a = vm.A * (1.0 / s)[:, None] * s[None, :]
    # Time unit τ = 1 / (fastest mode): A, B -> τA, τB, α -> τα, φ -> τφ is the same problem
    # (norms are invariant, and the LMIs map onto each other with P -> P/τ, X -> X/τ²).
    tau = 1.0 / float(np.max(np.abs(np.linalg.eigvals(a))))
    a = tau * a
    b = {
        "f": tau * vm.B_f / s[:, None],
        "d": tau * vm.B_d / s[:, None],
        "u": tau * vm.B_u / s[:, None],
    }
    c = w @ vm.C * s[None, :]
    n = a.shape[0]

    alpha, phi = params.alpha * tau, params.phi * tau
    # Slack variables enter as X = Y / φ (and S, R likewise): a bijective change of variables
    # that keeps φ·Herm(AᵀX) of the size of P; without it the LMI spans ~12 decades at φ = 5e6.
    y1 = cp.Variable((n, n))
    y2 = cp.Variable((n, n))
    s_til = cp.Variable((n, n))
    r_til = cp.Variable((n, m))
    x1, x2, s_var, r_var = y1 / phi, y2 / phi, s_til / phi, r_til / phi
    h = cp.Variable((m, m))
    k = cp.Variable(m)
    mu = cp.Variable(3)
    p = [cp.Variable((2 * n, 2 * n), symmetric=True) for _ in range(3)]
    x = cp.bmat([[x1, -x2], [-x2, x2]])
    gamma11 = cp.bmat([[a.T @ x1 - c.T @ r_var.T, -a.T @ x2 + c.T @ r_var.T], [-s_var.T, s_var.T]])
    c_t = cp.hstack([h @ c, -h @ c])
    k_mat = cp.diag(k)
    constraints: list[Any] = [k >= 1.0, mu >= 0]
    for idx, (channel, d_hat) in enumerate(
        (("f", -k_mat), ("d", np.zeros((m, m))), ("u", np.zeros((m, m))))
    ):
        p_k = p[idx]
        xt_b = cp.vstack([x1.T @ b[channel], -x2.T @ b[channel]])
        big = cp.bmat(
            [
                [
                    alpha * p_k + phi * (gamma11 + gamma11.T),
                    p_k + gamma11 - phi * x.T,
                    phi * xt_b,
                    c_t.T,
                ],
                [(p_k + gamma11 - phi * x.T).T, -(x + x.T), xt_b, np.zeros((2 * n, m))],
                [phi * xt_b.T, xt_b.T, -mu[idx] * np.eye(m), d_hat.T],
                [c_t, np.zeros((m, 2 * n)), d_hat, -np.eye(m)],
            ]
        )
        size = 4 * n + 2 * m
        constraints += [
            (big + big.T) / 2 << -LMI_MARGIN * np.eye(size),
            p_k >> LMI_MARGIN * np.eye(2 * n),
        ]
    lam = np.array(params.lambdas)
    objective = cp.Minimize(0) if feasibility_only else cp.Minimize(lam @ mu)
    problem = cp.Problem(objective, constraints)
    started = time.perf_counter()
    solver, status = solve_with_fallback(problem, time_limit)
    solve_time = time.perf_counter() - started
    if status not in SOLVED or mu.value is None:
        return PaperResult(None, status, solve_time)

    # A_C = X2⁻ᵀ S, B_C = X2⁻ᵀ R; the 1/φ of the change of variables cancels.
    y2v = np.asarray(y2.value)
    a_c = np.linalg.solve(y2v.T, np.asarray(s_til.value)) / tau
    b_c = np.linalg.solve(y2v.T, np.asarray(r_til.value)) / tau
    hv = np.asarray(h.value)
    gam = np.sqrt(np.maximum(np.asarray(mu.value), 0.0))
    design = FilterDesign(
        method="paper",
        agent_id=agent_id,
        members=members,
        dt=None,
        A=frozen(a_c),
        B_z=frozen(b_c @ w),
        B_u=frozen(np.zeros((n, m))),
        C=frozen(-hv @ c),
        D_z=frozen(hv @ w),
        A_coast=frozen(np.eye(n)),
        k=frozen(np.asarray(k.value)),
        reference_poles=frozen(np.zeros(0)),
        blocks=(),  # one coupled filter: no per-agent blocks
        certified=Norms(
            fault=float(gam[0]),
            disturbance=float(gam[1]),
            command=float(gam[2]),
            joint=float(np.hypot(gam[0], gam[1])),
        ),
        verification=Verification.pending(),
        solver=solver,
        status=status,
        solve_time=solve_time,
        model_hash=system.model_hash,
        parameters={"alpha": params.alpha, "phi": params.phi, "time_unit": tau},
    )
    return PaperResult(design, status, solve_time)


def solve_with_fallback(problem: cp.Problem, time_limit: float | None = None) -> tuple[str, str]:
    """Clarabel first; SCS when Clarabel stops on a numerical error.

    The paper's optimum is degenerate (``H = 0`` is optimal; docs/numerics.md, Trivial optima),
    which Clarabel's interior point method does not always survive. SCS's answer is no more trusted
    than Clarabel's: the design is verified independently either way. Returns
    ``(solver, status)``; ``status`` carries the solver's reason when nothing was solved.
    """
    reasons = []
    clarabel: dict[str, Any] = {}
    scs: dict[str, Any] = {"eps": 1e-8, "max_iters": 50_000}
    if time_limit is not None:
        clarabel["time_limit"] = time_limit
        scs["time_limit_secs"] = time_limit
    for solver, options in ((cp.CLARABEL, clarabel), (cp.SCS, scs)):
        try:
            problem.solve(solver=solver, **options)
        except cp.error.SolverError as exc:
            reasons.append(f"{solver}: {str(exc).split('.')[0]}")
            continue
        status = str(problem.status)
        if status in SOLVED or status.startswith("infeasible"):
            return solver, status
        reasons.append(f"{solver}: {status}")
    return "+".join(r.split(":")[0] for r in reasons), "; ".join(reasons)


__all__ = ["PaperResult", "paper_design"]
