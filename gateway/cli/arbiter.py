"""``hil-fdi arbiter``: the k-of-n consensus of the gateways' verdicts, on any python-can bus."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import TYPE_CHECKING

from gateway.cli._options import (
    add_bus_arguments,
    add_config_argument,
    add_dbc_argument,
    add_idle_timeout_argument,
    add_log_arguments,
    close_log,
    int_in,
    open_log_and_bus,
    serve,
)
from gateway.fdi.consensus import Consensus, ConsensusConfig
from gateway.runtime.arbiter import ArbiterNode
from gateway.store.config import load_system
from gateway.workflows import hil_codec

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_arbiter(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system, args.dbc)
    monitored = {i: system.topology.monitored(i) for i in system.agent_ids}
    config = ConsensusConfig(quorum=args.quorum, silence_cycles=args.silence_cycles)
    node = ArbiterNode(codec, Consensus.of_topology(monitored, codec.counters.cycle, config))
    quorum = ", ".join(
        f"agent {j}: {k} of {len(node.consensus.watchers[j])}"
        for j, k in node.consensus.quorum.items()
    )
    print(f"arbiter: quorum {quorum}; silent after {args.silence_cycles} cycles", file=sys.stderr)
    log, bus = open_log_and_bus(args, codec)
    with contextlib.ExitStack() as closing:
        closing.callback(close_log, log, "arbiter")
        closing.callback(bus.shutdown)
        serve("arbiter", bus, node, args, system.frame_period, log)
    report = node.report
    states = "none sent" if report is None else {j: s.name for j, s in report.states.items()}
    print(
        f"arbiter: {node.sent} FDI_Consensus frames, bad frames {node.bad}, last {states}",
        file=sys.stderr,
    )
    for event in node.events.lines():
        print(f"arbiter: {event}", file=sys.stderr)
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "arbiter",
        help="k-of-n consensus of the gateways' verdicts (FDI_Consensus frames)",
        description="Listen to the SYNC and every gateway's GW_Status; on each SYNC combine"
        " the latest verdicts of the gateways that watch each agent: FAULT (or OK) when at"
        " least k of them, not silent, say so, NOT_READY when neither reaches k. Send"
        " FDI_Consensus every 10 cycles and at the next SYNC after a change, with the gateways"
        " that contradict a consolidated verdict (Disagreeing) and those that sent no status"
        " for --silence-cycles (Silent). It acts on nothing else.",
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    add_log_arguments(p)
    p.add_argument(
        "--quorum",
        type=int_in(1),
        default=None,
        metavar="K",
        help="votes needed for a verdict (default: a majority of the gateways that watch the"
        " agent, 2 of 3 for the paper)",
    )
    p.add_argument(
        "--silence-cycles",
        type=int_in(1),
        default=50,
        metavar="N",
        help="a gateway with no status frame for more than N cycles is silent and does not"
        " vote (default 50; gateways send at least every 10)",
    )
    add_idle_timeout_argument(p)
    p.set_defaults(func=_do_arbiter, rt_priority=None)
