"""``hil-fdi bench``: the gateway's cost per cycle and the frame rate it sustains.

The measuring is :func:`gateway.runtime.bench.gateway_cost`; this command prints its figures
beside the bus's physical ceiling. With ``--design`` it also designs and verifies systems of
3, 6, 12 and 24 agents (:func:`gateway.store.config.replicated_system`, measured by
:func:`gateway.runtime.bench.design_cost`) and prints how time and memory grow from one size to
the next, measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.bus.load import bus_load
from gateway.cli._options import add_config_argument, int_in, number_in
from gateway.cli._output import REPORTER, table
from gateway.errors import ConfigError
from gateway.logs.cost import RigCost, rig_cost, shortened
from gateway.runtime.bench import (
    BusFanOut,
    CycleAgainstFloor,
    arbiter_cost,
    bus_fanout,
    cycle_against_floor,
    design_cost,
    gateway_cost,
    gateway_frames,
    simulation_cost,
)
from gateway.runtime.floors import REGRESSION_FACTOR, regressions
from gateway.store.artifacts import output_file, read_json, write_json
from gateway.store.config import (
    SWEEP_TOPOLOGIES,
    load_scenario,
    load_system,
    replicated_system,
)
from gateway.workflows import (
    CALIBRATION_SEED_BASE,
    DEFAULT_DESIGN,
    DEFAULT_THRESHOLDS,
    calibration_scenario,
    ensure_design,
    ensure_thresholds,
    hil_codec,
    hil_scenario,
)

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers
    from gateway.model.system import SystemConfig
    from gateway.synthesis.design import FilterDesign

BENCH_FORMAT = "hil-fdi-bench/1"  # the --json file, as --check reads it


def _do_bench(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system)
    scenario = load_scenario()
    designs = ensure_design(system, DEFAULT_DESIGN, REPORTER)
    thresholds = ensure_thresholds(system, designs, DEFAULT_THRESHOLDS, scenario, REPORTER)
    _, signals = hil_scenario(system, None)
    frames = gateway_frames(system, codec, signals, args.cycles)  # made once, timed thrice
    cost = gateway_cost(system, codec, designs, thresholds, frames)
    per_cycle = cost.per_cycle
    total = cost.total
    rows = [[k, round(v, 1), f"{v / total:.0%}"] for k, v in per_cycle.items()]
    rows.append(["total", round(total, 1), "100%"])
    print(
        f"one gateway (agent {cost.agent_id}), {cost.cycles} cycles,"
        f" {cost.frames_in_per_cycle:g} frames in and {cost.frames_out_per_cycle:.2f} out per"
        " cycle:"
    )
    print(table(["stage", "µs per cycle", "share"], rows))
    ceiling = bus_load({codec.frame_id("command"): 1.0}, 1_000_000)
    print(
        f"\nsustained: {1e6 / total:,.0f} cycles/s = {cost.sustained:,.0f} frames/s per gateway"
        f" (one core, Python {sys.version.split()[0]})"
    )
    print(
        f"bus ceiling at 1 Mbit/s: {ceiling.max_frames_per_second:,.0f} frames/s"
        f" without stuffing, {ceiling.max_frames_per_second_worst:,.0f} with worst-case"
        " stuff bits"
    )
    print(
        f"needed at {1 / system.frame_period:g} Hz: {1 / system.frame_period:,.0f} cycles/s"
        f" ({cost.frames_per_cycle / system.frame_period:,.0f} frames/s)"
    )
    floor = cycle_against_floor(system, codec, designs, thresholds, frames, repeats=args.repeats)
    ratios = _print_floors(floor, args.repeats)
    flat = [m for cycle in frames for m in cycle]
    ratios |= _print_fanout(bus_fanout(flat, 2 * len(system.agent_ids), args.repeats), args.repeats)
    if args.rig_seconds > 0:
        demo_scenario, _ = hil_scenario(system, None)
        rig = rig_cost(
            system, designs, thresholds, shortened(demo_scenario, args.rig_seconds), args.repeats
        )
        ratios |= _print_rig(rig, demo_scenario.name, args.repeats, floor.floor.timing.best)
    arbiter = arbiter_cost(system, codec, args.cycles)
    print(
        f"arbiter (hil-fdi arbiter): {arbiter.per_cycle:.1f} µs per SYNC over {arbiter.cycles}"
        f" SYNCs with {arbiter.status_frames} status frames (every gateway every 10 cycles),"
        f" {arbiter.sent} FDI_Consensus frames sent"
    )
    if args.simulation:
        _simulation(system, designs, args.simulation)
    if args.design:
        _design_sweep(args.agents, args.topology)
    if args.json is not None:
        figures = {"format": BENCH_FORMAT, "cycles": floor.product.units, "ratios": ratios}
        write_json(output_file(args.json, "bench figures"), figures)
        REPORTER.note(f"bench: ratios written to {args.json}")
    if args.check is not None:
        return _check(ratios, floor.product.units, args.check)
    return 0


def _print_floors(floor: CycleAgainstFloor, repeats: int) -> dict[str, float]:
    """The product against its floors, as a table; the ratios by name (for --json/--check)."""
    cycle, decode = floor.product, floor.decode
    rows = [
        [
            "gateway cycle, recording (µs per cycle)",
            round(cycle.best, 1),
            round(cycle.median, 1),
            round(floor.floor.timing.best, 1),
            round(floor.ratio, 2),
        ],
        [
            "decode (µs per frame), floor: cantools",
            round(decode.product.best, 2),
            round(decode.product.median, 2),
            round(decode.cantools.best, 2),
            round(decode.ratio, 2),
        ],
    ]
    print(
        f"\nagainst the floor, same frames, same run (agent {floor.agent_id}, {cycle.units}"
        f" cycles, {floor.frames_in:g} frames in per cycle; CPU time, best and median of"
        f" {repeats}; ratio: best over best):"
    )
    print(table(["measure", "product", "median", "floor", "ratio"], rows))
    print(
        "floor of the cycle: CRC, signals, z, one filter product, thresholds, k-of-n, written"
        f" out by hand; its residuals equal the product's to {floor.floor.residual_error:.1e}"
    )
    return {"gateway_cycle": floor.ratio, "decode": decode.ratio}


def _print_fanout(fanout: BusFanOut, repeats: int) -> dict[str, float]:
    """The embedded bus against python-can's ``virtual``, as a table; the ratio by name."""
    rows = [
        [what, round(timing.best, 2), round(timing.median, 2)]
        for what, timing in (
            ("hil-embedded (zero-copy)", fanout.embedded),
            ("python-can virtual (a copy per receiver)", fanout.virtual),
        )
    ]
    print(
        f"\nthe bus: each frame above sent once and received by {fanout.receivers} other bus"
        f" objects, as the embedded rig's ECUs and gateways (CPU time, best and median of"
        f" {repeats}):"
    )
    print(table(["bus", "µs per frame", "median"], rows))
    print(
        f"embedded over virtual: {fanout.ratio:.3g} (best over best: python-can's virtual costs"
        f" {1 / fanout.ratio:.0f}x as much per frame)"
    )
    return {"bus_fanout": fanout.ratio}


