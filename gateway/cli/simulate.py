"""``hil-fdi simulate``: the paper's scenario offline: detection table, figures, recording."""

from __future__ import annotations

import argparse
import sys
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gateway.cli._options import add_config_argument, add_connect_argument, int_in
from gateway.cli._output import OUTCOME_HEADERS, REPORTER, outcome_rows, table
from gateway.errors import ConfigError
from gateway.sim.outcome import Outcome, alarm_series, evaluate
from gateway.store.artifacts import output_dir
from gateway.store.config import load_scenario, load_system
from gateway.workflows import (
    DEFAULT_DESIGN,
    DEFAULT_THRESHOLDS,
    VALIDATION_SEED_BASE,
    calibration_scenario,
    ensure_design,
    ensure_thresholds,
    run_simulation,
)

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_simulate(args: argparse.Namespace) -> int:
    # matplotlib and rerun are slow to import, and only this command needs them.
    from gateway.store.plots import residual_figures  # noqa: PLC0415 (matplotlib)
    from gateway.store.recording import record_simulation  # noqa: PLC0415 (rerun)

    system = load_system(args.config)
    scenario = load_scenario(args.scenario)
    out_dir = args.out_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-simulate")
    output_dir(out_dir, "output directory (--out-dir)")
    designs = ensure_design(system, args.design, REPORTER)
    thresholds = ensure_thresholds(system, designs, args.thresholds, scenario, REPORTER)

    result = run_simulation(
        system,
        designs,
        scenario,
        [scenario.seed],
        f"simulate {scenario.name}",
        reporter=REPORTER,
    )
    rows = evaluate(result, thresholds)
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
            reporter=REPORTER,
        )
        false_rows = evaluate(validation, thresholds)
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
    figures = residual_figures(result, thresholds, scenario, out_dir, alarms=alarms)
    rrd = out_dir / "simulate.rrd"
    viewer = record_simulation(
        rrd,
        f"simulate-{out_dir.name}",
        result.signals.t,
        result.positions[:, 0, :],
        result.signals.f[:, 0, :],
        {i: r[:, 0, :] for i, r in result.residuals.items()},
        dict(result.members),
        {i: g.upper for i, g in thresholds.gateways.items()},
        {i: g.lower for i, g in thresholds.gateways.items()},
        {i: a[:, 0, :].astype(np.float64) for i, a in alarms.items()},
        connect=args.connect,
        scenario_faults=scenario.faults,
    )
    print("\nfigures: " + ", ".join(str(p) for p in figures))
    print(f"recording: {rrd}  (open with: rerun {rrd})")
    if viewer is not None:
        print(f"simulate: {viewer}", file=sys.stderr)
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


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="run a scenario offline and report detection",
        description="Run the scenario offline (all agents and gateways), print the"
        " detection table, validate on fresh fault-free seeds, write PNG figures"
        " and a Rerun recording.",
    )
    add_config_argument(p)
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
        type=int_in(0),
        default=10,
        help="fault-free runs on fresh seeds to count false alarms (default 10)",
    )
    p.add_argument(
        "--validation-seed-base",
        type=int_in(0),
        default=VALIDATION_SEED_BASE,
        help=f"first validation seed (default {VALIDATION_SEED_BASE})",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=None,
        help="where figures and the recording go (default runs/<time>-simulate)",
    )
    add_connect_argument(p)
    p.set_defaults(func=_do_simulate)
