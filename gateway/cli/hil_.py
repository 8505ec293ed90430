"""The HIL subcommands of ``hil-fdi``: fcc, ecu, gateway, demo, replay, bench.

Buses are created here only: ``--interface/--channel/--bitrate`` or, when they are omitted,
python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE``/``CAN_CHANNEL``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import CommandFrame, PositionFrame
from gateway.bus.load import bus_load
from gateway.cli.progress import ProgressLine
from gateway.errors import ConfigError
from gateway.fdi.monitor import GatewayMonitor, MonitorConfig
from gateway.logs.buslog import BusLogWriter, open_log
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayNode, Shutdown, StatusObserver, run_fcc, run_node
from gateway.runtime.rig import build_and_run, bus_outcomes, make_gateway_node, scenario_signals
from gateway.store.config import load_scenario, load_system, preset_path
from sim_ecus.nodes import FccNode, ecu_for

if TYPE_CHECKING:
    from gateway.logs.audit import ReplayReport

DEMO_SCENARIO = "scenario_demo.yaml"


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("CAN bus (python-can; omitted: its config file / CAN_* variables)")
    g.add_argument("--interface", default=None, help="python-can interface, e.g. socketcan, pcan")
    g.add_argument("--channel", default=None, help="channel, e.g. vcan0, can0, PCAN_USBBUS1")
    g.add_argument("--bitrate", type=int, default=None, help="bit rate, e.g. 1000000")


def add_log_arguments(p: argparse.ArgumentParser, default: str | None = None) -> None:
    from gateway.logs.buslog import FORMATS

    g = p.add_argument_group("bus log (python-can's writers, format by suffix)")
    g.add_argument(
        "--log",
        type=Path,
        default=None,
        help="write every frame seen and sent to this file: "
        + ", ".join(f"{s} {d}" for s, d in FORMATS.items())
        + (f" (default {default})" if default else ""),
    )
    g.add_argument(
        "--log-max-bytes",
        type=int,
        default=0,
        help="rotate the log when it reaches this size (default 0: never; not for .mf4)",
    )


def open_bus(args: argparse.Namespace) -> can.BusABC:
    kwargs: dict[str, Any] = {}
    if args.interface:
        kwargs["interface"] = args.interface
    if args.channel:
        kwargs["channel"] = args.channel
    if args.bitrate:
        kwargs["bitrate"] = args.bitrate
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, NotImplementedError) as exc:
        raise ConfigError(
            f"cannot open the CAN bus {kwargs or '(python-can defaults)'}: {exc}"
        ) from exc


def hil_codec(system: SystemConfig) -> FrameCodec:
    """The frame codec of the system's agents; refuses, before any design work, a system
    whose agents the bus definition does not carry (e.g. ``six.yaml`` with the 3-agent DBC).
    """
    try:
        return FrameCodec(agents=system.agent_ids)
    except ConfigError as exc:
        raise ConfigError(
            f"the HIL rig needs a frame layout for each of the"
            f" {len(system.agent_ids)} agents of this configuration: {exc}. The offline"
            " commands (design, calibrate, simulate) do not use the bus and work for any"
            " number of agents."
        ) from exc


def _signals(system: SystemConfig, scenario_path: Path | None) -> tuple[Any, Any]:
    scenario = load_scenario(scenario_path or preset_path(DEMO_SCENARIO))
    return scenario, scenario_signals(system, scenario)


# --- fcc / ecu / gateway processes -------------------------------------------------------------


def cmd_fcc(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system)
    _, signals = _signals(system, args.scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    cycles = args.cycles or signals.cycles
    log, bus = _open_log_and_bus(args)
    progress = ProgressLine("fcc")
    try:
        with Shutdown() as stop:
            stop.wait(args.start_delay)
            done = run_fcc(bus, fcc, system.frame_period, cycles, stop, progress.update, log)
    finally:
        bus.shutdown()
        _close_log(log)  # complete also on SIGINT/SIGTERM: Shutdown only set the event
    print(f"fcc: sent {done} commands at {1 / system.frame_period:g} Hz", file=sys.stderr)
    return 0


def _open_log_and_bus(args: argparse.Namespace) -> tuple[BusLogWriter | None, can.BusABC]:
    """The node's ``--log`` (if any) and its bus; the log is closed again if the bus fails."""
    log = open_log(args.log, args.log_max_bytes)
    try:
        return log, open_bus(args)
    except ConfigError:
        if log is not None:
            log.close()
        raise


