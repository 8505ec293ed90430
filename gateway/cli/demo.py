"""``hil-fdi demo``: the whole rig, on the embedded zero-copy bus or one process per node.

The verdicts are read off the gateways' status frames on the bus (``docs/frames.md``), the loop
runs at the FCC's SYNC (``docs/timing.md``).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.bus.codec import FrameCodec
from gateway.bus.embedded import INTERFACE as EMBEDDED_INTERFACE
from gateway.bus.generate import system_dbc_text
from gateway.bus.load import BusPlan
from gateway.cli._options import (
    add_bus_arguments,
    add_bus_plan_argument,
    add_config_argument,
    add_connect_argument,
    add_dbc_argument,
    add_log_arguments,
    int_in,
    number_in,
    open_bus,
    planned_codec,
)
from gateway.cli._output import (
    REPORTER,
    ProgressLine,
    VerdictEvents,
    bus_diagnosis,
    bus_fault_table,
    failure_causes,
    timing_table,
)
from gateway.errors import ConfigError
from gateway.fdi.telemetry import FaultEpisode
from gateway.fdi.thresholds import Thresholds
from gateway.logs.buslog import BusLogWriter, open_log
from gateway.model.system import SystemConfig
from gateway.runtime.jitter import BusJitter, JitterCounts
from gateway.runtime.node import GatewayNode, Shutdown, StatusObserver
from gateway.runtime.rig import build_and_run, status_marks
from gateway.runtime.watch import TimingWatcher
from gateway.sim.bus_faults import RuleCounts
from gateway.sim.scenario import Scenario, Signals
from gateway.store.artifacts import (
    load_fault_episodes,
    output_dir,
    save_timing,
    timing_path,
)
from gateway.store.config import load_scenario, load_system, preset_path
from gateway.synthesis.design import FilterDesign
from gateway.workflows import (
    DEFAULT_DESIGN,
    DEFAULT_THRESHOLDS,
    DEMO_SCENARIO,
    ensure_design,
    ensure_thresholds,
    hil_scenario,
)

# s the watcher sleeps when no frame is queued: it only watches (the timestamps are the kernel's),
# and on a 2-core host every wake-up it saves is CPU for the gateways (442 wake-ups/s at 1 ms).
WATCH_NAP = 0.005

# s the demo waits after the FCC's last SYNC for the nodes to end by themselves (each ends 3 s,
# its --idle-timeout, after the last SYNC it took): a gateway that fell behind its bus on a busy
# host first works off its receive queue, which holds up to ~35 s of this bus
# (gateway.cli._options.enlarge_receive_buffer). Nodes still running then are stopped.
NODES_END_WITHIN = 40.0

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers

DEFAULT_JITTER_SEED = 2022


def _fraction(text: str) -> float:
    """A fraction in [0, 1] (``--drop``, the first half of ``--jitter``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1], e.g. 0.001, got {text!r}")
    return value


