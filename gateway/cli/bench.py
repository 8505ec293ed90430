"""``hil-fdi bench``: the gateway's cost per cycle and the frame rate it sustains.

The measuring is :func:`gateway.runtime.bench.gateway_cost`; this command prints its figures
beside the bus's physical ceiling.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from gateway.bus.load import bus_load
from gateway.cli._options import add_config_argument, int_in
from gateway.cli._output import REPORTER, table
from gateway.runtime.bench import gateway_cost
from gateway.store.config import load_scenario, load_system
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
    return 0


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
    p.set_defaults(func=_do_bench)