def _print_rig(rig: RigCost, name: str, repeats: int, floor: float) -> dict[str, float]:
    """The rig's figures, as a table; each run's cost per cycle in gateway floors (``floor``:
    the reference cycle's µs, measured in the same run), by name (for --json/--check)."""
    rows = []
    ratios = {}
    for key, what, timing in (
        ("demo", "demo (embedded bus, every node, recording)", rig.demo),
        ("replay", "replay of its log (three gateways, recording)", rig.replay),
    ):
        best, median = rig.times_real_time(timing)
        ratios[key] = timing.best / floor
        rows.append(
            [what, round(timing.best, 1), round(best, 2), round(median, 2), round(ratios[key], 1)]
        )
    print(
        f"\nthe rig: the first {rig.simulated:g} s of the scenario '{name}' ({rig.cycles} cycles,"
        f" {rig.frames} frames on the bus; CPU time, best and median of {repeats}; in floors:"
        " µs per cycle over the gateway cycle's floor above):"
    )
    print(table(["run", "µs per cycle", "x real time", "median", "in floors"], rows))
    return ratios


def _check(ratios: dict[str, float], cycles: int, baseline_path: Path) -> int:
    """1 when a ratio regressed more than REGRESSION_FACTOR x against the baseline file (made
    with as many cycles: the first ones, still warming up, weigh more in a shorter run)."""
    data = read_json(baseline_path, BENCH_FORMAT, "bench baseline")
    if data.get("cycles") != cycles:
        raise ConfigError(
            f"{baseline_path}: made with --cycles {data.get('cycles')!r}, this run has"
            f" {cycles}: the ratios are comparable only over the same cycles"
        )
    baseline = data.get("ratios")
    if not isinstance(baseline, dict) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in baseline.values()
    ):
        raise ConfigError(
            f"{baseline_path}: expected 'ratios': {{name: number}}, as --json writes,"
            f" got {baseline!r:.80}"
        )
    problems = regressions(ratios, baseline)
    for line in problems:
        print(f"bench: REGRESSED {line}", file=sys.stderr)
    if not problems:
        names = ", ".join(f"{k} {v:.3g} (baseline {baseline[k]:.3g})" for k, v in ratios.items())
        print(f"bench: every ratio within {REGRESSION_FACTOR:g}x of {baseline_path}: {names}")
    return 1 if problems else 0


