"""``hil-fdi replay``: diagnose a recorded bus log offline, or play it onto a bus."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.cli._options import (
    add_bus_arguments,
    add_config_argument,
    add_connect_argument,
    add_dbc_argument,
    add_monitor_arguments,
    monitor_config,
    open_bus,
)
from gateway.cli._output import bus_diagnosis, table
from gateway.errors import ConfigError
from gateway.logs.buslog import audit_for, open_log, read_log, require_frames
from gateway.logs.replay import Pacer, gateway_inputs, play_to_bus, replay
from gateway.runtime.node import Shutdown
from gateway.runtime.rig import make_gateway_node, scenario_signals, state_transitions
from gateway.store.artifacts import load_designs, load_thresholds, output_dir
from gateway.store.config import load_scenario, load_system
from gateway.workflows import DEFAULT_DESIGN, DEFAULT_THRESHOLDS, hil_codec

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers
    from gateway.logs.audit import ReplayReport


def _do_replay(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system, args.dbc)
    source: Path = args.log_file
    audit = audit_for(source, codec.frame_ids)
    scenario = None if args.scenario is None else load_scenario(args.scenario)
    frames = require_frames(read_log(source, audit), audit)
    if args.to_bus:
        bus = open_bus(args, codec)
        started = time.perf_counter()
        try:
            with Shutdown() as stop:
                sent, refused = play_to_bus(
                    frames,
                    bus,
                    ids=None if args.all_frames else gateway_inputs(codec),
                    pacer=Pacer(stop),
                    stop=stop,
                )
        finally:
            bus.shutdown()
        _print_log_report(audit.report())
        which = "every frame" if args.all_frames else "the FCC and ECU frames"
        print(
            f"played {which} of {source} onto {args.interface or 'the default bus'}"
            f" {args.channel or ''}: {sent} frames sent, {refused} refused by the bus,"
            f" in {time.perf_counter() - started:.1f} s"
        )
        return 0

    designs = load_designs(args.design or DEFAULT_DESIGN, system)
    thresholds = load_thresholds(args.thresholds or DEFAULT_THRESHOLDS, system, designs)
    agents = args.agent or sorted(designs)
    unknown = [a for a in agents if a not in designs]
    if unknown:
        raise ConfigError(f"--agent: expected agents of {sorted(designs)}, got {unknown}")
    out = args.out or source.with_name(f"{source.stem}.replay{source.suffix}")
    if out.resolve() == source.resolve():
        raise ConfigError(f"--out: expected a file other than the log replayed, got {out}")
    if args.record:
        output_dir(args.record, "recording directory (--record)")
    recording_id = args.recording_id or f"hil-fdi-replay-{source.stem}"
    if args.record and scenario is not None:
        from gateway.store.recording import record_scenario  # noqa: PLC0415 (rerun)

        record_scenario(  # the fault onsets, as events beside the gateways' recordings
            args.record / "scenario.rrd",
            recording_id,
            {i: d.members for i, d in designs.items()},
            scenario.faults,
            system.frame_period,
            sequential=thresholds.sequential,
        )
    monitor = monitor_config(args, system.frame_period)
    log = open_log(out)
    gateways = {}
    try:
        for i in agents:
            gateways[i] = make_gateway_node(
                i,
                designs,
                thresholds,
                codec,
                monitor=monitor,
                record_dir=args.record,
                recording_id=recording_id,
                connect=args.connect,
            )
        with Shutdown() as stop:
            result = replay(
                frames,
                gateways,
                codec,
                period=system.frame_period,
                out=log,
                pacer=Pacer(stop) if args.realtime else None,
                stop=stop,
            )
    finally:
        for g in gateways.values():
            g.close()
        if log is not None:
            log.close()
    report = audit.report()
    _print_log_report(report)
    if result.cycles == 0:
        raise ConfigError(
            f"{source}: expected this rig's frames (FCC_Command, the SYNC, starts each cycle),"
            f" got {result.frames} frames and no cycle to diagnose"
        )
    rate = result.cycles / result.elapsed if result.elapsed > 0 else float("inf")
    print(
        f"replayed {result.frames} frames ({result.cycles} cycles of"
        f" {system.frame_period * 1e3:g} ms) through gateways {agents} in"
        f" {result.elapsed:.2f} s ({rate:,.0f} cycles/s); {result.outputs} frames sent,"
        f" written to {out}"
    )
    rows = []
    for i, g in gateways.items():
        for j in g.monitor.members:
            changes = state_transitions(result.observer, i, j)
            rows.append(
                [i, j, ", ".join(f"{s.name} at {c}" for c, s in changes) or "no status frame"]
            )
    print("\nverdicts of the replayed status frames (state from cycle):")
    print(table(["gateway", "about agent", "states"], rows))
    for i, g in gateways.items():
        print(
            f"gateway {i}: {g.reports} cycles, bad frames {g.counters.bad or 0},"
            f" foreign frames {g.counters.foreign}, events: {g.events.total}"
            + (f" (first: {g.events.head[0]})" if g.events.head else "")
        )
    if args.record:
        print(f"recordings: rerun {args.record}/*.rrd")
    if scenario is None:
        return 0
    signals = scenario_signals(system, scenario)
    cycles = min(result.cycles, signals.cycles)
    outcome_table, verdict, code = bus_diagnosis(system, result.observer, signals, cycles)
    print(f"\nagainst scenario '{scenario.name}' (its fault onsets; the log does not know them):")
    print(outcome_table)
    print(verdict)
    return code


def _print_log_report(report: ReplayReport) -> None:
    if report.clean:
        print(f"{report.source}: {report.frames} frames, no problem found")
        return
    print(f"{report.source}: {report.frames} frames read; replay carried on past:")
    for line in report.lines():
        print(f"  {line}")


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "replay",
        help="diagnose a recorded bus log offline, or play it onto a bus",
        description="Run the gateways over a recorded bus log (candump .log, .asc, .blf,"
        " .mf4) in file order, as fast as possible (or --realtime), and write their"
        " status and residual frames (--out), Rerun recordings (--record) and a summary;"
        " the verdicts are those the same gateways gave live on that traffic. With"
        " --to-bus, send the log's frames onto a bus at their recorded timing instead"
        " (like canplayer), to drive a gateway under test. Bad lines, foreign ids and"
        " timestamps that go backwards or repeat are counted and reported.",
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    p.add_argument("log_file", type=Path, metavar="LOG", help="the recorded bus log")
    p.add_argument(
        "--agent",
        type=int,
        action="append",
        default=None,
        help="gateway to replay (repeat for several; default: all)",
    )
    p.add_argument("--design", type=Path, default=None, help="design artifact")
    p.add_argument("--thresholds", type=Path, default=None, help="thresholds file")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="log of the replayed gateways' frames (default <LOG stem>.replay<suffix> beside LOG)",
    )
    p.add_argument("--record", type=Path, default=None, help="directory for gateway_<N>.rrd")
    p.add_argument(
        "--recording-id", default=None, help="Rerun recording id (default hil-fdi-replay-<LOG>)"
    )
    add_connect_argument(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario the log was recorded with: adds the detection table (fault onsets)",
    )
    add_monitor_arguments(p, replay=True)
    p.add_argument(
        "--realtime", action="store_true", help="keep the recorded spacing of the frames"
    )
    p.add_argument(
        "--to-bus",
        action="store_true",
        help="send the log onto the bus (--interface/--channel) at recorded timing",
    )
    p.add_argument(
        "--all-frames",
        action="store_true",
        help="with --to-bus: every frame, not only the FCC and ECU frames",
    )
    p.set_defaults(func=_do_replay)
