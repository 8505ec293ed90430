"""``hil-fdi calibrate``: thresholds (41) from fault-free Monte Carlo runs."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.cli._options import add_config_argument, int_in, number_in, positive_numbers
from gateway.cli._output import REPORTER, table
from gateway.fdi.sequential import (
    DEFAULT_ORDER,
    DEFAULT_OSCILLATION_HZ,
    DEFAULT_OSCILLATION_TIME,
    DEFAULT_SHIFTS,
    MAX_ORDER,
    CusumSettings,
)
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
        cusum=_cusum_settings(args),
        reporter=REPORTER,
    )
    elapsed = time.perf_counter() - started
    rows = [
        [i, j, g.observed_inf[q], g.observed_sup[q], g.lower[q], g.upper[q]]
        + ([] if g.cusum is None else [g.cusum.observed_sup[q], g.cusum.limit[q]])
        for i, g in sorted(thresholds.gateways.items())
        for q, j in enumerate(g.members)
    ]
    headers = ["gateway", "agent", "inf r", "sup r", "lower", "upper"]
    if args.decision == "cusum":
        headers += ["sup CUSUM", "CUSUM limit"]
    print(table(headers, rows))
    simulated = args.runs * args.duration
    decision = "Decision: the residual against its band."
    if args.decision == "cusum":
        hz = args.cusum_oscillation_hz
        resonators = (
            "no resonators"
            if not hz
            else f"{len(hz)} resonators {min(hz):g}..{max(hz):g} Hz,"
            f" {args.cusum_oscillation_time:g} s"
        )
        decision = (
            f"Decision: the CUSUM bank (whitening order {args.cusum_order}, shifts"
            f" {', '.join(f'{v:g}' for v in args.cusum_shifts)}; {resonators}), its limit the"
            " sup widened by the margin."
        )
    print(
        f"\n{args.runs} fault-free runs of {args.duration:g} s"
        f" (seeds {thresholds.seeds[0]}..{thresholds.seeds[-1]}),"
        f" warm-up {args.warmup:g} s, margin {args.margin:.0%} of the half-band,"
        f" persistence {thresholds.persistence.k} of {thresholds.persistence.n} cycles."
        f"\n{decision}"
        f"\n{simulated:g} s simulated in {elapsed:.1f} s ({simulated / elapsed:.0f}x real time)."
        f"\nthresholds written to {args.out}"
    )
    return 0


def _cusum_settings(args: argparse.Namespace) -> CusumSettings | None:
    if args.decision != "cusum":
        return None
    return CusumSettings(
        order=args.cusum_order,
        shifts=tuple(args.cusum_shifts),
        oscillation_hz=tuple(args.cusum_oscillation_hz),
        oscillation_time=args.cusum_oscillation_time,
    )


_positive_hz = positive_numbers("2,5,8")


def _frequencies(text: str) -> list[float]:
    """``none`` (no resonators) or comma-separated frequencies > 0 Hz."""
    return [] if text.strip().lower() == "none" else _positive_hz(text)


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
        "--decision",
        choices=("bands", "cusum"),
        default="bands",
        help="how the gateways decide: 'bands', the residual against its band (default), or"
        " 'cusum', the sequential test: the residual whitened by an autoregressive fit on these"
        " runs, into a bank of two-sided CUSUMs and oscillation resonators, whose statistic is"
        " judged against its sup"
        " widened by --margin (docs/decision.md)",
    )
    p.add_argument(
        "--cusum-order",
        type=int_in(1, MAX_ORDER),
        default=DEFAULT_ORDER,
        help=f"autoregressive order of the whitening (default {DEFAULT_ORDER})",
    )
    p.add_argument(
        "--cusum-shifts",
        type=positive_numbers("0.01,0.03,0.1"),
        default=list(DEFAULT_SHIFTS),
        help="residual shifts the CUSUMs are tuned for, comma-separated (default "
        + ",".join(f"{v:g}" for v in DEFAULT_SHIFTS)
        + ")",
    )
    p.add_argument(
        "--cusum-oscillation-hz",
        type=_frequencies,
        default=list(DEFAULT_OSCILLATION_HZ),
        help="frequencies of the oscillation resonators beside the CUSUMs, Hz, comma-separated,"
        " or 'none' for the CUSUMs alone (default 1 to 10 Hz in steps of 0.25)",
    )
    p.add_argument(
        "--cusum-oscillation-time",
        type=number_in(0.0, above=True, unit="s"),
        default=DEFAULT_OSCILLATION_TIME,
        help=f"time constant of the resonators (default {DEFAULT_OSCILLATION_TIME:g} s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_THRESHOLDS,
        help=f"thresholds file (default {DEFAULT_THRESHOLDS})",
    )
    p.set_defaults(func=_do_calibrate)
