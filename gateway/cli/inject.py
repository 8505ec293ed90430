"""``hil-fdi inject``: the fault injector for the rig, on any python-can bus.

Between two buses it forwards every frame from ``--interface/--channel`` to
``--to-interface/--to-channel`` and applies the bus-fault rules to what it forwards, as
can-utils' ``cangw`` does; on one bus it can only add frames. The rules and their schema are
the scenario's ``bus_faults:`` (:mod:`gateway.sim.bus_faults`); the router is
:mod:`gateway.runtime.inject`.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from typing import TYPE_CHECKING

import can

from gateway.cli._options import (
    add_bus_arguments,
    add_config_argument,
    add_dbc_argument,
    open_bus,
)
from gateway.cli._output import bus_fault_table
from gateway.errors import ConfigError
from gateway.runtime.inject import InjectRouter
from gateway.runtime.node import Shutdown
from gateway.sim.bus_faults import BusFaultRule, FaultInjector
from gateway.store.config import bus_fault_from_text, load_bus_faults, load_system
from gateway.workflows import hil_codec

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers

EPILOG = """\
rules (the same schema as a scenario's bus_faults: list; --faults FILE, --rule YAML):
  kind: drop | delay | duplicate | freeze_alive | corrupt_crc | replace | flood
  frame: a DBC name (ECU_Position_2, FCC_Command, GW_Status_1, ...) or an id (0x112)
  when (optional; the frames of that id inside the window, every n-th, with a probability):
    from_cycle, until_cycle    SYNC cycles counted by the injector (the first SYNC is 0)
    from_s, until_s            seconds since the injector started
    every: N, probability: P, seed: S (reproducible: the same seed, the same frames hit)
  per kind:
    delay         cycles: N | ms: X
    duplicate     copies: N (default 1)
    freeze_alive  alive: A (default: the first frame's own), CRC recomputed
    corrupt_crc   xor: B (default 0xFF)
    replace       signal: NAME, value: X (physical, re-encoded with a correct CRC)
    flood         rate_hz: R, payload: hex bytes (default 8 zero bytes), duration_s: D

two buses or one:
  With --to-interface/--to-channel it routes, like cangw: every frame from the first bus
  goes to the second through the rules, so it can drop and delay (--both-ways also forwards
  the second bus's frames back, unchanged). With one bus it listens and can only add
  frames: duplicates, forged copies (frozen alive, bad CRC, replaced value) sent after the
  original, floods. A node cannot take another node's frame off a bus, so drop and delay
  are refused there.

examples:
  hil-fdi inject --interface socketcan --channel can0 --to-channel can1 \\
      --rule '{kind: drop, frame: ECU_Position_2, from_s: 5, until_s: 5.1}'
  hil-fdi inject --interface socketcan --channel vcan0 --faults faults.yaml --duration 60

At the end it prints, per rule: frames matched, acted on, dropped, delayed, duplicated,
modified, flooded.
"""


def _rules(args: argparse.Namespace) -> tuple[BusFaultRule, ...]:
    rules: list[BusFaultRule] = []
    for path in args.faults or []:
        rules += load_bus_faults(path)
    for n, text in enumerate(args.rule or []):
        rules.append(bus_fault_from_text(text, f"--rule {n + 1}"))
    if not rules:
        raise ConfigError("rules: expected at least one (--faults FILE or --rule YAML), got none")
    return tuple(rules)


def _target_args(args: argparse.Namespace) -> argparse.Namespace | None:
    if args.to_interface is None and args.to_channel is None:
        return None
    return argparse.Namespace(
        interface=args.to_interface or args.interface,
        channel=args.to_channel,
        bitrate=args.to_bitrate or args.bitrate,
    )


def _do_inject(args: argparse.Namespace) -> int:
    target_args = _target_args(args)
    if args.both_ways and target_args is None:
        args.usage_error("--both-ways: expected --to-interface/--to-channel, got one bus")
    routed = target_args is not None
    rules = _rules(args)
    codec = hil_codec(load_system(args.config), args.dbc)
    injector: FaultInjector[can.Message] = FaultInjector(rules, editor=codec, removes=routed)
    source = open_bus(args, codec)
    target = None
    try:
        target = None if target_args is None else open_bus(target_args, codec)
        router = InjectRouter(
            source, target, injector, codec.frame_id("command"), back=args.both_ways
        )
        where = (
            f"routing {source.channel_info} -> {target.channel_info}"
            + (" (and back, unchanged)" if args.both_ways else "")
            if target is not None
            else f"on {source.channel_info} (one bus: frames are added, never removed)"
        )
        print(f"inject: {len(rules)} rules, {where}", file=sys.stderr, flush=True)
        with Shutdown() as stop:
            router.run(stop, duration=args.duration)
    finally:
        source.shutdown()
        if target is not None:
            target.shutdown()
    c = router.counts
    print(
        f"inject: {c.received:,} frames received, {c.sent:,} sent"
        + (f", {c.back:,} forwarded back" if args.both_ways else "")
        + f", {c.cycles:,} SYNCs"
        + (f", {c.send_errors:,} refused by the bus (not sent)" if c.send_errors else "")
    )
    print(bus_fault_table(router.rule_counts))
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "inject",
        help="fault injector: drop, delay, duplicate, corrupt, replace, flood frames on a bus",
        description=textwrap.dedent(
            """\
            The rig's fault injector, on any python-can bus: per frame (DBC name or id) and
            schedule it drops, delays, duplicates, freezes the alive counter, corrupts the
            CRC, replaces a signal's value, or floods. Between two buses it forwards the
            frames through the rules (like can-utils' cangw); on one bus it can only add
            frames. Runs until SIGINT/SIGTERM or --duration."""
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    g = p.add_argument_group("the bus it forwards to (omitted: one bus, frames only added)")
    g.add_argument(
        "--to-interface", default=None, help="python-can interface (default --interface)"
    )
    g.add_argument("--to-channel", default=None, help="channel, e.g. can1, vcan1")
    g.add_argument("--to-bitrate", type=int, default=None, help="bit rate (default --bitrate)")
    g.add_argument(
        "--both-ways",
        action="store_true",
        help="also forward the frames of the second bus to the first, unchanged",
    )
    p.add_argument(
        "--faults",
        action="append",
        default=None,
        metavar="FILE",
        help="YAML: a list of rules, or a file with a bus_faults: list (a scenario); repeatable",
    )
    p.add_argument(
        "--rule",
        action="append",
        default=None,
        metavar="YAML",
        help="one rule as a YAML mapping, e.g. '{kind: duplicate, frame: ECU_Position_1}';"
        " repeatable, applied after --faults in the order given",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after this many seconds (default: at SIGINT/SIGTERM)",
    )
    p.set_defaults(func=_do_inject, usage_error=p.error)
