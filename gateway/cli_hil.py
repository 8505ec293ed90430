"""The HIL subcommands of ``hil-fdi``: fcc, ecu, gateway, demo, bench.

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
from typing import Any

import can
import numpy as np

from gateway.bus.codec import CommandFrame, FrameCodec, PositionFrame, bus_load
from gateway.config import load_scenario, load_system, preset_path
from gateway.errors import ConfigError
from gateway.hil import build_and_run, bus_outcomes, scenario_signals
from gateway.monitor import GatewayMonitor, MonitorConfig
from gateway.progress import ProgressLine
from gateway.runtime import GatewayNode, Shutdown, StatusObserver, run_fcc, run_node
from gateway.system import SystemConfig
from sim_ecus.nodes import EcuNode, FccNode

DEMO_SCENARIO = "scenario_demo.yaml"


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("CAN bus (python-can; omitted: its config file / CAN_* variables)")
    g.add_argument("--interface", default=None, help="python-can interface, e.g. socketcan, pcan")
    g.add_argument("--channel", default=None, help="channel, e.g. vcan0, can0, PCAN_USBBUS1")
    g.add_argument("--bitrate", type=int, default=None, help="bit rate, e.g. 1000000")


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


def _signals(system: SystemConfig, scenario_path: Path | None) -> tuple[Any, Any]:
    scenario = load_scenario(scenario_path or preset_path(DEMO_SCENARIO))
    return scenario, scenario_signals(system, scenario)


# --- fcc / ecu / gateway processes -------------------------------------------------------------


def cmd_fcc(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    _, signals = _signals(system, args.scenario)
    codec = FrameCodec(agents=system.agent_ids)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    cycles = args.cycles or signals.cycles
    bus = open_bus(args)
    progress = ProgressLine("fcc")
    try:
        with Shutdown() as stop:
            time.sleep(args.start_delay)
            done = run_fcc(bus, fcc, system.frame_period, cycles, stop, progress.update)
    finally:
        bus.shutdown()
    print(f"fcc: sent {done} commands at {1 / system.frame_period:g} Hz", file=sys.stderr)
    return 0


def cmd_ecu(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    if args.agent not in system.models:
        raise ConfigError(f"--agent: expected one of {list(system.agent_ids)}, got {args.agent}")
    _, signals = _signals(system, args.scenario)
    codec = FrameCodec(agents=system.agent_ids)
    c = signals.column(args.agent)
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
    node = EcuNode(
        codec,
        system.models[args.agent],
        system.frame_period,
        signals.d[:, 0, c],
        signals.f[:, 0, c],
        resume_commands=resume,
        jam=signals.jam[:, 0, c],
        sensor=signals.sensor[:, 0, c],
    )
    bus = open_bus(args)
    try:
        with Shutdown() as stop:
            print(f"ecu {args.agent}: listening on {bus.channel_info}", file=sys.stderr, flush=True)
            run_node(bus, node, stop, idle_timeout=args.idle_timeout)
    finally:
        bus.shutdown()
    print(f"ecu {args.agent}: answered up to cycle {node.cycle}", file=sys.stderr)
    return 0


def make_gateway(args: argparse.Namespace, system: SystemConfig, codec: FrameCodec) -> GatewayNode:
    from gateway.artifacts import load_designs, load_thresholds
    from gateway.cli import DEFAULT_DESIGN, DEFAULT_THRESHOLDS  # (import cycle)

    designs = load_designs(args.design or DEFAULT_DESIGN, system)
    thresholds = load_thresholds(args.thresholds or DEFAULT_THRESHOLDS, system, designs)
    if args.agent not in designs:
        raise ConfigError(f"--agent: expected one of {sorted(designs)}, got {args.agent}")
    th = thresholds.gateways[args.agent]
    recorder = None
    if args.record or args.connect:
        from gateway.recording import GatewayRecorder  # rerun is slow to import: only if asked

        path = Path(args.record) / f"gateway_{args.agent}.rrd" if args.record else None
        recorder = GatewayRecorder(
            args.agent,
            designs[args.agent].members,
            th.upper,
            th.lower,
            args.recording_id,
            path=path,
            connect=args.connect,
        )
    monitor = GatewayMonitor(
        designs[args.agent],
        th,
        thresholds.persistence,
        MonitorConfig(args.deadline_cycles, args.warmup_cycles),
    )
    return GatewayNode(codec, monitor, recorder=recorder)


def cmd_gateway(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = FrameCodec(agents=system.agent_ids)
    node = make_gateway(args, system, codec)
    bus = open_bus(args)
    try:
        with Shutdown() as stop:
            print(
                f"gateway {args.agent}: listening on {bus.channel_info}",
                file=sys.stderr,
                flush=True,
            )
            run_node(bus, node, stop, idle_timeout=args.idle_timeout, period=system.frame_period)
    finally:
        node.close()  # flushes the recording, also on SIGINT/SIGTERM
        bus.shutdown()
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
) -> int:
    from gateway.cli import OUTCOME_HEADERS, outcome_rows, table

    rows = bus_outcomes(observer, signals, cycles, system, scenario)
    print(
        f"\nHIL run '{scenario.name}': {cycles} cycles of {system.frame_period * 1e3:g} ms"
        f" in {elapsed:.1f} s; verdicts decoded from the GW_Status frames on the bus:"
    )
    print(table(OUTCOME_HEADERS, outcome_rows(rows)))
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
    missed = [r for r in rows if r.onset is not None and not r.isolated]
    false_alarms = sum(r.false_alarms for r in rows)
    if missed or false_alarms:
        print(
            f"DIAGNOSIS FAILED: {len(missed)} faults missed or not isolated,"
            f" {false_alarms} false alarms"
        )
        return 1
    print("every fault detected and isolated by every gateway that monitors it; no false alarm")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from gateway.cli import DEFAULT_DESIGN, DEFAULT_THRESHOLDS, ensure_design, ensure_thresholds

    system = load_system(args.config)
    scenario_path = args.scenario or preset_path(DEMO_SCENARIO)
    scenario = load_scenario(scenario_path)
    designs = ensure_design(system, args.design or DEFAULT_DESIGN)
    thresholds = ensure_thresholds(
        system, designs, args.thresholds or DEFAULT_THRESHOLDS, load_scenario()
    )
    out_dir = args.out_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-demo")
    out_dir.mkdir(parents=True, exist_ok=True)
    recording_id = f"hil-fdi-{uuid.uuid4()}"
    started = time.perf_counter()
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
        )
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
        )
    return _demo_processes(args, system, scenario, scenario_path, out_dir, recording_id)


def _demo_processes(
    args: argparse.Namespace,
    system: SystemConfig,
    scenario: Any,
    scenario_path: Path,
    out_dir: Path,
    recording_id: str,
) -> int:
    """One OS process per node on a real bus; this process only watches the status frames."""
    from gateway.cli import DEFAULT_DESIGN, DEFAULT_THRESHOLDS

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
        while fcc_proc.poll() is None:
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                observer.on_message(msg)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(p.poll() is None for p in procs):
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                observer.on_message(msg)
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
    )
    return code or (1 if failed else 0)


# --- bench -------------------------------------------------------------------------------------


def cmd_bench(args: argparse.Namespace) -> int:
    import tempfile

    from gateway.cli import (
        DEFAULT_DESIGN,
        DEFAULT_THRESHOLDS,
        ensure_design,
        ensure_thresholds,
        table,
    )
    from gateway.recording import GatewayRecorder

    system = load_system(args.config)
    scenario = load_scenario()
    designs = ensure_design(system, DEFAULT_DESIGN)
    thresholds = ensure_thresholds(system, designs, DEFAULT_THRESHOLDS, scenario)
    codec = FrameCodec(agents=system.agent_ids)
    _, signals = _signals(system, None)
    cycles = min(args.cycles, signals.cycles)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = [
        EcuNode(
            codec, system.models[j], system.frame_period, signals.d[:, 0, c], signals.f[:, 0, c]
        )
        for c, j in enumerate(system.agent_ids)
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
        monitor = GatewayMonitor(designs[i], th, thresholds.persistence)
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
    p.add_argument(
        "--start-delay",
        type=float,
        default=2.0,
        help="multi-process: seconds for the nodes to start before the SYNC",
    )
    p.set_defaults(func=cmd_demo)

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
