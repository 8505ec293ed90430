"""``hil-fdi evaluate``: a diagnosis quality campaign, methods side by side, report and PNGs."""

from __future__ import annotations

import argparse
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.campaign.load import load_campaign, resolve_system
from gateway.campaign.report import main_table, write_report
from gateway.campaign.run import run_campaign
from gateway.cli._options import int_in
from gateway.cli._output import ProgressLine
from gateway.errors import ConfigError
from gateway.store.config import load_system

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def _do_evaluate(args: argparse.Namespace) -> int:
    campaign = load_campaign(args.campaign)
    system = load_system(resolve_system(campaign, args.campaign))
    out = args.out or Path("runs") / f"campaign-{campaign.name}"
    progress = ProgressLine(f"evaluate {campaign.name}")
    started = time.perf_counter()
    client = None
    executor: Executor
    if args.scheduler:
        try:
            # Optional (the dask extra), and slow to import: only with --scheduler.
            from distributed import Client  # noqa: PLC0415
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


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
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
        type=int_in(1),
        default=None,
        help="local worker processes (default: one per core)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler address (e.g. tcp://127.0.0.1:8786): run the units there",
    )
    p.set_defaults(func=_do_evaluate)
