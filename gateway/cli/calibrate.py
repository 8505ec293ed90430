"""``hil-fdi calibrate``: thresholds (41) from fault-free Monte Carlo runs."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.cli._options import add_config_argument, int_in, number_in
from gateway.cli._output import REPORTER, table
from gateway.sim.scenario import MAX_DURATION
from gateway.store.artifacts import output_file
from gateway.store.config import load_scenario, load_system
from gateway.workflows import (
    CALIBRATION_SEED_BASE,
    DEFAULT_DESIGN,
    DEFAULT_THRESHOLDS,
    calibrate_to,
    ensure_design,
)

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_calibrate(args: argparse.Namespace) -> int:
    output_file(args.out, "thresholds file")  # before the runs: refused now, not after them
    system = load_system(args.config)
    scenario = load_scenario(args.scenario)
    designs = ensure_design(system, args.design, REPORTER)
    started = time.perf_counter()
    thresholds = calibrate_to(
        args.out,
        system,
        designs,
        scenario,
        runs=args.runs,
        duration=args.duration,
        seed_base=args.seed_base,
        warmup=args.warmup,
        margin=args.margin,
        persistence=args.persistence,
        reporter=REPORTER,
    )
    elapsed = time.perf_counter() - started
    rows = [
        [i, j, g.observed_inf[q], g.observed_sup[q], g.lower[q], g.upper[q]]
        for i, g in sorted(thresholds.gateways.items())
        for q, j in enumerate(g.members)
    ]
    print(table(["gateway", "agent", "inf r", "sup r", "lower", "upper"], rows))
    simulated = args.runs * args.duration
    print(
        f"\n{args.runs} fault-free runs of {args.duration:g} s"
        f" (seeds {thresholds.seeds[0]}..{thresholds.seeds[-1]}),"
        f" warm-up {args.warmup:g} s, margin {args.margin:.0%} of the half-band,"
        f" persistence {thresholds.persistence.k} of {thresholds.persistence.n} cycles."
        f"\n{simulated:g} s simulated in {elapsed:.1f} s ({simulated / elapsed:.0f}x real time)."
        f"\nthresholds written to {args.out}"
    )
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="thresholds from fault-free Monte Carlo runs",
        description="Simulate fault-free runs with random admissible commands and"
        " disturbances and set each residual's thresholds (equation 41).",
    )
    add_config_argument(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario whose admissible set is used (default: the paper scenario)",
    )
    p.add_argument(
        "--design",
        type=Path,
        default=DEFAULT_DESIGN,
        help=f"design artifact (default {DEFAULT_DESIGN}; made if missing)",
    )
    p.add_argument("--runs", type=int_in(1), default=20, help="number of runs (default 20)")
    p.add_argument(
        "--duration",
        type=number_in(0.0, MAX_DURATION, above=True, unit="s"),
        default=60.0,
        help="seconds per run (default 60)",
    )
    p.add_argument(
        "--seed-base",
        type=int_in(0),
        default=CALIBRATION_SEED_BASE,
        help=f"first seed (default {CALIBRATION_SEED_BASE})",
    )
    p.add_argument(
        "--warmup",
        type=number_in(0.0, unit="s"),
        default=1.0,
        help="seconds ignored at the start of each run (default 1)",
    )
    p.add_argument(
        "--margin",
        type=number_in(0.0),
        default=0.25,
        help="widening of the band, fraction of its half-width (default 0.25)",
    )
    p.add_argument(
        "--persistence",
        default="3/5",
        help="K/N: alarm when K of the last N cycles exceed (default 3/5)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_THRESHOLDS,
        help=f"thresholds file (default {DEFAULT_THRESHOLDS})",
    )
    p.set_defaults(func=_do_calibrate)