def _close_log(log: BusLogWriter | None, name: str = "") -> None:
    if log is None:
        return
    log.close()
    rotated = f", rotated into {len(log.files)} files" if log.rotated else ""
    print(f"{name or 'bus log'}: {log.frames} frames in {log.path}{rotated}", file=sys.stderr)


def cmd_ecu(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    if args.agent not in system.models:
        raise ConfigError(f"--agent: expected one of {list(system.agent_ids)}, got {args.agent}")
    codec = hil_codec(system)
    _, signals = _signals(system, args.scenario)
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
    log, bus = _open_log_and_bus(args)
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
        _close_log(log, f"ecu {args.agent}")
    print(f"ecu {args.agent}: answered up to cycle {node.cycle}", file=sys.stderr)
    return 0


def make_gateway(args: argparse.Namespace, system: SystemConfig, codec: FrameCodec) -> GatewayNode:
    from gateway.cli.main_ import DEFAULT_DESIGN, DEFAULT_THRESHOLDS  # (import cycle)
    from gateway.store.artifacts import load_designs, load_thresholds

    designs = load_designs(args.design or DEFAULT_DESIGN, system)
    thresholds = load_thresholds(args.thresholds or DEFAULT_THRESHOLDS, system, designs)
    if args.agent not in designs:
        raise ConfigError(f"--agent: expected one of {sorted(designs)}, got {args.agent}")
    return make_gateway_node(
        args.agent,
        designs,
        thresholds,
        codec,
        monitor=MonitorConfig(args.deadline_cycles, args.warmup_cycles),
        record_dir=Path(args.record) if args.record else None,
        recording_id=args.recording_id,
        connect=args.connect,
    )


def cmd_gateway(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system)
    node = make_gateway(args, system, codec)
    try:
        log, bus = _open_log_and_bus(args)
    except ConfigError:
        node.close()
        raise
    try:
        with Shutdown() as stop:
            print(
                f"gateway {args.agent}: listening on {bus.channel_info}",
                file=sys.stderr,
                flush=True,
            )
            run_node(
                bus,
                node,
                stop,
                idle_timeout=args.idle_timeout,
                period=system.frame_period,
                log=log,
            )
    finally:
        node.close()  # flushes the recording and the log, also on SIGINT/SIGTERM
        bus.shutdown()
        _close_log(log, f"gateway {args.agent}")
    h = node.monitor.health
    print(
        f"gateway {args.agent}: {node.reports} cycles,"
        f" states {[s.name for s in node.monitor.states]},"
        f" bad frames {node.counters.bad}, missing "
        f"{ {s: v.missing for s, v in h.items()} }",
        file=sys.stderr,
    )
    for event in node.events[-20:]:
        print(f"gateway {args.agent}: {event}", file=sys.stderr)
    return 0


# --- demo --------------------------------------------------------------------------------------


def _diagnosis(
    system: SystemConfig, scenario: Any, observer: StatusObserver, signals: Any, cycles: int
) -> tuple[str, str, int]:
    """The detection table read off the status frames, its verdict line and exit code."""
    from gateway.cli.main_ import OUTCOME_HEADERS, outcome_rows, table

    rows = bus_outcomes(observer, signals, cycles, system, scenario)
    missed = [r for r in rows if r.onset is not None and not r.isolated]
    false_alarms = sum(r.false_alarms for r in rows)
    if missed or false_alarms:
        verdict = (
            f"DIAGNOSIS FAILED: {len(missed)} faults missed or not isolated,"
            f" {false_alarms} false alarms"
        )
        return table(OUTCOME_HEADERS, outcome_rows(rows)), verdict, 1
    verdict = "every fault detected and isolated by every gateway that monitors it; no false alarm"
    return table(OUTCOME_HEADERS, outcome_rows(rows)), verdict, 0


def _print_summary(
    system: SystemConfig,
    scenario: Any,
    observer: StatusObserver,
    signals: Any,
    cycles: int,
    gateways: dict[int, GatewayNode],
    recordings: Sequence[Path],
    out_dir: Path,
    elapsed: float,
    log: BusLogWriter | None = None,
) -> int:
    outcome_table, verdict, code = _diagnosis(system, scenario, observer, signals, cycles)
    print(
        f"\nHIL run '{scenario.name}': {cycles} cycles of {system.frame_period * 1e3:g} ms"
        f" in {elapsed:.1f} s; verdicts decoded from the GW_Status frames on the bus:"
    )
    print(outcome_table)
    codec = FrameCodec(agents=system.agent_ids)
    load = bus_load({fid: 1.0 / period for fid, period in codec.cycle_times().items()}, 1_000_000)
    print(
        f"\nbus load at 1 Mbit/s with the DBC cycle times: {load.frames_per_second:,.0f}"
        f" frames/s, {load.load:.1%} without stuff bits, {load.load_worst:.1%} worst case"
        f" (ceiling {load.max_frames_per_second:,.0f}-{load.max_frames_per_second_worst:,.0f}"
        " frames/s; on-change status frames come on top)"
    )
    for i, g in gateways.items():
        print(
            f"gateway {i}: {g.reports} cycles, bad frames {g.counters.bad or 0},"
            f" events: {'; '.join(g.events) or 'none'}"
        )
    if recordings:
        print(
            f"\nrecordings: {' '.join(str(p) for p in recordings)}"
            f"\nopen them together: rerun {out_dir}/*.rrd"
        )
    if log is not None:
        files = " ".join(str(f) for f in log.files)
        print(f"bus log: {log.frames} frames in {files}\nreplay it: hil-fdi replay {log.path}")
    print(verdict)
    return code


def cmd_demo(args: argparse.Namespace) -> int:
    from gateway.cli.main_ import (
        DEFAULT_DESIGN,
        DEFAULT_THRESHOLDS,
        ensure_design,
        ensure_thresholds,
    )

    system = load_system(args.config)
    hil_codec(system)
    scenario_path = args.scenario or preset_path(DEMO_SCENARIO)
    scenario = load_scenario(scenario_path)
    designs = ensure_design(system, args.design or DEFAULT_DESIGN)
    thresholds = ensure_thresholds(
        system, designs, args.thresholds or DEFAULT_THRESHOLDS, load_scenario()
    )
    out_dir = args.out_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-demo")
    out_dir.mkdir(parents=True, exist_ok=True)
    recording_id = f"hil-fdi-{uuid.uuid4()}"
    log = None if args.no_log else open_log(args.log or out_dir / "bus.log", args.log_max_bytes)
    started = time.perf_counter()
    try:
        if args.interface is None and args.channel is None:
            progress = ProgressLine(f"demo on the embedded virtual bus ({scenario.duration:g} s)")
            run = build_and_run(
                system,
                designs,
                thresholds,
                scenario,
                record_dir=out_dir,
                recording_id=recording_id,
                progress=progress.update,
                log=log,
            )
            if log is not None:
                log.close()  # complete before the summary points at it
            return _print_summary(
                system,
                scenario,
                run.observer,
                run.signals,
                run.cycles,
                run.gateways,
                run.recordings,
                out_dir,
                time.perf_counter() - started,
                log,
            )
        return _demo_processes(args, system, scenario, scenario_path, out_dir, recording_id, log)
    finally:
        if log is not None:
            log.close()


def _demo_processes(
    args: argparse.Namespace,
    system: SystemConfig,
    scenario: Any,
    scenario_path: Path,
    out_dir: Path,
    recording_id: str,
    log: BusLogWriter | None = None,
) -> int:
    """One OS process per node on a real bus; this process watches the status frames and logs
    every frame it sees (``log``)."""
    from gateway.cli.main_ import DEFAULT_DESIGN, DEFAULT_THRESHOLDS

    exe = [sys.executable, "-m", "gateway"]
    bus_args: list[str] = []
    for flag, value in (
        ("--interface", args.interface),
        ("--channel", args.channel),
        ("--bitrate", str(args.bitrate) if args.bitrate else None),
    ):
        if value:
            bus_args += [flag, value]
    common = [*bus_args, "--scenario", str(scenario_path)]
    if args.config:
        common += ["--config", str(args.config)]
    design = str(args.design or DEFAULT_DESIGN)
    thresholds = str(args.thresholds or DEFAULT_THRESHOLDS)
    procs: list[subprocess.Popen[bytes]] = []
    logs = out_dir / "logs"
    logs.mkdir(exist_ok=True)

    def spawn(name: str, argv: list[str]) -> None:
        log = (logs / f"{name}.log").open("wb")
        procs.append(subprocess.Popen([*exe, *argv], stdout=log, stderr=subprocess.STDOUT))

    codec = FrameCodec(agents=system.agent_ids)
    observer = StatusObserver(codec)
    bus = open_bus(args)
    try:
        for i in system.agent_ids:
            spawn(
                f"gateway_{i}",
                [
                    "gateway",
                    "--agent",
                    str(i),
                    *bus_args,
                    "--design",
                    design,
                    "--thresholds",
                    thresholds,
                    "--record",
                    str(out_dir),
                    "--recording-id",
                    recording_id,
                    "--idle-timeout",
                    "3",
                    *(["--config", str(args.config)] if args.config else []),
                ],
            )
        for j in system.agent_ids:
            spawn(f"ecu_{j}", ["ecu", "--agent", str(j), *common, "--idle-timeout", "3"])
        time.sleep(args.start_delay)
        spawn("fcc", ["fcc", *common])
        started = time.perf_counter()
        fcc_proc = procs[-1]

        def watch() -> None:
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                observer.on_message(msg)
                if log is not None:
                    log(msg)

        while fcc_proc.poll() is None:
            watch()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(p.poll() is None for p in procs):
            watch()
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        bus.shutdown()
        if log is not None:
            log.close()
    failed = [(p.args, p.returncode) for p in procs if p.returncode not in (0, -15)]
    if failed:
        print(f"node processes failed: {failed}; logs in {logs}", file=sys.stderr)
    _, signals = _signals(system, scenario_path)
    code = _print_summary(
        system,
        scenario,
        observer,
        signals,
        signals.cycles,
        {},
        sorted(out_dir.glob("gateway_*.rrd")),
        out_dir,
        time.perf_counter() - started,
        log,
    )
    return code or (1 if failed else 0)


# --- replay ------------------------------------------------------------------------------------


def cmd_replay(args: argparse.Namespace) -> int:
    from gateway.cli.main_ import DEFAULT_DESIGN, DEFAULT_THRESHOLDS, table
    from gateway.logs.buslog import audit_for, read_log
    from gateway.logs.replay import Pacer, gateway_inputs, play_to_bus, replay
    from gateway.runtime.rig import state_transitions
    from gateway.store.artifacts import load_designs, load_thresholds

    system = load_system(args.config)
    codec = hil_codec(system)
    source: Path = args.log_file
    audit = audit_for(source, codec.frame_ids)
    frames = read_log(source, audit)
    if args.to_bus:
        bus = open_bus(args)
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
    recording_id = args.recording_id or f"hil-fdi-replay-{source.stem}"
    monitor = MonitorConfig(args.deadline_cycles, args.warmup_cycles)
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
            f" foreign frames {g.counters.foreign}, events: {len(g.events)}"
            + (f" (first: {g.events[0]})" if g.events else "")
        )
    if args.record:
        print(f"recordings: rerun {args.record}/*.rrd")
    if args.scenario is None:
        return 0
    scenario = load_scenario(args.scenario)
    signals = scenario_signals(system, scenario)
    cycles = min(result.cycles, signals.cycles)
    outcome_table, verdict, code = _diagnosis(system, scenario, result.observer, signals, cycles)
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


