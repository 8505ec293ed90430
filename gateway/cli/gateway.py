"""``hil-fdi gateway``: the diagnostic gateway of an agent (fault-status frames, recording), or
of several agents in one process.

The deadline, warm-up and watchdog options follow the rig's timing model (``docs/timing.md``);
the frames it reads and sends are laid out in ``docs/frames.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.bus.codec import FrameCodec
from gateway.cli._options import (
    add_bus_arguments,
    add_bus_plan_argument,
    add_config_argument,
    add_connect_argument,
    add_dbc_argument,
    add_idle_timeout_argument,
    add_log_arguments,
    add_monitor_arguments,
    add_realtime_argument,
    close_log,
    monitor_config,
    open_log_and_bus,
    planned_codec,
    serve,
)
from gateway.cli._output import timing_lines
from gateway.errors import ConfigError
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayGroup, GatewayNode, Shutdown
from gateway.runtime.rig import make_gateway_node
from gateway.store.artifacts import (
    load_designs,
    load_thresholds,
    output_dir,
    save_timing,
    timing_path,
)
from gateway.store.config import load_system
from gateway.workflows import DEFAULT_DESIGN, DEFAULT_THRESHOLDS

# The gateway takes its frames in batches, every 0.3 frame periods (0.3 ms at 1 ms): a deadline
# is 2 periods, and a wake-up per frame costs a small host more CPU than the gateway's work.
NAP_PERIODS = 0.3

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _make_gateways(
    args: argparse.Namespace, system: SystemConfig, codec: FrameCodec
) -> list[GatewayNode]:
    designs = load_designs(args.design or DEFAULT_DESIGN, system)
    thresholds = load_thresholds(args.thresholds or DEFAULT_THRESHOLDS, system, designs)
    print(f"gateway: decision: {thresholds.decision()}", file=sys.stderr)
    agents: list[int] = args.agent
    if any(a not in designs for a in agents) or len(set(agents)) != len(agents):
        raise ConfigError(f"--agent: expected distinct agents of {sorted(designs)}, got {agents}")
    return [
        make_gateway_node(
            agent,
            designs,
            thresholds,
            codec,
            monitor=monitor_config(args, system.frame_period),
            record_dir=Path(args.record) if args.record else None,
            recording_id=args.recording_id,
            connect=args.connect,
        )
        for agent in agents
    ]


def _do_gateway(args: argparse.Namespace) -> int:
    if args.record:
        output_dir(Path(args.record), "recording directory (--record)")
    system = load_system(args.config)
    codec, plan = planned_codec(args, system)
    name = "gateway " + " ".join(str(a) for a in args.agent)
    print(f"{name}: bus plan: {plan.describe()}", file=sys.stderr)
    nodes = _make_gateways(args, system, codec)
    node = GatewayGroup(nodes) if len(nodes) > 1 else nodes[0]
    try:
        log, bus = open_log_and_bus(args, codec)
    except ConfigError:
        node.close()
        raise
    # Closed in this order also on SIGINT/SIGTERM, each even if the one before failed: the
    # recordings (flushed; an absent viewer is given a bounded wait), the bus, the log. A stop
    # signal that comes while they close (the demo stops the nodes still running 40 s after the
    # last SYNC) is noted, not obeyed: killed then, a gateway left its recording uncompacted
    # and no timing file (SIGKILL still ends it).
    with Shutdown() as closing_stop, contextlib.ExitStack() as closing:
        closing.callback(close_log, log, name)
        closing.callback(bus.shutdown)
        closing.callback(node.close)
        serve(
            name, bus, node, args, system.frame_period, log, nap=NAP_PERIODS * system.frame_period
        )
    if closing_stop.is_set():
        print(f"{name}: a stop signal came while closing; closed first", file=sys.stderr)
    for gateway in nodes:
        _summary(gateway, args.record)
    return 0


def _summary(node: GatewayNode, record: str | None) -> None:
    """What one gateway saw and decided, for its log: counts, every event, its timing."""
    name = f"gateway {node.agent}"
    h = node.monitor.health
    print(
        f"{name}: {node.reports} cycles,"
        f" states {[s.name for s in node.monitor.states]},"
        f" bad frames {node.counters.bad}, missing "
        f"{ {s: v.missing for s, v in h.items()} }, invalid"
        f" { {s: v.invalid for s, v in h.items()} }, alive-counter jumps"
        f" { {s: v.counter_jumps for s, v in h.items()} }, reordered"
        f" { {s: v.reordered for s, v in h.items()} }",
        file=sys.stderr,
    )
    # The log is where a rig engineer reads them: all that were kept (EventLog).
    for event in node.events.lines():
        print(f"{name}: {event}", file=sys.stderr)
    timing = node.timing()
    for line in timing_lines(name, timing):
        print(line, file=sys.stderr)
    if record:
        path = timing_path(Path(record), node.agent)
        save_timing(path, timing, name)
        print(f"{name}: timing figures in {path}", file=sys.stderr)


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "gateway",
        help="one diagnostic gateway: residuals and fault status",
        description="Gateway of agent --agent N (or of each of several agents, in one"
        " process): decode commands and positions,"
        " form z_i, run the filter, decide per monitored agent and send"
        " GW_Status_N (every 10 ms and on change) and GW_Residual_N.",
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    add_bus_plan_argument(p)
    add_log_arguments(p)
    p.add_argument(
        "--agent",
        type=int,
        nargs="+",
        required=True,
        help="agent id of this gateway; several (--agent 1 2 3): one process runs them all,"
        " each frame received and decoded once (each gateway still decides, records and sends"
        " its status frames as alone)",
    )
    p.add_argument("--design", type=Path, default=None, help="design artifact")
    p.add_argument("--thresholds", type=Path, default=None, help="thresholds file")
    p.add_argument("--record", default=None, help="directory for gateway_<N>.rrd")
    add_connect_argument(p)
    p.add_argument(
        "--recording-id",
        default="hil-fdi",
        help="shared by all processes of one run, so the viewer shows them together",
    )
    add_monitor_arguments(p)
    add_realtime_argument(p)
    add_idle_timeout_argument(p)
    p.set_defaults(func=_do_gateway)
