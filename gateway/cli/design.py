"""``hil-fdi design``: design and verify the residual filters, write the design artifact.

The scaling, the LMIs and the independent verification are described in ``docs/numerics.md``;
the paper's Theorem 1 (``--method paper``) and where the deployed design departs from it in
``docs/paper.md``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gateway.cli._options import add_config_argument, number_in
from gateway.cli._output import REPORTER, table
from gateway.errors import SynthesisError
from gateway.model.system import PaperParameters, SystemConfig
from gateway.store.artifacts import output_file, save_designs
from gateway.store.config import load_system
from gateway.workflows import ARTIFACTS, run_design

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers
    from gateway.synthesis.methods import DesignOutcome

DESIGN_HEADERS = [
    "agent",
    "method",
    "states",
    "LMI",
    "cert γ1",
    "ver γ1",
    "ver γ2",
    "ver γ3",
    "cert joint",
    "ver joint",
    "filter margin",
    "solve s",
    "verdict",
]


def design_rows(outcomes: Sequence[DesignOutcome]) -> list[list[object]]:
    rows: list[list[object]] = []
    for o in outcomes:
        d = o.design
        if d is None:
            rows.append(
                [
                    o.agent_id,
                    o.method,
                    "-",
                    "NO",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    f"{o.solve_time:.2f}",
                    o.status,
                ]
            )
            continue
        c, v = d.certified, d.verification
        rows.append(
            [
                o.agent_id,
                o.method,
                d.n_states,
                "OK",
                c.fault,
                v.norms.fault,
                v.norms.disturbance,
                v.norms.command,
                c.joint,
                v.norms.joint,
                v.stability_margin,
                f"{d.solve_time:.2f}",
                f"{'accepted' if v.accepted else 'REJECTED'}; beats r=0 by "
                f"{v.margin_over_trivial:+.1%}; {d.solver} {d.status}"
                + ("" if v.accepted else f" ({'; '.join(v.reasons)})"),
            ]
        )
    return rows


def block_rows(system: SystemConfig, outcomes: Sequence[DesignOutcome]) -> list[list[object]]:
    seen: dict[int, list[object]] = {}
    for o in outcomes:
        d = o.design
        if d is None or d.dt is None:
            continue
        for q, j in enumerate(d.members):
            if j in seen:
                continue
            corner = -np.log(d.reference_poles[q]) / (2 * np.pi * d.dt)
            block = next(b for b in d.blocks if b.agent_id == j)
            seen[j] = [
                j,
                system.models[j].kind,
                block.stop - block.start,
                float(corner),
                float(d.k[q]),
                d.parameters.get(f"gamma.{j}"),
            ]
    return [seen[j] for j in sorted(seen)]


def _do_design(args: argparse.Namespace) -> int:
    out = output_file(args.out or ARTIFACTS / f"design_{args.method}.json", "design artifact")
    system = load_system(args.config)
    params = None
    if args.method == "paper" and (args.alpha is not None or args.phi is not None):
        params = PaperParameters(
            alpha=args.alpha if args.alpha is not None else system.paper.alpha,
            phi=args.phi if args.phi is not None else system.paper.phi,
            lambdas=system.paper.lambdas,
        )
    outcomes = run_design(system, args.method, params, REPORTER)
    print(table(DESIGN_HEADERS, design_rows(outcomes)))
    if args.method == "discrete":
        print("\nResidual blocks (one LMI per monitored agent, shared by every gateway):")
        print(
            table(
                ["agent", "kind", "states", "M corner Hz", "k", "cert γ"],
                block_rows(system, outcomes),
            )
        )
    print(
        "\nγ1 = ||T_rf - K M||∞, γ2 = ||T_rd||∞, γ3 = ||T_ru||∞; 'cert' from the LMI, 'ver'"
        " recomputed from the final closed loop (frequency grid + Hamiltonian bisection)."
    )
    if args.method == "discrete":
        print("discrete: d normalised by its bound, γ2 includes position quantisation noise.")
    designs = {o.agent_id: o.design for o in outcomes if o.design is not None}
    if len(designs) == len(outcomes):
        save_designs(out, designs, system)
        print(f"design artifact written to {out}")
    else:
        print(
            f"no artifact written: the LMIs of agents "
            f"{[o.agent_id for o in outcomes if o.design is None]} were not solved"
        )
    rejected = [o.agent_id for o in outcomes if not o.accepted]
    if args.method == "discrete" and rejected:
        raise SynthesisError(f"the designs of agents {rejected} failed their verification")
    if rejected:
        print(f"not deployable (verification or r = 0 test failed): agents {rejected}")
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "design",
        help="design and verify the residual filters",
        description="Design the residual filter of every gateway agent, verify it"
        " independently and write the design artifact.",
    )
    add_config_argument(p)
    p.add_argument(
        "--method",
        choices=["discrete", "paper"],
        default="discrete",
        help="discrete: deployed design at the frame period (default); paper: Theorem 1",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="artifact path (default: artifacts/design_<method>.json)",
    )
    p.add_argument(
        "--alpha", type=number_in(0.0, above=True), default=None, help="paper: α (default 0.1)"
    )
    p.add_argument(
        "--phi", type=number_in(0.0, above=True), default=None, help="paper: φ (default 5e6)"
    )
    p.set_defaults(func=_do_design)
