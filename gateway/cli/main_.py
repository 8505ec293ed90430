"""``hil-fdi``: the command line of the diagnostic gateway (``python -m gateway`` is the same).

Subcommands (``hil-fdi <command> --help`` explains each):

  design     design and verify the residual filters (discrete: deployed; paper: Theorem 1)
  sweep      Theorem 1 feasibility over a grid of α and φ (the paper's Tables 1-2)
  calibrate  thresholds (41) from fault-free Monte Carlo runs
  simulate   the paper's scenario offline: detection table, PNG figures, Rerun recording
  evaluate   a diagnosis quality campaign: methods side by side, Markdown report, PNGs
  fcc        simulated flight-control computer (sends the commands: the loop's SYNC)
  ecu        simulated actuator ECU (answers each command with its position)
  gateway    the diagnostic gateway of one agent (fault-status frames, recording)
  demo       the whole rig on the embedded bus (or one process per node on a real bus)
  replay     diagnose a recorded bus log offline, or play it onto a bus
  bench      the gateway's cost per cycle and the frame rate it sustains
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gateway import __version__
from gateway.campaign.load import load_campaign, resolve_system
from gateway.cli.progress import ProgressLine
from gateway.errors import ConfigError, GatewayError, SynthesisError
from gateway.fdi.decision import Persistence
from gateway.sim.outcome import Outcome, alarm_series, evaluate
from gateway.sim.scenario import Scenario, generate
from gateway.sim.simulate import SimulationResult, simulate
from gateway.store.artifacts import load_designs, load_thresholds, save_designs, save_thresholds
from gateway.store.config import load_scenario, load_system
from gateway.synthesis.design import FilterDesign

if TYPE_CHECKING:
    from gateway.synthesis.methods import DesignOutcome
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import PaperParameters, SystemConfig
from gateway.sim.calibration import calibrate

ARTIFACTS = Path("artifacts")
DEFAULT_DESIGN = ARTIFACTS / "design_discrete.json"
DEFAULT_THRESHOLDS = ARTIFACTS / "thresholds.json"
CALIBRATION_SEED_BASE = 1000
VALIDATION_SEED_BASE = 5000


# --- output helpers ----------------------------------------------------------------------------


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A plain fixed-width table."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in row] for row in rows]
    widths = [max(len(r[c]) for r in cells) for c in range(len(headers))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cell(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not np.isfinite(v):
            return str(v)
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
    return str(v)


# --- design ------------------------------------------------------------------------------------


def design_rows(outcomes: Sequence[DesignOutcome]) -> list[list[object]]:
    rows: list[list[object]] = []
    for o in outcomes:
        d = o.design
        if d is None:
            rows.append(
                [
                    o.agent_id,
                    o.method,
                    "-",
                    "NO",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    f"{o.solve_time:.2f}",
                    o.status,
                ]
            )
            continue
        c, v = d.certified, d.verification
        rows.append(
            [
                o.agent_id,
                o.method,
                d.n_states,
                "OK",
                c.fault,
                v.norms.fault,
                v.norms.disturbance,
                v.norms.command,
                c.joint,
                v.norms.joint,
                v.stability_margin,
                f"{d.solve_time:.2f}",
                f"{'accepted' if v.accepted else 'REJECTED'}; beats r=0 by "
                f"{v.margin_over_trivial:+.1%}; {d.solver} {d.status}"
                + ("" if v.accepted else f" ({'; '.join(v.reasons)})"),
            ]
        )
    return rows


def block_rows(system: SystemConfig, outcomes: Sequence[DesignOutcome]) -> list[list[object]]:
    seen: dict[int, list[object]] = {}
    for o in outcomes:
        d = o.design
        if d is None or d.dt is None:
            continue
        for q, j in enumerate(d.members):
            if j in seen:
                continue
            corner = -np.log(d.reference_poles[q]) / (2 * np.pi * d.dt)
            block = next(b for b in d.blocks if b.agent_id == j)
            seen[j] = [
                j,
                system.models[j].kind,
                block.stop - block.start,
                float(corner),
                float(d.k[q]),
                d.parameters.get(f"gamma.{j}"),
            ]
    return [seen[j] for j in sorted(seen)]


DESIGN_HEADERS = [
    "agent",
    "method",
    "states",
    "LMI",
    "cert γ1",
    "ver γ1",
    "ver γ2",
    "ver γ3",
    "cert joint",
    "ver joint",
    "filter margin",
    "solve s",
    "verdict",
]


def run_design(
    system: SystemConfig, method: str, params: PaperParameters | None, quiet: bool = False
) -> list[DesignOutcome]:
    from gateway.synthesis.methods import synthesis

    progress = ProgressLine(f"design ({method})")
    outcomes = synthesis("paper" if method == "paper" else "discrete", params).design(
        system, None if quiet else progress.message
    )
    if not quiet:
        progress.close()
    return outcomes


def cmd_design(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    params = None
    if args.method == "paper" and (args.alpha is not None or args.phi is not None):
        params = PaperParameters(
            alpha=args.alpha if args.alpha is not None else system.paper.alpha,
            phi=args.phi if args.phi is not None else system.paper.phi,
            lambdas=system.paper.lambdas,
        )
    outcomes = run_design(system, args.method, params)
    print(table(DESIGN_HEADERS, design_rows(outcomes)))
    if args.method == "discrete":
        print("\nResidual blocks (one LMI per monitored agent, shared by every gateway):")
        print(
            table(
                ["agent", "kind", "states", "M corner Hz", "k", "cert γ"],
                block_rows(system, outcomes),
            )
        )
    print(
        "\nγ1 = ||T_rf - K M||∞, γ2 = ||T_rd||∞, γ3 = ||T_ru||∞; 'cert' from the LMI, 'ver'"
        " recomputed from the final closed loop (frequency grid + Hamiltonian bisection)."
    )
    if args.method == "discrete":
        print("discrete: d normalised by its bound, γ2 includes position quantisation noise.")
    out = args.out or ARTIFACTS / f"design_{args.method}.json"
    designs = {o.agent_id: o.design for o in outcomes if o.design is not None}
    if len(designs) == len(outcomes):
        save_designs(out, designs, system)
        print(f"design artifact written to {out}")
    else:
        print(
            f"no artifact written: the LMIs of agents "
            f"{[o.agent_id for o in outcomes if o.design is None]} were not solved"
        )
    rejected = [o.agent_id for o in outcomes if not o.accepted]
    if args.method == "discrete" and rejected:
        raise SynthesisError(f"the designs of agents {rejected} failed their verification")
    if rejected:
        print(f"not deployable (verification or r = 0 test failed): agents {rejected}")
    return 0


def ensure_design(system: SystemConfig, path: Path) -> dict[int, FilterDesign]:
    """Load the deployed design, making it first when the file does not exist yet."""
    if not path.exists():
        print(f"no design at {path}: designing now (hil-fdi design)", file=sys.stderr)
        outcomes = run_design(system, "discrete", None)
        bad = [o.agent_id for o in outcomes if not o.accepted]
        if bad:
            raise SynthesisError(f"the designs of agents {bad} failed their verification")
        save_designs(path, {o.agent_id: o.design for o in outcomes if o.design}, system)
    return load_designs(path, system)


# --- sweep -------------------------------------------------------------------------------------


def cmd_sweep(args: argparse.Namespace) -> int:
    from gateway.synthesis.paper import paper_design
    from gateway.synthesis.verify import verify

    system = load_system(args.config)
    agents = args.agents or list(system.agent_ids)
    grid = [(a, p) for a in args.alphas for p in args.phis]
    progress = ProgressLine("sweep")
    cells: dict[tuple[int, float, float], str] = {}
    total = len(grid) * len(agents)
    done = 0
    for alpha, phi in grid:
        params = PaperParameters(alpha=alpha, phi=phi, lambdas=system.paper.lambdas)
        for i in agents:
            result = paper_design(
                i, system, params, feasibility_only=True, time_limit=args.time_limit
            )
            if result.design is None:
                cells[(i, alpha, phi)] = "NO"
            else:
                d = verify(result.design, system.models, params.lambdas)
                ok = not any(
                    "exceeds" in r or "stable" in r or "pole region" in r
                    for r in d.verification.reasons
                )
                cells[(i, alpha, phi)] = "OK" if ok else "NV"
            done += 1
            progress.update(done, total, f"agent {i} α={alpha:g} φ={phi:g}")
    for i in agents:
        print(f"\nAgent {i}: Theorem 1 feasibility (rows α, columns φ)")
        rows = [[f"α={a:g}", *[cells[(i, a, p)] for p in args.phis]] for a in args.alphas]
        print(table(["", *[f"φ={p:g}" for p in args.phis]], rows))
    print(
        "\nOK: LMIs solved and the design passed independent verification (stable, verified"
        " norms within 1 % of the certified ones); NV: solved but failed that verification;"
        " NO: the solver found no solution. Feasible designs of Theorem 1 never beat r = 0"
        " (γ1 ≥ ||K|| ≥ 1, DESIGN.md §3)."
    )
    return 0


# --- calibrate ---------------------------------------------------------------------------------


def calibration_scenario(scenario: Scenario, duration: float) -> Scenario:
    """Fault-free runs with random admissible commands (the scenario's own are not used)."""
    return Scenario(
        name="calibration",
        duration=duration,
        admissible=scenario.admissible,
        description="fault-free Monte Carlo runs of admissible commands and disturbances",
    )


def run_simulation(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    scenario: Scenario,
    seeds: Sequence[int],
    label: str,
    *,
    with_faults: bool = True,
) -> SimulationResult:
    signals = generate(
        scenario,
        system.agent_ids,
        system.frame_period,
        {j: m.disturbance_bound for j, m in system.models.items()},
        seeds,
        with_faults=with_faults,
    )
    progress = ProgressLine(label)
    return simulate(system, designs, signals, progress.update)


def parse_persistence(text: str) -> Persistence:
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError as exc:
        raise ConfigError(f"--persistence: expected K/N such as 3/5, got {text!r}") from exc
    return Persistence(k, n)


def calibrate_to(
    path: Path,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    scenario: Scenario,
    *,
    runs: int = 20,
    duration: float = 60.0,
    seed_base: int = CALIBRATION_SEED_BASE,
    warmup: float = 1.0,
    margin: float = 0.25,
    persistence: str = "3/5",
) -> Thresholds:
    """Fault-free Monte Carlo runs, thresholds (41), written to ``path`` (``hil-fdi calibrate``)."""
    seeds = list(range(seed_base, seed_base + runs))
    result = run_simulation(
        system,
        designs,
        calibration_scenario(scenario, duration),
        seeds,
        f"calibrate ({runs} runs x {duration:g} s)",
    )
    thresholds = calibrate(
        result,
        designs,
        warmup=warmup,
        margin=margin,
        persistence=parse_persistence(persistence),
        model_hash=system.model_hash,
    )
    save_thresholds(path, thresholds)
    return thresholds


def cmd_calibrate(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    scenario = load_scenario(args.scenario)
    designs = ensure_design(system, args.design)
    started = time.perf_counter()
    thresholds = calibrate_to(
        args.out,
        system,
        designs,
        scenario,
        runs=args.runs,
        duration=args.duration,
        seed_base=args.seed_base,
        warmup=args.warmup,
        margin=args.margin,
        persistence=args.persistence,
    )
    elapsed = time.perf_counter() - started
    rows = [
        [i, j, g.observed_inf[q], g.observed_sup[q], g.lower[q], g.upper[q]]
        for i, g in sorted(thresholds.gateways.items())
        for q, j in enumerate(g.members)
    ]
    print(table(["gateway", "agent", "inf r", "sup r", "lower", "upper"], rows))
    simulated = args.runs * args.duration
    print(
        f"\n{args.runs} fault-free runs of {args.duration:g} s"
        f" (seeds {thresholds.seeds[0]}..{thresholds.seeds[-1]}),"
        f" warm-up {args.warmup:g} s, margin {args.margin:.0%} of the half-band,"
        f" persistence {thresholds.persistence.k} of {thresholds.persistence.n} cycles."
        f"\n{simulated:g} s simulated in {elapsed:.1f} s ({simulated / elapsed:.0f}x real time)."
        f"\nthresholds written to {args.out}"
    )
    return 0


def ensure_thresholds(
    system: SystemConfig, designs: dict[int, FilterDesign], path: Path, scenario: Scenario
) -> Thresholds:
    if not path.exists():
        print(f"no thresholds at {path}: calibrating now (hil-fdi calibrate)", file=sys.stderr)
        calibrate_to(path, system, designs, scenario)
    return load_thresholds(path, system, designs)


# --- simulate ----------------------------------------------------------------------------------


def outcome_rows(rows: Sequence[Outcome]) -> list[list[object]]:
    return [
        [r.agent, r.monitored, r.onset, r.detected_at, r.delay, r.isolated, r.false_alarms]
        for r in rows
    ]


OUTCOME_HEADERS = [
    "gateway",
    "monitors",
    "fault onset s",
    "detected at s",
    "delay s",
    "isolated",
    "false alarms",
]


def cmd_simulate(args: argparse.Namespace) -> int:
    # matplotlib and rerun are heavy: only this command needs them.
    from gateway.store.plots import residual_figures
    from gateway.store.recording import record_simulation

    system = load_system(args.config)
    scenario = load_scenario(args.scenario)
    designs = ensure_design(system, args.design)
    thresholds = ensure_thresholds(system, designs, args.thresholds, scenario)
    out_dir = args.out_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-simulate")
    out_dir.mkdir(parents=True, exist_ok=True)

    result = run_simulation(system, designs, scenario, [scenario.seed], f"simulate {scenario.name}")
    rows = evaluate(result, thresholds, scenario)
    print(f"\nScenario '{scenario.name}' ({scenario.duration:g} s, seed {scenario.seed}):")
    print(table(OUTCOME_HEADERS, outcome_rows(rows)))

    validation_seeds = list(
        range(args.validation_seed_base, args.validation_seed_base + args.validation_runs)
    )
    reused = sorted(set(validation_seeds) & set(thresholds.seeds))
    if reused:
        raise ConfigError(f"--validation-seed-base: seeds {reused} were used by the calibration")
    false_rows: list[Outcome] = []
    if args.validation_runs:
        validation = run_simulation(
            system,
            designs,
            calibration_scenario(scenario, scenario.duration),
            validation_seeds,
            f"validate ({args.validation_runs} fault-free runs)",
        )
        false_rows = evaluate(validation, thresholds, scenario.without_faults())
        per: dict[tuple[int, int], int] = {}
        for r in false_rows:
            per[(r.agent, r.monitored)] = per.get((r.agent, r.monitored), 0) + r.false_alarms
        print(
            f"\nFault-free validation: {args.validation_runs} runs x {scenario.duration:g} s,"
            f" seeds {validation_seeds[0]}..{validation_seeds[-1]} (not used by the calibration):"
        )
        print(
            table(
                ["gateway", "monitors", "false alarms"],
                [[i, j, n] for (i, j), n in sorted(per.items())],
            )
        )

    alarms = alarm_series(result, thresholds)
    figures = residual_figures(result, thresholds, scenario, out_dir)
    rrd = record_simulation(
        out_dir / "simulate.rrd",
        f"simulate-{out_dir.name}",
        result.signals.t,
        result.positions[:, 0, :],
        result.signals.f[:, 0, :],
        {i: r[:, 0, :] for i, r in result.residuals.items()},
        dict(result.members),
        {i: g.upper for i, g in thresholds.gateways.items()},
        {i: g.lower for i, g in thresholds.gateways.items()},
        {i: a[:, 0, :].astype(np.float64) for i, a in alarms.items()},
    )
    print("\nfigures: " + ", ".join(str(p) for p in figures))
    print(f"recording: {rrd}  (open with: rerun {rrd})")
    missed = [r for r in rows if r.onset is not None and not r.isolated]
    false_total = sum(r.false_alarms for r in rows) + sum(r.false_alarms for r in false_rows)
    if result.saturated:
        print(f"warning: {result.saturated} position samples saturated the bus encoding")
    if missed or false_total:
        print(
            f"DIAGNOSIS FAILED: {len(missed)} faults missed or not isolated,"
            f" {false_total} false alarms"
        )
        return 1
    print("all faults detected and isolated by every gateway that monitors them; no false alarm")
    return 0


# --- evaluate ----------------------------------------------------------------------------------


def cmd_evaluate(args: argparse.Namespace) -> int:
    from concurrent.futures import Executor, ProcessPoolExecutor

    from gateway.campaign.report import main_table, write_report
    from gateway.campaign.run import run_campaign

    campaign = load_campaign(args.campaign)
    system = load_system(resolve_system(campaign, args.campaign))
    out = args.out or Path("runs") / f"campaign-{campaign.name}"
    progress = ProgressLine(f"evaluate {campaign.name}")
    started = time.perf_counter()
    client = None
    executor: Executor
    if args.scheduler:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ConfigError("--scheduler: needs Dask (pip install 'hil-fdi[dask]')") from exc
        client = Client(args.scheduler)
        executor = client.get_executor()
    else:
        executor = ProcessPoolExecutor(max_workers=args.workers)
    try:
        run = run_campaign(
            campaign,
            system,
            out,
            executor,
            progress=progress.update,
            note=progress.message,
        )
    except BaseException:
        # Interrupted: drop the queued units (the finished ones are on disk already).
        if client is not None:
            executor.shutdown(wait=False)
        else:
            executor.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        executor.shutdown(wait=True)
    finally:
        if client is not None:
            client.close()
    progress.close()
    elapsed = time.perf_counter() - started
    report, summary = write_report(campaign, system.agent_ids, run, out, elapsed)
    print(main_table(campaign, summary))
    for n in run.notes:
        print(f"note: {n}")
    print(
        f"\n{run.executed} units run, {run.reused} reused from {out / 'units'},"
        f" {elapsed:.0f} s; report: {report}"
    )
    return 0


# --- parser ------------------------------------------------------------------------------------


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil-fdi",
        description="CAN-bus HIL diagnostic gateway: multi-agent fault detection and isolation"
        " for aircraft actuation systems (Cao et al., Actuators 2022).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--config",
            type=Path,
            default=None,
            help="system configuration YAML (default: the paper preset in the package)",
        )

    p = sub.add_parser(
        "design",
        help="design and verify the residual filters",
        description="Design the residual filter of every gateway agent, verify it"
        " independently and write the design artifact.",
    )
    common(p)
    p.add_argument(
        "--method",
        choices=["discrete", "paper"],
        default="discrete",
        help="discrete: deployed design at the frame period (default); paper: Theorem 1",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="artifact path (default: artifacts/design_<method>.json)",
    )
    p.add_argument("--alpha", type=float, default=None, help="paper: α (default 0.1)")
    p.add_argument("--phi", type=float, default=None, help="paper: φ (default 5e6)")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser(
        "sweep",
        help="Theorem 1 feasibility over α and φ (Tables 1-2)",
        description="Solve Theorem 1 over a grid of α and φ and print OK/NO.",
    )
    common(p)
    p.add_argument(
        "--alphas",
        type=_floats,
        default=[0.01, 0.1, 1.0, 10.0],
        help="comma-separated α values (default 0.01,0.1,1,10)",
    )
    p.add_argument(
        "--phis",
        type=_floats,
        default=[5e2, 5e4, 5e6, 5e8],
        help="comma-separated φ values (default 5e2,5e4,5e6,5e8)",
    )
    p.add_argument(
        "--agents",
        type=lambda s: [int(v) for v in s.split(",")],
        default=None,
        help="comma-separated gateway agents (default: all)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=20.0,
        help="seconds per solver and cell before the cell counts as NO (default 20)",
    )
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "calibrate",
        help="thresholds from fault-free Monte Carlo runs",
        description="Simulate fault-free runs with random admissible commands and"
        " disturbances and set each residual's thresholds (equation 41).",
    )
    common(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario whose admissible set is used (default: the paper scenario)",
    )
    p.add_argument(
        "--design",
        type=Path,
        default=DEFAULT_DESIGN,
        help=f"design artifact (default {DEFAULT_DESIGN}; made if missing)",
    )
    p.add_argument("--runs", type=int, default=20, help="number of runs (default 20)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    p.add_argument(
        "--seed-base",
        type=int,
        default=CALIBRATION_SEED_BASE,
        help=f"first seed (default {CALIBRATION_SEED_BASE})",
    )
    p.add_argument(
        "--warmup",
        type=float,
        default=1.0,
        help="seconds ignored at the start of each run (default 1)",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=0.25,
        help="widening of the band, fraction of its half-width (default 0.25)",
    )
    p.add_argument(
        "--persistence",
        default="3/5",
        help="K/N: alarm when K of the last N cycles exceed (default 3/5)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_THRESHOLDS,
        help=f"thresholds file (default {DEFAULT_THRESHOLDS})",
    )
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "simulate",
        help="run a scenario offline and report detection",
        description="Run the scenario offline (all agents and gateways), print the"
        " detection table, validate on fresh fault-free seeds, write PNG figures"
        " and a Rerun recording.",
    )
    common(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario YAML (default: the paper's Section 5 scenario)",
    )
    p.add_argument(
        "--design",
        type=Path,
        default=DEFAULT_DESIGN,
        help=f"design artifact (default {DEFAULT_DESIGN}; made if missing)",
    )
    p.add_argument(
        "--thresholds",
        type=Path,
        default=DEFAULT_THRESHOLDS,
        help=f"thresholds file (default {DEFAULT_THRESHOLDS}; calibrated if missing)",
    )
    p.add_argument(
        "--validation-runs",
        type=int,
        default=10,
        help="fault-free runs on fresh seeds to count false alarms (default 10)",
    )
    p.add_argument(
        "--validation-seed-base",
        type=int,
        default=VALIDATION_SEED_BASE,
        help=f"first validation seed (default {VALIDATION_SEED_BASE})",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=None,
        help="where figures and the recording go (default runs/<time>-simulate)",
    )
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "evaluate",
        help="run a diagnosis quality campaign and write its report",
        description="Run a campaign file (fault kinds x sizes x seeds, every method on the"
        " same runs): in parallel on the local cores, or on a Dask cluster with --scheduler."
        " Finished work units are kept in OUT/units and not run again when the campaign is"
        " restarted. Writes OUT/report.md, OUT/summary.json and PNG figures.",
    )
    p.add_argument("campaign", type=Path, help="campaign YAML (e.g. campaigns/three.yaml)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default runs/campaign-<name>; reused to resume)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: one per core)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler address (e.g. tcp://127.0.0.1:8786): run the units there",
    )
    p.set_defaults(func=cmd_evaluate)

    from gateway.cli.hil_ import add_parsers

    add_parsers(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except GatewayError as exc:
        print(f"hil-fdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hil-fdi {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