def _simulation(
    system: SystemConfig, designs: dict[int, FilterDesign], duration: float, batch: int = 20
) -> None:
    """Print how fast the offline simulation runs (calibration's runs of ``duration``)."""
    scenario = calibration_scenario(load_scenario(), duration)
    cost = simulation_cost(system, designs, scenario, batch=batch, seed_base=CALIBRATION_SEED_BASE)
    print(
        f"\noffline simulation (hil-fdi calibrate's fault-free runs of {duration:g} s, CPU time,"
        f" best of {cost.repeats}):"
    )
    rows = [
        ["1 run", round(cost.single_seconds, 3), f"{cost.single:,.0f}x"],
        [f"{batch} runs together", round(cost.batch_seconds, 3), f"{cost.batched:,.0f}x"],
    ]
    print(table(["simulated", "CPU s", "real time"], rows))
    print(
        f"first call of the process: {cost.first_call_seconds:.2f} s CPU (kernel load or compile)"
    )


def _design_sweep(sizes: list[int], topologies: list[str]) -> None:
    rows: list[list[object]] = []
    since_start = False
    for topology in topologies:
        previous = None
        for n in sizes:
            REPORTER.note(f"bench: designing {n} agents ({topology})")
            cost = design_cost(replicated_system(n, topology))
            since_start = since_start or cost.peak_since_start
            growth: list[float | None] = [None, None]
            if previous is not None:
                growth = [n / previous.agents, cost.seconds / previous.seconds]
            rows.append(
                [
                    topology,
                    n,
                    cost.filter_states,
                    round(cost.lmi_seconds, 2),
                    round(cost.verify_seconds, 2),
                    round(cost.seconds, 2),
                    *[None if g is None else round(g, 2) for g in growth],
                    round(cost.peak_rss_mib),
                    cost.accepted,
                ]
            )
            previous = cost
    print(
        "\ndesign (the deployed method): one LMI per agent, then every gateway's filter"
        " assembled and verified"
    )
    headers = [
        "topology",
        "agents",
        "filter states",
        "LMIs s",
        "verify s",
        "total s",
        "x agents",
        "x time",
        "peak RSS MiB",
        "accepted",
    ]
    print(table(headers, rows))
    print(
        "x agents, x time: against the row above (the same run); peak RSS: of this process"
        + (" since it started" if since_start else " during that design")
    )


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(v) for v in text.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(n < 2 for n in sizes):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated agent counts of at least 2, got {text!r}"
        )
    return sizes


def _topologies(text: str) -> list[str]:
    names = text.split(",")
    unknown = [t for t in names if t not in SWEEP_TOPOLOGIES]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"expected topologies among {', '.join(SWEEP_TOPOLOGIES)}, got {unknown}"
        )
    return names


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="cost per cycle of one gateway, frames per second",
        description="Time one gateway's decode, filter and decision, encode and"
        " recording per cycle, and compare the frame rate it sustains with the"
        " bus's physical ceiling at 1 Mbit/s.",
    )
    add_config_argument(p)
    p.add_argument("--cycles", type=int_in(1), default=20000, help="cycles to time (default 20000)")
    p.add_argument(
        "--simulation",
        type=float,
        nargs="?",
        const=60.0,
        default=None,
        metavar="SECONDS",
        help="also time the offline simulation: one run and 20 runs together of SECONDS"
        " simulated (default 60), in multiples of real time per CPU second",
    )
    p.add_argument(
        "--design",
        action="store_true",
        help="also time the design and its verification for several numbers of agents",
    )
    p.add_argument(
        "--agents",
        type=_sizes,
        default=[3, 6, 12, 24],
        help="with --design: agent counts, comma-separated (default 3,6,12,24)",
    )
    p.add_argument(
        "--topology",
        type=_topologies,
        default=["complete"],
        help="with --design: complete (all-to-all), ring, or both comma-separated"
        " (default complete)",
    )
    p.add_argument(
        "--repeats",
        type=int_in(1),
        default=3,
        help="runs of each measurement against its floor; the best and the median are"
        " printed (default 3)",
    )
    p.add_argument(
        "--rig-seconds",
        type=number_in(0.0, unit="s"),
        default=10.0,
        help="time the embedded demo and the replay of its log on this many seconds of the"
        " demo scenario (default 10; 0: not at all; the whole scenario is 44 s)",
    )
    p.add_argument(
        "--json",
        type=Path,
        metavar="FILE",
        help="write the ratios to the floors to FILE (the format --check reads)",
    )
    p.add_argument(
        "--check",
        type=Path,
        metavar="BASELINE",
        help="exit 1 when a ratio to its floor is more than 2x the one in BASELINE (a file"
        " written by --json): what CI runs, ratios only, never absolute times",
    )
    p.set_defaults(func=_do_bench)
