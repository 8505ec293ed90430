"""``hil-fdi monitor``: a live terminal view of the rig, from the frames on the bus (it only
listens) or from a bus log.

Drawn with rich (Textualize's ``rich``: ``Live`` redraws a table in place on a terminal and
the same objects render to plain text in a log or a test, with no event loop to run; it is
kept up to date, and already in the dependency tree of this project's tools). The state is
:class:`gateway.runtime.bus_monitor.BusMonitor`'s.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import can
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from gateway.bus.protocol import AgentState
from gateway.cli._options import (
    add_bus_arguments,
    add_config_argument,
    add_dbc_argument,
    int_in,
    number_in,
    open_bus,
)
from gateway.logs.buslog import audit_for, read_log, require_frames
from gateway.logs.replay import Pacer
from gateway.runtime.bus_monitor import BusMonitor, MonitorSnapshot
from gateway.runtime.node import Shutdown
from gateway.store.config import load_system
from gateway.workflows import hil_codec

if TYPE_CHECKING:
    import threading

    from gateway.bus.codec import FrameCodec
    from gateway.cli._options import Subparsers

STYLE = {
    AgentState.OK: "green",
    AgentState.FAULT: "bold red",
    AgentState.COMM_LOST: "grey50",
    AgentState.NOT_READY: "yellow",
    AgentState.DATA_INVALID: "magenta",
}


def render(
    snapshot: MonitorSnapshot,
    agents: Iterable[int],
    bitrate: int,
    data_bitrate: int | None = None,
) -> Group:
    """The view of one snapshot: a header line, the verdicts (gateway x agent, with how long
    each has held), the frame health per source, the newest events.

    The load is the share of bus time; on CAN FD its frames' data phases are counted at
    ``data_bitrate``, and the header names both rates."""
    agents = list(agents)
    if snapshot.sync_cycle is None or snapshot.sync_age is None:
        sync = "no SYNC yet"
    else:
        sync = f"SYNC cycle {snapshot.sync_cycle:,}, {snapshot.sync_age * 1e3:,.0f} ms ago"
    low, high = snapshot.load
    rates = f"{bitrate:,} bit/s"
    if data_bitrate is not None:
        rates = f"CAN FD at {rates}, data phase {data_bitrate:,} bit/s"
    header = Text(
        f"{sync}; {snapshot.frames_per_second:,.0f} frames/s, bus load {low:.1%}-{high:.1%}"
        f" of {rates}; foreign frames {snapshot.foreign:,}"
    )
    verdicts = Table(title="verdicts (how long held)", title_justify="left")
    verdicts.add_column("gateway")
    for j in agents:
        verdicts.add_column(f"agent {j}")
    gateways = sorted({g for g, _ in snapshot.verdicts})
    for g in gateways:
        cells: list[Text | str] = [f"gateway {g}"]
        for j in agents:
            v = snapshot.verdicts.get((g, j))
            if v is None:
                cells.append("-")
            else:
                cells.append(Text(f"{v.state.name} {v.held:,.1f} s", style=STYLE.get(v.state, "")))
        verdicts.add_row(*cells)
    health = Table(title="frames per source", title_justify="left")
    for column in ("source", "frames", "per s", "missing", "late", "CRC", "malformed"):
        health.add_column(column, justify="left" if column == "source" else "right")
    for s in snapshot.sources:
        health.add_row(
            s.name,
            f"{s.frames:,}",
            f"{s.rate:,.0f}",
            f"{s.missing:,}",
            f"{s.late:,}",
            f"{s.crc:,}",
            f"{s.malformed:,}",
        )
    events = Text("\n".join(snapshot.events) or "no verdict change yet")
    return Group(header, verdicts, health, Text("events:", style="bold"), events)


CHANGE_GAP = 0.05  # s: a verdict change is drawn at once, but not sooner than this after a draw


def _frames(
    args: argparse.Namespace, codec: FrameCodec, stop: threading.Event
) -> Iterable[can.Message | None]:
    """The frames to watch: the log's (at recorded speed with ``--realtime``) or the bus's
    (None each 50 ms the bus is quiet, so the view is still drawn), until ``stop``."""
    if args.log_file is not None:
        audit = audit_for(args.log_file, codec.frame_ids)
        frames = require_frames(read_log(args.log_file, audit), audit)
        pacer = Pacer(stop) if args.realtime else None
        for msg in frames:
            if stop.is_set():
                return
            if pacer is not None:
                pacer.wait(float(msg.timestamp))
            yield msg
        return
    bus = open_bus(args, codec)
    try:
        while not stop.is_set():
            yield bus.recv(timeout=0.05)
    finally:
        bus.shutdown()


def follow(
    frames: Iterable[can.Message | None],
    monitor: BusMonitor,
    draw: Callable[[], None],
    refresh: float,
    deadline: float = math.inf,
    *,
    on_change: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Give ``frames`` to ``monitor`` and ``draw`` the view, until the frames end or
    ``deadline`` (by ``clock``). ``on_change`` (a screen): at once, then every ``refresh``
    seconds and as soon as a verdict changed (at most every ``CHANGE_GAP``, so a burst of
    changes does not draw a view per frame); else (printed views) every ``refresh`` seconds."""
    shown = -math.inf if on_change else clock()
    drawn_changes = monitor.verdict_changes
    for msg in frames:
        if msg is not None:
            monitor.on_message(msg)
        now = clock()
        changed = on_change and monitor.verdict_changes != drawn_changes
        if now - shown >= refresh or (changed and now - shown >= CHANGE_GAP):
            shown, drawn_changes = now, monitor.verdict_changes
            draw()
        if now > deadline:
            break


