"""``hil-fdi fcc``: the simulated flight-control computer, which sends the commands.

Its command frame is the loop's SYNC: its cycle counter clocks every other node (the rig's
timing model is described in ``docs/timing.md``).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from gateway.cli._options import (
    add_log_arguments,
    add_node_arguments,
    add_realtime_argument,
    close_log,
    cpu_line,
    int_in,
    number_in,
    open_log_and_bus,
    planned_codec,
)
from gateway.cli._output import ProgressLine, note_bus_faults_not_applied
from gateway.runtime.node import FccSchedule, Shutdown, run_fcc
from gateway.runtime.realtime import no_gc_pauses, set_realtime
from gateway.store.config import load_system
from gateway.workflows import hil_scenario
from sim_ecus.nodes import FccNode

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_fcc(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec, plan = planned_codec(args, system)
    print(f"fcc: bus plan: {plan.describe()}", file=sys.stderr)
    scenario, signals = hil_scenario(system, args.scenario)
    note_bus_faults_not_applied("fcc", scenario, args.scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    cycles = args.cycles or signals.cycles
    log, bus = open_log_and_bus(args, codec)
    progress = ProgressLine("fcc")
    schedule = FccSchedule()
    try:
        with Shutdown() as stop:
            print(f"fcc: {set_realtime(args.rt_priority)}", file=sys.stderr, flush=True)
            stop.wait(args.start_delay)
            wall, cpu = time.monotonic(), time.process_time()
            with no_gc_pauses():
                done = run_fcc(
                    bus,
                    fcc,
                    system.frame_period,
                    cycles,
                    stop,
                    progress.update,
                    log,
                    schedule=schedule,
                )
            cpu, wall = time.process_time() - cpu, time.monotonic() - wall
    finally:
        bus.shutdown()
        close_log(log)  # complete also on SIGINT/SIGTERM: Shutdown only set the event
    print(
        f"fcc: sent {done} commands at {1 / system.frame_period:g} Hz;"
        f" {schedule.summary(system.frame_period)}",
        file=sys.stderr,
    )
    print(cpu_line("fcc", cpu, wall), file=sys.stderr)
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "fcc",
        help="flight-control computer: sends the commands (SYNC)",
        description="Send FCC_Command every frame period with the scenario's"
        " commands; its cycle counter clocks the loop.",
    )
    add_node_arguments(p)
    add_log_arguments(p)
    p.add_argument(
        "--cycles", type=int_in(1), default=None, help="cycles to send (default: scenario)"
    )
    p.add_argument(
        "--start-delay",
        type=number_in(0.0, unit="s"),
        default=0.0,
        help="seconds to wait before the first SYNC (default 0)",
    )
    add_realtime_argument(p)
    p.set_defaults(func=_do_fcc)
