"""``hil-fdi soak``: the fault-free gateway path for hours of simulated time, FAULTs counted.

The work is :func:`gateway.runtime.soak.soak` (FCC, ECUs and gateways in one thread, no bus);
this command prints a line per block and a summary. ``scripts/soak`` runs it.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from gateway.cli._options import add_config_argument, int_in, number_in
from gateway.cli._output import REPORTER, table
from gateway.runtime.soak import SoakBlock, soak
from gateway.store.config import load_scenario, load_system
from gateway.workflows import DEFAULT_DESIGN, DEFAULT_THRESHOLDS, ensure_design, ensure_thresholds

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_soak(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    scenario = load_scenario()
    designs = ensure_design(system, DEFAULT_DESIGN, REPORTER)
    thresholds = ensure_thresholds(system, designs, DEFAULT_THRESHOLDS, scenario, REPORTER)
    period = system.frame_period
    cycles = round(args.hours * 3600 / period)
    block_cycles = max(1, round(args.block_minutes * 60 / period))
    print(
        f"soak: {args.hours:g} simulated h = {cycles:,} cycles at {period * 1e3:g} ms, blocks of"
        f" {args.block_minutes:g} min (fresh nodes, seeds {args.seed}, {args.seed + 1}, ...),"
        " FCC + 3 ECUs + 3 gateways in one thread, fault-free"
        + (f", {args.jobs} blocks at once" if args.jobs > 1 else ""),
        flush=True,
    )
    total_cpu = 0.0

    def on_block(block: SoakBlock) -> None:
        nonlocal total_cpu
        total_cpu += block.cpu_seconds
        print(
            f"block {block.index} (seed {block.seed}): {block.cycles:,} cycles,"
            f" {block.processed:,} decided, {block.status_frames:,} GW_Status,"
            f" FAULT {block.faults}, bad frames {block.bad_frames},"
            f" CPU {block.cpu_seconds:.1f} s ({block.cycles / block.cpu_seconds:,.0f} cycles/s);"
            f" CPU so far {total_cpu / 60:.1f} min",
            flush=True,
        )

    summary = soak(
        system,
        designs,
        thresholds,
        scenario,
        cycles,
        block_cycles=block_cycles,
        seed=args.seed,
        on_block=on_block,
        jobs=args.jobs,
    )
    rows: list[list[object]] = [
        ["cycles", f"{summary.cycles:,}"],
        ["simulated hours", f"{summary.simulated_hours:.3f}"],
        ["gateway cycles decided", f"{sum(b.processed for b in summary.blocks):,}"],
        ["GW_Status frames", f"{sum(b.status_frames for b in summary.blocks):,}"],
        ["false FAULT (verdicts in GW_Status)", summary.faults],
        ["bad frames", summary.bad_frames],
        ["CPU time", f"{summary.cpu_seconds:,.1f} s"],
        ["cycles per CPU second", f"{summary.cycles_per_cpu_second:,.0f}"],
    ]
    print(table(["soak", f"Python {sys.version.split()[0]}"], rows))
    return 1 if summary.faults else 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "soak",
        help="hours of the fault-free gateway path, every FAULT counted",
        description="Run the FCC, the three ECUs and the three gateways in one thread (no"
        " bus) on the demo scenario's commands without faults, for --hours of simulated time"
        " in blocks of fresh nodes with fresh seeds, and count every FAULT a gateway put in a"
        " GW_Status frame (exit status 1 if any).",
    )
    add_config_argument(p)
    p.add_argument(
        "--hours", type=number_in(0.0, above=True), default=1.0, help="simulated hours (default 1)"
    )
    p.add_argument(
        "--block-minutes",
        type=number_in(0.0, above=True),
        default=10.0,
        help="simulated minutes per block of fresh nodes and seed (default 10)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first block (default 0)")
    p.add_argument(
        "--jobs",
        type=int_in(1),
        default=1,
        help="blocks run at once, each in its own process (default 1; up to the number of"
        " cores: the blocks are independent, so N jobs take about 1/N of the wall time)",
    )
    p.set_defaults(func=_do_soak)