def _do_monitor(args: argparse.Namespace) -> int:
    system = load_system(args.config)
    codec = hil_codec(system, args.dbc)
    bitrate = args.bitrate or 1_000_000
    monitor = BusMonitor(codec, system.frame_period, bitrate)
    console = Console(file=sys.stdout, width=args.width) if args.width else Console()
    deadline = math.inf if args.duration is None else time.monotonic() + args.duration
    live = console.is_terminal and not args.once

    def view() -> Group:
        return render(monitor.snapshot(), system.agent_ids, bitrate, codec.data_bitrate)

    with Shutdown() as stop:
        if live:
            with Live(console=console, auto_refresh=False) as screen:
                follow(
                    _frames(args, codec, stop),
                    monitor,
                    lambda: screen.update(view(), refresh=True),
                    args.refresh,
                    deadline,
                )
                screen.update(view(), refresh=True)
            return 0
        draw = (lambda: None) if args.once else (lambda: console.print(view()))
        every = math.inf if args.once else args.every
        follow(_frames(args, codec, stop), monitor, draw, every, deadline, on_change=False)
    console.print(view())
    return 0


def add_subparser(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "monitor",
        help="live terminal view of the rig from the bus (or a bus log); only listens",
        description="Show, from the frames on the bus alone, every gateway's verdict about"
        " every agent with how long it has held, the frames per source (rate, alive-counter"
        " jumps, late positions, CRC failures, malformed frames), the SYNC's cycle and age,"
        " the bus load and the newest verdict changes. It never sends. On a terminal it"
        " redraws in place; otherwise (a log, a pipe, --once) it prints the view every"
        " --every seconds and at the end.",
    )
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    p.add_argument(
        "--log-file",
        type=Path,
        default=None,
        metavar="LOG",
        help="watch a bus log (candump .log, .asc, .blf, ...) instead of a bus",
    )
    p.add_argument("--realtime", action="store_true", help="with --log-file: at the recorded speed")
    p.add_argument(
        "--once", action="store_true", help="print the view once, at the end (no redrawing)"
    )
    p.add_argument(
        "--refresh",
        type=number_in(0.0, above=True, unit="s"),
        default=0.25,
        help="seconds between two redraws on a terminal (default 0.25); a verdict change is"
        " drawn at once (at most every 0.05 s)",
    )
    p.add_argument(
        "--every",
        type=number_in(0.0, above=True, unit="s"),
        default=5.0,
        help="seconds between two views printed when not on a terminal (default 5)",
    )
    p.add_argument(
        "--duration",
        type=number_in(0.0, above=True, unit="s"),
        default=None,
        help="stop after this many seconds (default: at the log's end, or a signal)",
    )
    p.add_argument(
        "--width", type=int_in(40), default=None, help="columns to draw (default: the terminal's)"
    )
    p.set_defaults(func=_do_monitor)
