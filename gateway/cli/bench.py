"""``hil-fdi bench``: the gateway's cost per cycle and the frame rate it sustains.

The measuring is :func:`gateway.runtime.bench.gateway_cost`; this command prints its figures
beside the bus's physical ceiling. With ``--design`` it also designs and verifies systems of
3, 6, 12 and 24 agents (:func:`gateway.store.config.replicated_system`, measured by
:func:`gateway.runtime.bench.design_cost`) and prints how time and memory grow from one size to
the next, measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from gateway.bus.load import bus_load
from gateway.cli._options import add_config_argument, int_in
from gateway.cli._output import REPORTER, table
from gateway.runtime.bench import arbiter_cost, design_cost, gateway_cost
from gateway.store.config import (
    SWEEP_TOPOLOGIES,
    load_scenario,
    load_system,
    replicated_system,
)
from gateway.workflows import (
    DEFAULT_DESIGN,
    DEFAULT_THRESHOLDS,
    ensure_design,
    ensure_thresholds,
    hil_codec,
    hil_scenario,
)

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_bench(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system)
    scenario = load_scenario()
    designs = ensure_design(system, DEFAULT_DESIGN, REPORTER)
    thresholds = ensure_thresholds(system, designs, DEFAULT_THRESHOLDS, scenario, REPORTER)
    _, signals = hil_scenario(system, None)
    cost = gateway_cost(system, codec, designs, thresholds, signals, args.cycles)
    per_cycle = cost.per_cycle
    total = cost.total
    rows = [[k, round(v, 1), f"{v / total:.0%}"] for k, v in per_cycle.items()]
    rows.append(["total", round(total, 1), "100%"])
    print(
        f"one gateway (agent {cost.agent_id}), {cost.cycles} cycles,"
        f" {cost.frames_in_per_cycle:g} frames in and {cost.frames_out_per_cycle:.2f} out per"
        " cycle:"
    )
    print(table(["stage", "µs per cycle", "share"], rows))
    ceiling = bus_load({codec.frame_id("command"): 1.0}, 1_000_000)
    print(
        f"\nsustained: {1e6 / total:,.0f} cycles/s = {cost.sustained:,.0f} frames/s per gateway"
        f" (one core, Python {sys.version.split()[0]})"
    )
    print(
        f"bus ceiling at 1 Mbit/s: {ceiling.max_frames_per_second:,.0f} frames/s"
        f" without stuffing, {ceiling.max_frames_per_second_worst:,.0f} with worst-case"
        " stuff bits"
    )
    print(
        f"needed at {1 / system.frame_period:g} Hz: {1 / system.frame_period:,.0f} cycles/s"
        f" ({cost.frames_per_cycle / system.frame_period:,.0f} frames/s)"
    )
    arbiter = arbiter_cost(system, codec, args.cycles)
    print(
        f"arbiter (hil-fdi arbiter): {arbiter.per_cycle:.1f} µs per SYNC over {arbiter.cycles}"
        f" SYNCs with {arbiter.status_frames} status frames (every gateway every 10 cycles),"
        f" {arbiter.sent} FDI_Consensus frames sent"
    )
    if args.design:
        _design_sweep(args.agents, args.topology)
    return 0


def _design_sweep(sizes: list[int], topologies: list[str]) -> None:
    rows: list[list[object]] = []
    since_start = False
    for topology in topologies:
        previous = None
        for n in sizes:
            REPORTER.note(f"bench: designing {n} agents ({topology})")
            cost = design_cost(replicated_system(n, topology))
            since_start = since_start or cost.peak_since_start
            growth: list[float | None] = [None, None]
            if previous is not None:
                growth = [n / previous.agents, cost.seconds / previous.seconds]
            rows.append(
                [
                    topology,
                    n,
                    cost.filter_states,
                    round(cost.lmi_seconds, 2),
                    round(cost.verify_seconds, 2),
                    round(cost.seconds, 2),
                    *[None if g is None else round(g, 2) for g in growth],
                    round(cost.peak_rss_mib),
                    cost.accepted,
                ]
            )
            previous = cost
    print(
        "\ndesign (the deployed method): one LMI per agent, then every gateway's filter"
        " assembled and verified"
    )
    headers = [
        "topology",
        "agents",
        "filter states",
        "LMIs s",
        "verify s",
        "total s",
        "x agents",
        "x time",
        "peak RSS MiB",
        "accepted",
    ]
    print(table(headers, rows))
    print(
        "x agents, x time: against the row above (the same run); peak RSS: of this process"
        + (" since it started" if since_start else " during that design")
    )


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(v) for v in text.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(n < 2 for n in sizes):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated agent counts of at least 2, got {text!r}"
        )
    return sizes


def _topologies(text: str) -> list[str]:
    names = text.split(",")
    unknown = [t for t in names if t not in SWEEP_TOPOLOGIES]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"expected topologies among {', '.join(SWEEP_TOPOLOGIES)}, got {unknown}"
        )
    return names


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="cost per cycle of one gateway, frames per second",
        description="Time one gateway's decode, filter and decision, encode and"
        " recording per cycle, and compare the frame rate it sustains with the"
        " bus's physical ceiling at 1 Mbit/s.",
    )
    add_config_argument(p)
    p.add_argument("--cycles", type=int_in(1), default=20000, help="cycles to time (default 20000)")
    p.add_argument(
        "--design",
        action="store_true",
        help="also time the design and its verification for several numbers of agents",
    )
    p.add_argument(
        "--agents",
        type=_sizes,
        default=[3, 6, 12, 24],
        help="with --design: agent counts, comma-separated (default 3,6,12,24)",
    )
    p.add_argument(
        "--topology",
        type=_topologies,
        default=["complete"],
        help="with --design: complete (all-to-all), ring, or both comma-separated"
        " (default complete)",
    )
    p.set_defaults(func=_do_bench)