# --- bench -------------------------------------------------------------------------------------


def cmd_bench(args: argparse.Namespace) -> int:
    import tempfile

    from gateway.cli.main_ import (
        DEFAULT_DESIGN,
        DEFAULT_THRESHOLDS,
        ensure_design,
        ensure_thresholds,
        table,
    )
    from gateway.store.recording import GatewayRecorder

    system = load_system(args.config)
    codec = hil_codec(system)
    scenario = load_scenario()
    designs = ensure_design(system, DEFAULT_DESIGN)
    thresholds = ensure_thresholds(system, designs, DEFAULT_THRESHOLDS, scenario)
    _, signals = _signals(system, None)
    cycles = min(args.cycles, signals.cycles)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [
        ecu_for(codec, system.models[j], system.frame_period, signals) for j in system.agent_ids
    ]
    # Pre-generate the frames one gateway receives, so only the gateway is timed.
    frames: list[list[can.Message]] = []
    for k in range(cycles):
        cmd = fcc.command(k)
        frames.append([cmd, *[m for e in ecus for m in e.on_message(cmd)]])
    i = system.agent_ids[0]
    th = thresholds.gateways[i]
    with tempfile.TemporaryDirectory() as tmp:
        recorder = GatewayRecorder(
            i, designs[i].members, th.upper, th.lower, "bench", path=Path(tmp) / "bench.rrd"
        )
        monitor = GatewayMonitor(designs[i], th, thresholds.persistence, counters=codec.counters)
        node = GatewayNode(codec, monitor, recorder=recorder)
        cost = {"decode": 0.0, "align+filter+decide": 0.0, "encode": 0.0, "record": 0.0}
        clock = time.perf_counter
        sent = 0
        for batch in frames:
            for msg in batch:
                t0 = clock()
                frame = codec.decode(msg)
                t1 = clock()
                if isinstance(frame, CommandFrame):
                    reports = monitor.on_command(frame.cycle, frame.alive, frame.commands, 0.0)
                elif isinstance(frame, PositionFrame):
                    reports = monitor.on_position(
                        frame.agent, frame.cycle, frame.alive, frame.position, 0.0
                    )
                else:
                    reports = []
                t2 = clock()
                node.recorder = None
                out = node._emit(reports)  # the encode step alone
                t3 = clock()
                for r in reports:
                    recorder.add(r, monitor, node.counters)
                t4 = clock()
                sent += len(out)
                cost["decode"] += t1 - t0
                cost["align+filter+decide"] += t2 - t1
                cost["encode"] += t3 - t2
                cost["record"] += t4 - t3
        t0 = clock()
        recorder.close()
        cost["record"] += clock() - t0
    per_cycle = {k: v / cycles * 1e6 for k, v in cost.items()}
    total = sum(per_cycle.values())
    frames_in = sum(len(b) for b in frames) / cycles
    frames_per_cycle = frames_in + sent / cycles
    sustained = frames_per_cycle / (total * 1e-6)
    rows = [[k, round(v, 1), f"{v / total:.0%}"] for k, v in per_cycle.items()]
    rows.append(["total", round(total, 1), "100%"])
    print(
        f"one gateway (agent {i}), {cycles} cycles, {frames_in:g} frames in and"
        f" {sent / cycles:.2f} out per cycle:"
    )
    print(table(["stage", "µs per cycle", "share"], rows))
    ceiling = bus_load({codec.frame_id("command"): 1.0}, 1_000_000)
    print(
        f"\nsustained: {1e6 / total:,.0f} cycles/s = {sustained:,.0f} frames/s per gateway"
        f" (one core, Python {sys.version.split()[0]})"
    )
    print(
        f"bus ceiling at 1 Mbit/s: {ceiling.max_frames_per_second:,.0f} frames/s"
        f" without stuffing, {ceiling.max_frames_per_second_worst:,.0f} with worst-case"
        " stuff bits"
    )
    print(
        f"needed at {1 / system.frame_period:g} Hz: {1 / system.frame_period:,.0f} cycles/s"
        f" ({frames_per_cycle / system.frame_period:,.0f} frames/s)"
    )
    return 0


