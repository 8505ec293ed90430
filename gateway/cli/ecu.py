"""``hil-fdi ecu``: one simulated actuator ECU, which answers each command with its position."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

import numpy as np

from gateway.cli._options import (
    add_idle_timeout_argument,
    add_log_arguments,
    add_node_arguments,
    add_realtime_argument,
    close_log,
    open_log_and_bus,
    planned_codec,
    serve,
)
from gateway.cli._output import note_bus_faults_not_applied
from gateway.errors import ConfigError
from gateway.store.config import load_system
from gateway.workflows import hil_scenario
from sim_ecus.nodes import EcuGroup, FccNode, ecu_for

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_ecu(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    agents: list[int] = args.agent
    unknown = [a for a in agents if a not in system.models]
    if unknown or len(set(agents)) != len(agents):
        raise ConfigError(
            f"--agent: expected distinct agents of {list(system.agent_ids)}, got {agents}"
        )
    codec, plan = planned_codec(args, system)
    print(f"ecu {' '.join(map(str, agents))}: bus plan: {plan.describe()}", file=sys.stderr)
    scenario, signals = hil_scenario(system, args.scenario)
    note_bus_faults_not_applied("ecu", scenario, args.scenario)
    resume: dict[int, np.ndarray | None] = dict.fromkeys(agents)
    if args.resume:
        # The commands as the bus carries them (13-bit), exactly what the running ECU applied.
        fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
        decoded = [codec.decode(fcc.command(k)) for k in range(signals.cycles)]
        for a in agents:
            resume[a] = np.array([c.commands[a] for c in decoded])  # type: ignore[union-attr]
    ecus = [
        ecu_for(codec, system.models[a], system.frame_period, signals, resume_commands=resume[a])
        for a in agents
    ]
    node = EcuGroup(ecus) if len(ecus) > 1 else ecus[0]
    name = "ecu " + " ".join(str(a) for a in agents)
    log, bus = open_log_and_bus(args, codec)
    try:
        serve(name, bus, node, args, system.frame_period, log)
    finally:
        bus.shutdown()
        close_log(log, name)
    for a, ecu in zip(agents, ecus, strict=True):
        print(f"ecu {a}: answered up to cycle {ecu.cycle}", file=sys.stderr)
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
    p.add_argument(
        "--agent",
        type=int,
        nargs="+",
        required=True,
        help="agent id of this ECU; several (--agent 1 2 3): one process simulates them all,"
        " as a HIL simulator hosts every plant model on one target",
    )
    add_realtime_argument(p)
    p.add_argument(
        "--resume",
        action="store_true",
        help="restarted mid-run: bring the actuator to the first command's cycle by"
        " replaying the scenario's commands (the actuator kept moving meanwhile)",
    )
    add_idle_timeout_argument(p)
    p.set_defaults(func=_do_ecu)
