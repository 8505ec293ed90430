"""``hil-fdi ecu``: one simulated actuator ECU, which answers each command with its position."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

import numpy as np

from gateway.cli._options import add_log_arguments, add_node_arguments, close_log, open_log_and_bus
from gateway.errors import ConfigError
from gateway.runtime.node import Shutdown, run_node
from gateway.store.config import load_system
from gateway.workflows import hil_codec, hil_scenario
from sim_ecus.nodes import FccNode, ecu_for

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_ecu(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    if args.agent not in system.models:
        raise ConfigError(f"--agent: expected one of {list(system.agent_ids)}, got {args.agent}")
    codec = hil_codec(system)
    _, signals = hil_scenario(system, args.scenario)
    resume = None
    if args.resume:
        # The commands as the bus carries them (13-bit), exactly what the running ECU applied.
        fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
        resume = np.array(
            [
                codec.decode(fcc.command(k)).commands[args.agent]  # type: ignore[union-attr]
                for k in range(signals.cycles)
            ]
        )
    node = ecu_for(
        codec, system.models[args.agent], system.frame_period, signals, resume_commands=resume
    )
    log, bus = open_log_and_bus(args)
    try:
        with Shutdown() as stop:
            print(f"ecu {args.agent}: listening on {bus.channel_info}", file=sys.stderr, flush=True)
            run_node(
                bus,
                node,
                stop,
                idle_timeout=args.idle_timeout,
                period=system.frame_period,
                log=log,
            )
    finally:
        bus.shutdown()
        close_log(log, f"ecu {args.agent}")
    print(f"ecu {args.agent}: answered up to cycle {node.cycle}", file=sys.stderr)
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "ecu",
        help="one actuator ECU: answers each command with its position",
        description="Simulate actuator ECU --agent N: on each FCC_Command apply"
        " u + f with the scenario's d for one period (exact model), send"
        " ECU_Position_N with the same cycle counter.",
    )
    add_node_arguments(p)
    add_log_arguments(p)
    p.add_argument("--agent", type=int, required=True, help="agent id of this ECU")
    p.add_argument(
        "--resume",
        action="store_true",
        help="restarted mid-run: bring the actuator to the first command's cycle by"
        " replaying the scenario's commands (the actuator kept moving meanwhile)",
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        help="exit this many seconds after the last frame (default: run until a signal)",
    )
    p.set_defaults(func=_do_ecu)
