"""``hil-fdi sweep``: Theorem 1 feasibility over a grid of α and φ (the paper's Tables 1-2).

Why no feasible design of Theorem 1 beats r = 0 is explained in ``docs/paper.md``.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from gateway.cli._options import add_config_argument, number_in, positive_numbers
from gateway.cli._output import ProgressLine, table
from gateway.model.system import PaperParameters
from gateway.store.config import load_system

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _agents(text: str) -> list[int]:
    """Comma-separated agent ids (``--agents``), at least one."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated agent ids, e.g. 1,3, got {text!r}"
        )
    return values


def _do_sweep(args: argparse.Namespace) -> int:
    from gateway.synthesis.paper import paper_design  # noqa: PLC0415 (cvxpy: slow import)
    from gateway.synthesis.verify import verify  # noqa: PLC0415 (H∞ norms: slow import)

    system = load_system(args.config)
    agents = args.agents or list(system.agent_ids)
    grid = [(a, p) for a in args.alphas for p in args.phis]
    progress = ProgressLine("sweep")
    cells: dict[tuple[int, float, float], str] = {}
    total = len(grid) * len(agents)
    done = 0
    for alpha, phi in grid:
        params = PaperParameters(alpha=alpha, phi=phi, lambdas=system.paper.lambdas)
        for i in agents:
            result = paper_design(
                i, system, params, feasibility_only=True, time_limit=args.time_limit
            )
            if result.design is None:
                cells[(i, alpha, phi)] = "NO"
            else:
                d = verify(result.design, system.models, params.lambdas)
                ok = not any(
                    "exceeds" in r or "stable" in r or "pole region" in r
                    for r in d.verification.reasons
                )
                cells[(i, alpha, phi)] = "OK" if ok else "NV"
            done += 1
            progress.update(done, total, f"agent {i} α={alpha:g} φ={phi:g}")
    for i in agents:
        print(f"\nAgent {i}: Theorem 1 feasibility (rows α, columns φ)")
        rows = [[f"α={a:g}", *[cells[(i, a, p)] for p in args.phis]] for a in args.alphas]
        print(table(["", *[f"φ={p:g}" for p in args.phis]], rows))
    print(
        "\nOK: LMIs solved and the design passed independent verification (stable, verified"
        " norms within 1 % of the certified ones); NV: solved but failed that verification;"
        " NO: the solver found no solution. Feasible designs of Theorem 1 never beat r = 0"
        " (γ1 ≥ ||K|| ≥ 1, docs/paper.md)."
    )
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="Theorem 1 feasibility over α and φ (Tables 1-2)",
        description="Solve Theorem 1 over a grid of α and φ and print OK/NO.",
    )
    add_config_argument(p)
    p.add_argument(
        "--alphas",
        type=positive_numbers("0.01,0.1"),
        default=[0.01, 0.1, 1.0, 10.0],
        help="comma-separated α values (default 0.01,0.1,1,10)",
    )
    p.add_argument(
        "--phis",
        type=positive_numbers("0.01,0.1"),
        default=[5e2, 5e4, 5e6, 5e8],
        help="comma-separated φ values (default 5e2,5e4,5e6,5e8)",
    )
    p.add_argument(
        "--agents",
        type=_agents,
        default=None,
        help="comma-separated gateway agents (default: all)",
    )
    p.add_argument(
        "--time-limit",
        type=number_in(0.0, above=True, unit="s"),
        default=20.0,
        help="seconds per solver and cell before the cell counts as NO (default 20)",
    )
    p.set_defaults(func=_do_sweep)