def _jitter_spec(text: str) -> tuple[float, int]:
    """``FRACTION:MAX_CYCLES`` of ``--jitter``."""
    fraction, sep, cycles = text.partition(":")
    expected = "expected FRACTION:MAX_CYCLES, a fraction in [0, 1] and a whole number of cycles"
    try:
        value = _fraction(fraction)
        most = int(cycles)
    except (argparse.ArgumentTypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{expected} >= 1, e.g. 0.05:5, got {text!r}") from None
    if not sep or most < 1:
        raise argparse.ArgumentTypeError(f"{expected} >= 1, e.g. 0.05:5, got {text!r}")
    return value, most


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def _embedded(args: argparse.Namespace) -> bool:
    """Every node in this process: no ``--interface/--channel``, or ``--interface
    hil-embedded`` (its ``--channel`` names the in-process bus)."""
    return args.interface == EMBEDDED_INTERFACE or (args.interface is None and args.channel is None)


def _bus_jitter(args: argparse.Namespace) -> BusJitter | None:
    """The jitter ``--jitter/--drop/--jitter-seed`` ask for (``None``: none), or a usage
    error: they are for the embedded bus only, and a seed alone injects nothing."""
    if args.jitter is None and args.drop is None:
        if args.jitter_seed is not None:
            args.usage_error("--jitter-seed: expected with --jitter or --drop, got it alone")
        return None
    given = [f"--{n} {v}" for n, v in (("interface", args.interface), ("channel", args.channel))]
    if not _embedded(args):
        args.usage_error(
            "--jitter/--drop: expected the embedded bus (no --interface/--channel), got"
            f" {' '.join(g for g in given if not g.endswith(' None'))}: a real bus has its own"
            " jitter"
        )
    delay, most = args.jitter if args.jitter is not None else (0.0, 1)
    drop = 0.0 if args.drop is None else args.drop
    if delay + drop > 1.0:
        args.usage_error(
            "--jitter FRACTION + --drop FRACTION: expected at most 1 (a frame is delayed,"
            f" dropped or on time), got {delay:g} + {drop:g}"
        )
    try:
        return BusJitter(
            delay_fraction=delay,
            max_delay_cycles=most,
            drop_fraction=drop,
            seed=DEFAULT_JITTER_SEED if args.jitter_seed is None else args.jitter_seed,
        )
    except ConfigError as exc:
        args.usage_error(f"--jitter/--drop: {exc}")
        raise  # not reached: usage_error exits


def _jitter_line(jitter: BusJitter, counts: JitterCounts) -> str:
    late = (
        f" ({counts.undelivered} of them due after the last cycle, never sent)"
        if counts.undelivered
        else ""
    )
    return (
        f"jitter on the embedded bus (seed {jitter.seed}): of {counts.offered:,} position frames"
        f" {counts.delayed:,} delayed by 1-{jitter.max_delay_cycles} cycles{late},"
        f" {counts.dropped:,} dropped"
    )


def _print_summary(
    system: SystemConfig,
    scenario: Scenario,
    observer: StatusObserver,
    signals: Signals,
    cycles: int,
    gateways: dict[int, GatewayNode],
    recordings: Sequence[Path],
    out_dir: Path,
    elapsed: float,
    plan: BusPlan,
    log: BusLogWriter | None = None,
    jitter: str | None = None,
    timing: str | None = None,
    bus_faults: Sequence[RuleCounts] = (),
    logs: Path | None = None,
) -> int:
    outcome_table, verdict, code = bus_diagnosis(system, observer, signals, cycles)
    print(
        f"\nHIL run '{scenario.name}': {cycles} cycles of {system.frame_period * 1e3:g} ms"
        f" in {elapsed:.1f} s; verdicts decoded from the GW_Status frames on the bus:"
    )
    print(outcome_table)
    print(f"\nbus plan: {plan.describe()}")
    if jitter is not None:
        print(jitter)
    if bus_faults:
        print("\nbus faults on the embedded bus (the scenario's bus_faults):")
        print(bus_fault_table(bus_faults))
    for i, g in gateways.items():
        print(
            f"gateway {i}: {g.reports} cycles, bad frames {g.counters.bad or 0},"
            f" events: {'; '.join(g.events.lines()) or 'none'}"
        )
    if recordings:
        print(
            f"\nrecordings: {' '.join(str(p) for p in recordings)}"
            f"\nopen them together: rerun {out_dir}/*.rrd"
        )
    if log is not None:
        files = " ".join(str(f) for f in log.files)
        print(f"bus log: {log.frames} frames in {files}\nreplay it: hil-fdi replay {log.path}")
        dbc = out_dir / "bus.dbc"
        if dbc.is_file():
            print(f"decode it: python -m cantools decode {dbc} < {log.path}")
    if timing is not None:
        print(f"\n{timing}")
    print(verdict)
    if code:
        print("what each gateway could not judge, from its status frames on the bus:")
        for line in failure_causes(system, observer, cycles, logs):
            print(f"  {line}")
    return code


def _do_demo(args: argparse.Namespace) -> int:
    jitter = _bus_jitter(args)
    embedded = _embedded(args)
    if embedded and (args.group_ecus or args.group_gateways or args.rt_priority is not None):
        args.usage_error(
            "--group-ecus/--group-gateways/--rt-priority: expected --interface/--channel"
            " (one process per node);"
            " the embedded bus runs every node in this process"
        )
    system = load_system(args.config)
    codec, plan = planned_codec(args, system)
    print(f"bus plan: {plan.describe()}")
    scenario_path = args.scenario or preset_path(DEMO_SCENARIO)
    scenario = load_scenario(scenario_path)
    if scenario.bus_faults and not embedded:
        raise ConfigError(
            f"{scenario_path}: bus_faults: expected the embedded bus (no --interface/--channel),"
            f" got {len(scenario.bus_faults)} rules with a real bus: run hil-fdi inject with"
            " the same file between the bus segments"
        )
    designs = ensure_design(system, args.design or DEFAULT_DESIGN, REPORTER)
    thresholds = ensure_thresholds(
        system, designs, args.thresholds or DEFAULT_THRESHOLDS, load_scenario(), REPORTER
    )
    REPORTER.note(f"decision: {thresholds.decision()}")
    out_dir = args.out_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-demo")
    output_dir(out_dir, "output directory (--out-dir)")
    if args.dbc is None:  # what the nodes run on, beside the log it decodes
        (out_dir / "bus.dbc").write_bytes(system_dbc_text(system).encode("utf-8"))
    recording_id = f"hil-fdi-{uuid.uuid4()}"
    from gateway.store.recording import record_scenario  # noqa: PLC0415 (rerun: slow import)

    record_scenario(  # the fault onsets, as events beside the gateways' recordings
        out_dir / "scenario.rrd",
        recording_id,
        {i: d.members for i, d in designs.items()},
        scenario.faults,
        system.frame_period,
        sequential=thresholds.sequential,
    )
    log = None if args.no_log else open_log(args.log or out_dir / "bus.log", args.log_max_bytes)
    started = time.perf_counter()
    # SIGINT/SIGTERM from here on stop the run (the nodes too), and the summary covers the
    # cycles that ran: nothing is left running, nothing recorded is lost.
    with Shutdown() as stop:
        return _run_demo(
            args,
            system,
            scenario,
            scenario_path,
            designs,
            thresholds,
            out_dir,
            recording_id,
            log,
            jitter,
            started,
            codec,
            plan,
            stop,
        )


def _run_demo(
    args: argparse.Namespace,
    system: SystemConfig,
    scenario: Scenario,
    scenario_path: Path,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    out_dir: Path,
    recording_id: str,
    log: BusLogWriter | None,
    jitter: BusJitter | None,
    started: float,
    codec: FrameCodec,
    plan: BusPlan,
    stop: threading.Event,
) -> int:
    try:
        if _embedded(args):
            note = "" if jitter is None else f", jitter seed {jitter.seed}"
            progress = ProgressLine(
                f"demo on the embedded zero-copy bus ({scenario.duration:g} s{note})"
            )
            watcher = TimingWatcher(codec, system.frame_period)
            events = VerdictEvents(codec, system.frame_period)
            run = build_and_run(
                system,
                designs,
                thresholds,
                scenario,
                codec=codec,
                record_dir=out_dir,
                recording_id=recording_id,
                connect=args.connect,
                progress=progress.update,
                log=log,
                jitter=jitter,
                listeners=[watcher, events],
                stop=stop,
                channel=args.channel or "hil-fdi",
            )
            if stop.is_set():
                print(_stopped(run.cycles, run.signals.cycles, system.frame_period))
            if log is not None:
                log.close()  # complete before the summary points at it
            for i, g in run.gateways.items():
                save_timing(timing_path(out_dir, i), g.timing(), f"gateway {i}")
            faults = {i: g.timing().faults for i, g in run.gateways.items()}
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
                plan,
                log,
                None if jitter is None or run.jitter is None else _jitter_line(jitter, run.jitter),
                _watcher_timing(watcher, faults, out_dir, EMBEDDED_CLOCK),
                run.bus_faults,
            )
        return _demo_processes(
            args, system, scenario, scenario_path, out_dir, recording_id, codec, plan, stop, log
        )
    finally:
        if log is not None:
            log.close()