def add_parsers(sub: Any, common: Any) -> None:
    def node_args(p: argparse.ArgumentParser) -> None:
        common(p)
        add_bus_arguments(p)
        p.add_argument(
            "--scenario",
            type=Path,
            default=None,
            help=f"scenario YAML (default: gateway/presets/{DEMO_SCENARIO})",
        )

    p = sub.add_parser(
        "fcc",
        help="flight-control computer: sends the commands (SYNC)",
        description="Send FCC_Command every frame period with the scenario's"
        " commands; its cycle counter clocks the loop.",
    )
    node_args(p)
    add_log_arguments(p)
    p.add_argument("--cycles", type=int, default=None, help="cycles to send (default: scenario)")
    p.add_argument(
        "--start-delay",
        type=float,
        default=0.0,
        help="seconds to wait before the first SYNC (default 0)",
    )
    p.set_defaults(func=cmd_fcc)

    p = sub.add_parser(
        "ecu",
        help="one actuator ECU: answers each command with its position",
        description="Simulate actuator ECU --agent N: on each FCC_Command apply"
        " u + f with the scenario's d for one period (exact model), send"
        " ECU_Position_N with the same cycle counter.",
    )
    node_args(p)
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
    p.set_defaults(func=cmd_ecu)

    p = sub.add_parser(
        "gateway",
        help="one diagnostic gateway: residuals and fault status",
        description="Gateway of agent --agent N: decode commands and positions,"
        " form z_i, run the filter, decide per monitored agent and send"
        " GW_Status_N (every 10 ms and on change) and GW_Residual_N.",
    )
    common(p)
    add_bus_arguments(p)
    add_log_arguments(p)
    p.add_argument("--agent", type=int, required=True, help="agent id of this gateway")
    p.add_argument("--design", type=Path, default=None, help="design artifact")
    p.add_argument("--thresholds", type=Path, default=None, help="thresholds file")
    p.add_argument("--record", default=None, help="directory for gateway_<N>.rrd")
    p.add_argument(
        "--connect",
        default=None,
        help="also stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    p.add_argument(
        "--recording-id",
        default="hil-fdi",
        help="shared by all processes of one run, so the viewer shows them together",
    )
    p.add_argument(
        "--deadline-cycles",
        type=int,
        default=2,
        help="a position frame must arrive before the SYNC this many cycles later",
    )
    p.add_argument(
        "--warmup-cycles",
        type=int,
        default=200,
        help="cycles of NOT_READY after start and after a source comes back",
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        help="exit this many seconds after the last frame (default: run until a signal)",
    )
    p.set_defaults(func=cmd_gateway)

    p = sub.add_parser(
        "demo",
        help="the whole rig: FCC, 3 ECUs, 3 gateways, summary table",
        description="Run the paper scenario (cut at 44 s) through the FCC, the"
        " ECUs and the gateways. Default: all nodes in this process on"
        " python-can's embedded virtual bus. With --interface/--channel: one"
        " process per node on that bus (e.g. socketcan vcan0).",
    )
    common(p)
    add_bus_arguments(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help=f"scenario YAML (default gateway/presets/{DEMO_SCENARIO})",
    )
    p.add_argument("--design", type=Path, default=None, help="design artifact (made if missing)")
    p.add_argument("--thresholds", type=Path, default=None, help="thresholds (made if missing)")
    p.add_argument(
        "--out-dir", type=Path, default=None, help="recordings and logs (default runs/<time>-demo)"
    )
    add_log_arguments(p, default="<out-dir>/bus.log")
    p.add_argument("--no-log", action="store_true", help="do not log the bus")
    p.add_argument(
        "--start-delay",
        type=float,
        default=2.0,
        help="multi-process: seconds for the nodes to start before the SYNC",
    )
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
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
    common(p)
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
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario the log was recorded with: adds the detection table (fault onsets)",
    )
    p.add_argument("--deadline-cycles", type=int, default=2, help="as for the gateway (default 2)")
    p.add_argument(
        "--warmup-cycles", type=int, default=200, help="as for the gateway (default 200)"
    )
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
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser(
        "bench",
        help="cost per cycle of one gateway, frames per second",
        description="Time one gateway's decode, filter and decision, encode and"
        " recording per cycle, and compare the frame rate it sustains with the"
        " bus's physical ceiling at 1 Mbit/s.",
    )
    common(p)
    p.add_argument("--cycles", type=int, default=20000, help="cycles to time (default 20000)")
    p.set_defaults(func=cmd_bench)
