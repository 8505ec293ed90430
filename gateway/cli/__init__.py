"""``hil-fdi``: the command line of the diagnostic gateway (``python -m gateway`` is the same).

Subcommands (``hil-fdi <command> --help`` explains each):

  design     design and verify the residual filters (discrete: deployed; paper: Theorem 1)
  sweep      Theorem 1 feasibility over a grid of α and φ (the paper's Tables 1-2)
  calibrate  thresholds (41) from fault-free Monte Carlo runs
  simulate   the paper's scenario offline: detection table, PNG figures, Rerun recording
  evaluate   a diagnosis quality campaign: methods side by side, Markdown report, PNGs
  dbc        the bus description (DBC) of a system configuration
  fcc        simulated flight-control computer (sends the commands: the loop's SYNC)
  ecu        simulated actuator ECU (answers each command with its position)
  gateway    the diagnostic gateway of one agent (fault-status frames, recording)
  demo       the whole rig on the embedded bus (or one process per node on a real bus)
  replay     diagnose a recorded bus log offline, or play it onto a bus
  inject     fault injector: drop, delay, duplicate, corrupt, replace, flood frames on a bus
  arbiter    k-of-n consensus of the gateways' verdicts (FDI_Consensus frames)
  monitor    live terminal view of the rig from the bus or a bus log (only listens)
  bench      the gateway's cost per cycle and the frame rate it sustains
  soak       hours of the fault-free gateway path, every FAULT counted

One module per command, as cantools' ``subparsers``: ``add_subparser(subparsers)`` adds the
command's parser and sets its ``func`` to ``_do_<command>(args) -> int``. The options several
commands share are in :mod:`gateway.cli._options`, tables and the progress line in
:mod:`gateway.cli._output`; the work itself is done by :mod:`gateway.workflows` and the layers
below it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

from gateway import __version__
from gateway.cli import (
    arbiter,
    bench,
    calibrate,
    dbc,
    demo,
    design,
    ecu,
    evaluate,
    fcc,
    gateway,
    inject,
    monitor,
    replay,
    simulate,
    soak,
    sweep,
)
from gateway.errors import GatewayError

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


class Command(Protocol):
    """A command module."""

    def add_subparser(self, subparsers: Subparsers) -> None: ...


COMMANDS: tuple[Command, ...] = (
    design,
    sweep,
    calibrate,
    simulate,
    evaluate,
    dbc,
    fcc,
    ecu,
    gateway,
    demo,
    replay,
    inject,
    arbiter,
    monitor,
    bench,
    soak,
)
"""The commands, in the order ``hil-fdi --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil-fdi",
        description="CAN-bus HIL diagnostic gateway: multi-agent fault detection and isolation"
        " for aircraft actuation systems (Cao et al., Actuators 2022).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hil-fdi`` with ``argv`` (default: the process's arguments); the exit code.

    0: done; 1: the diagnosis failed (a fault missed, a false alarm, a node process failed);
    2: bad usage or input (``GatewayError``: configuration, artifact, synthesis, an output
    that cannot be written), said in one line on stderr, never a traceback; 130: interrupted.
    An ``OSError`` that no layer below turned into a ``GatewayError`` (a disk that fills up
    while a figure or a recording is written) is said the same way, with its path.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except GatewayError as exc:
        print(f"hil-fdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"hil-fdi {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hil-fdi {args.command}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMANDS", "build_parser", "main"]