EMBEDDED_CLOCK = (
    "synthetic timestamps: the embedded bus's own clock, SYNC k at start + k T and each later"
    " frame of the cycle 1 µs after the one before; not a real-time measurement"
)
LIVE_CLOCK = "receive timestamps of this process's bus"


def _watcher_timing(
    watcher: TimingWatcher,
    faults: Mapping[int, Sequence[FaultEpisode] | str],
    out_dir: Path,
    clock: str,
) -> str:
    """The timing table; the watcher's figures also go to ``out_dir/timing.json``."""
    path = out_dir / "timing.json"
    save_timing(path, watcher.summary(), f"demo bus watcher ({clock})")
    return f"{timing_table(watcher.summary(), faults, clock)}\ntiming figures: {path}"


def _gateway_faults(
    out_dir: Path, agent_ids: Sequence[int]
) -> dict[int, tuple[FaultEpisode, ...] | str]:
    """Each gateway's fault episodes from the timing file it wrote at exit (or why not)."""
    faults: dict[int, tuple[FaultEpisode, ...] | str] = {}
    for i in agent_ids:
        path = timing_path(out_dir, i)
        try:
            faults[i] = load_fault_episodes(path)
        except ConfigError as exc:
            faults[i] = f"no timing figures ({exc})" if path.exists() else f"no {path.name}"
    return faults


