"""``hil-fdi dbc``: the bus description (DBC) of a system configuration.

The layout and its rules are in ``docs/frames.md`` ("How the bus is laid out") and
:mod:`gateway.bus.generate`; the shipped ``dbc/hil_fdi.dbc`` is this command's output for the
paper preset.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.bus.codec import CONSENSUS
from gateway.bus.generate import BITRATE, BusLayout, generate_bus, system_layout
from gateway.bus.load import DEFAULT_MAX_LOAD, FD_DATA_BITRATE, FrameFormat, plan_bus
from gateway.cli._options import add_config_argument, int_in
from gateway.cli._output import table
from gateway.store.artifacts import output_file
from gateway.store.config import load_system

if TYPE_CHECKING:
    from gateway.cli._options import Subparsers


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "dbc",
        help="the bus description (DBC) of a system configuration",
        description="Write the DBC of the system: command frames (the SYNC first, as many as"
        " the agents' commands need), a position frame per ECU, a status and a residual frame"
        " per gateway sized to the agents it monitors, FDI_Consensus when it fits one frame;"
        " node names, value tables, cycle times (GenMsgCycleTime) and the E2E layout. Made"
        " with cantools' database model and writer; prints the frames and the bus plan. Without"
        " --fd or --classic it is the description the rig's nodes make from the same --config"
        " when they are given no --dbc: classic CAN where every frame fits and the commands fit"
        " the SYNC, CAN FD otherwise.",
    )
    add_config_argument(p)
    kind = p.add_mutually_exclusive_group()
    kind.add_argument(
        "--fd",
        action="store_true",
        help="CAN FD frames (8 to 64 bytes, bit-rate switching) instead of classic 8-byte ones",
    )
    kind.add_argument(
        "--classic",
        action="store_true",
        help="classic 8-byte frames, also where the commands need more than one frame (this"
        " version's nodes read the commands of the SYNC only and refuse such a layout)",
    )
    p.add_argument(
        "--bitrate",
        type=int_in(10_000, 10_000_000),
        default=BITRATE,
        help=f"nominal (arbitration) bit rate, bit/s (default {BITRATE})",
    )
    p.add_argument(
        "--data-bitrate",
        type=int_in(10_000, 10_000_000),
        default=FD_DATA_BITRATE,
        help=f"CAN FD data-phase bit rate, bit/s (default {FD_DATA_BITRATE}; with --fd)",
    )
    p.add_argument("--out", type=Path, required=True, help="the DBC file to write")
    p.set_defaults(func=_do_dbc)


def _do_dbc(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    fd = args.fd or (not args.classic and system_layout(system).fd)
    layout = BusLayout(fd=fd, bitrate=args.bitrate, data_bitrate=args.data_bitrate)
    if not (args.fd or args.classic):
        print(
            f"layout: {'CAN FD' if fd else 'classic CAN'}, the one the rig's nodes use for this"
            " configuration (--fd or --classic for the other)"
        )
    generated = generate_bus(system, layout)
    out = output_file(args.out, "bus description")
    out.write_bytes(generated.text.encode("utf-8"))
    messages = generated.database.messages
    rows = [
        [
            m.name,
            f"0x{m.frame_id:03X}",
            m.length,
            m.senders[0],
            len(m.signals),
            m.cycle_time,
        ]
        for m in messages
    ]
    print(table(["frame", "id", "bytes", "sender", "signals", "cycle ms"], rows))
    notes = list(generated.notes)
    # the loop's frames, as the nodes' bus plan counts them (not the arbiter's)
    loop = [m for m in messages if m.name != CONSENSUS]
    plan = plan_bus(
        {m.frame_id: (m.cycle_time or 0) / 1000 for m in loop},
        0x100,
        system.frame_period,
        args.bitrate,
        formats={m.frame_id: FrameFormat(m.length, m.is_fd) for m in loop},
        data_bitrate=args.data_bitrate if fd else None,
    )
    print(f"bus plan: {plan.describe()}")
    refusal = plan.refusal(DEFAULT_MAX_LOAD)
    if refusal is not None:
        notes.append(f"{refusal}; the nodes refuse to start on it (--max-bus-load)")
    for note in notes:
        print(f"hil-fdi dbc: note: {note}", file=sys.stderr)
    print(f"wrote {out}")
    return 0