def _demo_processes(
    args: argparse.Namespace,
    system: SystemConfig,
    scenario: Scenario,
    scenario_path: Path,
    out_dir: Path,
    recording_id: str,
    codec: FrameCodec,
    plan: BusPlan,
    stop: threading.Event,
    log: BusLogWriter | None = None,
) -> int:
    """One OS process per node on a real bus; this process watches the status frames and logs
    every frame it sees (``log``). ``stop`` set (SIGINT/SIGTERM, also while the nodes start):
    every node started is stopped the same way (each flushes its recording and log), and the
    summary covers the cycles the gateways reported."""
    exe = [sys.executable, "-m", "gateway"]
    bus_args: list[str] = []
    for flag, value in (
        ("--interface", args.interface),
        ("--channel", args.channel),
        ("--bitrate", str(args.bitrate) if args.bitrate else None),
        ("--max-bus-load", f"{args.max_bus_load:g}"),
        ("--dbc", str(args.dbc) if args.dbc else None),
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

    observer = StatusObserver(codec)
    watcher = TimingWatcher(codec, system.frame_period)
    events = VerdictEvents(codec, system.frame_period)
    bus = open_bus(args, codec)
    try:
        for group in _processes(system.agent_ids, args.group_gateways):
            agents = [str(i) for i in group]
            spawn(
                "gateway_" + "_".join(agents),
                [
                    "gateway",
                    "--agent",
                    *agents,
                    *bus_args,
                    "--design",
                    design,
                    "--thresholds",
                    thresholds,
                    "--record",
                    str(out_dir),
                    "--recording-id",
                    recording_id,
                    *(["--connect", args.connect] if args.connect else []),
                    "--idle-timeout",
                    "3",
                    *(["--config", str(args.config)] if args.config else []),
                ],
            )
        # Real-time scheduling for the nodes that make the loop's timing, the FCC above the
        # ECUs, not for the gateways (see gateway.runtime.realtime: the RT budget of a small host).
        rt = args.rt_priority
        fcc_rt = [] if rt is None else ["--rt-priority", str(rt)]
        ecu_rt = [] if rt is None else ["--rt-priority", str(rt - 1)]
        for group in _processes(system.agent_ids, args.group_ecus):
            agents = [str(j) for j in group]
            spawn(
                "ecu_" + "_".join(agents),
                ["ecu", "--agent", *agents, *common, "--idle-timeout", "3", *ecu_rt],
            )
        stop.wait(args.start_delay)
        if not stop.is_set():
            spawn("fcc", ["fcc", *common, *fcc_rt])
        started = time.perf_counter()
        fcc_proc = procs[-1]

        def watch() -> bool:
            """Take one queued frame; False when none was (after a nap). Every frame queued,
            then a nap: the receive timestamps are the kernel's, so taking the frames in
            batches costs no accuracy and saves the wake-ups."""
            msg = bus.recv(timeout=0.0)
            if msg is None:
                time.sleep(WATCH_NAP)
                return False
            observer.on_message(msg)
            watcher.on_message(msg)
            events.on_message(msg)
            if log is not None:
                log(msg)
            return True

        while fcc_proc.poll() is None and not stop.is_set():
            watch()
        deadline = time.monotonic() + NODES_END_WITHIN
        while (
            not stop.is_set()
            and time.monotonic() < deadline
            and any(p.poll() is None for p in procs)
        ):
            watch()
        # The nodes' last frames may still wait in this process's queue: take them all.
        while not stop.is_set() and watch():
            pass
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
    _, signals = hil_scenario(system, scenario_path)
    cycles = signals.cycles
    if stop.is_set():
        cycles = min(cycles, _cycles_reported(observer, system.agent_ids))
        print(_stopped(cycles, signals.cycles, system.frame_period))
    code = _print_summary(
        system,
        scenario,
        observer,
        signals,
        cycles,
        {},
        sorted(out_dir.glob("gateway_*.rrd")),
        out_dir,
        time.perf_counter() - started,
        plan,
        log,
        timing=_watcher_timing(
            watcher, _gateway_faults(out_dir, system.agent_ids), out_dir, LIVE_CLOCK
        ),
        logs=logs,
    )
    return code or (1 if failed else 0)


def _stopped(cycles: int, planned: int, period: float) -> str:
    return (
        f"demo: stopped by a signal after {cycles:,} of {planned:,} cycles"
        f" ({cycles * period:.1f} of {planned * period:.1f} s); every node was stopped and the"
        " summary judges the cycles that ran (a fault that began shortly before the stop may"
        " show as missed)"
    )


def _cycles_reported(observer: StatusObserver, agent_ids: Sequence[int]) -> int:
    """Cycles up to the latest one any gateway's status frames reported (0: none)."""
    cycles = [c for i in agent_ids for c, _ in status_marks(observer, i)]
    return max(cycles) + 1 if cycles else 0


def _processes(agents: Sequence[int], grouped: bool) -> list[Sequence[int]]:
    """The agents of each node process: all in one when ``grouped``, else one each."""
    return [agents] if grouped else [(j,) for j in agents]


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the whole rig: FCC, 3 ECUs, 3 gateways, summary table",
        description="Run the paper scenario (cut at 44 s) through the FCC, the"
        " ECUs and the gateways. Default (or --interface hil-embedded): all nodes in"
        " this process on the embedded zero-copy bus. With another --interface or a"
        " --channel: one process per node on that bus (e.g. socketcan vcan0). --jitter and --drop"
        " delay or drop ECU position frames on the embedded bus, seeded (not in real"
        " time: the loop stays as fast as the CPU allows).",
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    add_bus_plan_argument(p)
    add_connect_argument(p)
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
        type=number_in(0.0, unit="s"),
        default=2.0,
        help="multi-process: seconds for the nodes to start before the SYNC",
    )
    g = p.add_argument_group("real time (with --interface/--channel: one process per node)")
    g.add_argument(
        "--group-ecus",
        action="store_true",
        help="simulate every ECU in one process (hil-fdi ecu --agent 1 2 3), as a HIL"
        " simulator hosts every plant model on one target; the gateways stay one process each",
    )
    g.add_argument(
        "--group-gateways",
        action="store_true",
        help="run every gateway in one process (hil-fdi gateway --agent 1 2 3): each frame"
        " received and decoded once, for a host with fewer cores than processes; each gateway"
        " still decides, records and sends its status frames as alone",
    )
    g.add_argument(
        "--rt-priority",
        type=int_in(2, 99),  # the ECUs get one below
        default=None,
        metavar="2..99",
        help="SCHED_FIFO for the FCC at this priority and the ECUs one below (needs"
        " CAP_SYS_NICE); the gateways and this watcher keep normal scheduling, which leaves"
        " the kernel's real-time budget to the loop's clock",
    )
    g = p.add_argument_group(
        "jitter (embedded bus only: not with --interface/--channel, a real bus has its own)"
    )
    g.add_argument(
        "--jitter",
        type=_jitter_spec,
        default=None,
        metavar="FRACTION:MAX_CYCLES",
        help="delay this fraction of the ECU position frames by 1..MAX_CYCLES cycles"
        " (uniform), e.g. 0.05:5; a frame of cycle k delayed by d is sent right after the"
        " SYNC of k+d",
    )
    g.add_argument(
        "--drop",
        type=_fraction,
        default=None,
        metavar="FRACTION",
        help="never send this fraction of the ECU position frames, e.g. 0.001",
    )
    g.add_argument(
        "--jitter-seed",
        type=_seed,
        default=None,
        metavar="N",
        help=f"seed of the delays and drops (default {DEFAULT_JITTER_SEED})",
    )
    p.set_defaults(func=_do_demo, usage_error=p.error)
