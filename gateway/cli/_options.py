"""Options several commands share, and what they open: the system configuration, the CAN bus,
the bus log.

Buses are created here only: ``--interface/--channel/--bitrate`` or, when they are omitted,
python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE``/``CAN_CHANNEL``).
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import can

from gateway.bus.codec import FrameCodec
from gateway.bus.load import CLASSIC_MAX_BITRATE, DEFAULT_MAX_LOAD, BusPlan, plan_bus
from gateway.errors import ConfigError
from gateway.fdi.monitor import MonitorConfig
from gateway.logs.buslog import FORMATS, BusLogWriter, open_log
from gateway.runtime.node import Served, Shutdown, run_node
from gateway.runtime.realtime import no_gc_pauses, set_realtime
from gateway.workflows import DEMO_SCENARIO, hil_codec

if TYPE_CHECKING:
    from gateway.model.system import SystemConfig

    Subparsers: TypeAlias = argparse._SubParsersAction[argparse.ArgumentParser]
    """What each command module's ``add_subparser`` adds its parser to."""


def add_config_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="system configuration YAML (default: the paper preset in the package)",
    )


def add_dbc_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--dbc",
        type=Path,
        default=None,
        help="the bus description (DBC) to run on (default: the one made from --config, as"
        " hil-fdi dbc writes it: dbc/hil_fdi.dbc for the paper preset, CAN FD for systems"
        " whose commands do not fit one classic frame)",
    )


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("CAN bus (python-can; omitted: its config file / CAN_* variables)")
    g.add_argument("--interface", default=None, help="python-can interface, e.g. socketcan, pcan")
    g.add_argument("--channel", default=None, help="channel, e.g. vcan0, can0, PCAN_USBBUS1")
    g.add_argument("--bitrate", type=int_in(1), default=None, help="bit rate, e.g. 1000000")


def add_bus_plan_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--max-bus-load",
        type=number_in(0.0, 100.0, above=True, unit="%"),
        default=DEFAULT_MAX_LOAD * 100,
        help="refuse to start when the loop's periodic frames, at the configuration's frame"
        " period and --bitrate (none given: 1 Mbit/s), would load the bus beyond this many"
        f" percent with worst-case stuffing (default {DEFAULT_MAX_LOAD * 100:g})",
    )


def planned_codec(args: argparse.Namespace, system: SystemConfig) -> tuple[FrameCodec, BusPlan]:
    """The rig's codec (:func:`hil_codec`) and its bus plan at ``--bitrate``; refuses, before
    any node starts, a plan over ``--max-bus-load``, saying what would fit."""
    codec = hil_codec(system, args.dbc)
    bitrate = args.bitrate or CLASSIC_MAX_BITRATE
    plan = plan_bus(
        codec.cycle_times(),
        codec.frame_id("command"),
        system.frame_period,
        bitrate,
        formats=codec.frame_formats(),
        data_bitrate=codec.data_bitrate,
    )
    refusal = plan.refusal(args.max_bus_load / 100)
    if refusal is not None:
        assumed = "" if args.bitrate else " (no --bitrate given: 1 Mbit/s assumed)"
        raise ConfigError(f"{refusal}; --max-bus-load sets the limit{assumed}")
    return codec, plan


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a simulated node (fcc, ecu): configuration, bus, its plan, scenario."""
    add_config_argument(p)
    add_dbc_argument(p)
    add_bus_arguments(p)
    add_bus_plan_argument(p)
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help=f"scenario YAML (default: gateway/presets/{DEMO_SCENARIO})",
    )


def add_log_arguments(p: argparse.ArgumentParser, default: str | None = None) -> None:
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
        type=int_in(0),
        default=0,
        help="rotate the log when it reaches this size (default 0: never; not for .mf4)",
    )


def open_bus(args: argparse.Namespace, codec: FrameCodec) -> can.BusABC:
    """The bus of ``--interface/--channel/--bitrate``, opened for CAN FD when the codec's bus
    description has FD frames (with its data-phase bit rate when a bit rate is given)."""
    kwargs: dict[str, Any] = {}
    if args.interface:
        kwargs["interface"] = args.interface
    if args.channel:
        kwargs["channel"] = args.channel
    if args.bitrate:
        kwargs["bitrate"] = args.bitrate
    if any(form.fd for form in codec.frame_formats().values()):
        kwargs["fd"] = True
        if args.bitrate and codec.data_bitrate:
            kwargs["data_bitrate"] = codec.data_bitrate
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, NotImplementedError) as exc:
        raise ConfigError(
            f"cannot open the CAN bus {kwargs or '(python-can defaults)'}: {exc}"
        ) from exc
    enlarge_receive_buffer(bus)
    return bus


RECEIVE_BUFFER = 64 * 1024 * 1024  # bytes asked for a node's socket (Linux grants twice that)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux: past rmem_max, CAP_NET_ADMIN


def _socket_of(bus: can.BusABC) -> socket.socket | None:
    """A duplicate of the bus's socket (close it after use), None where the bus has none."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        return socket.socket(fileno=os.dup(fd))
    except OSError:
        return None


def enlarge_receive_buffer(bus: can.BusABC, size: int = RECEIVE_BUFFER) -> int | None:
    """Ask for a large kernel receive buffer on a socket-based bus (socketcan, udp_multicast),
    so that a node the scheduler holds back finds its frames queued rather than dropped.

    The kernel's default, ~200 KiB, holds ~250 frames (each queued frame costs ~830 bytes of
    the buffer): 55 ms of this bus at 4,600 frames/s. 64 MiB asked (Linux grants twice that,
    128 MiB) hold ~161,000 frames, 35 s of it: a gateway that falls that far behind on a busy
    host still gets every frame, late (its status frames say which cycle they judge). Memory
    is only taken while frames wait. As root (``CAP_NET_ADMIN``) the size is forced past
    ``net.core.rmem_max``; otherwise the kernel caps it there. Returns the size granted, None
    where the bus has no socket."""
    sock = _socket_of(bus)
    if sock is None:
        return None
    try:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size)
        except OSError:  # no CAP_NET_ADMIN: as much as rmem_max allows
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        granted: int = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    except OSError:
        return None
    finally:
        sock.close()
    return granted


QUEUED_FRAME_BYTES = 832  # what one queued udp_multicast frame takes of the buffer (measured)


def receive_buffer(bus: can.BusABC) -> str:
    """The bus's kernel receive buffer, as a node's log says it."""
    sock = _socket_of(bus)
    if sock is None:
        return "no kernel receive buffer (the bus has no socket)"
    try:
        size: int = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    except OSError as exc:
        return f"kernel receive buffer unknown ({exc.strerror or exc})"
    finally:
        sock.close()
    return f"kernel receive buffer {size / 2**20:.1f} MiB (~{size // QUEUED_FRAME_BYTES:,} frames)"


def open_log_and_bus(
    args: argparse.Namespace, codec: FrameCodec
) -> tuple[BusLogWriter | None, can.BusABC]:
    """The node's ``--log`` (if any) and its bus (:func:`open_bus`); the log is closed again
    if the bus fails."""
    log = open_log(args.log, args.log_max_bytes)
    try:
        return log, open_bus(args, codec)
    except ConfigError:
        if log is not None:
            log.close()
        raise


def close_log(log: BusLogWriter | None, name: str = "") -> None:
    """Close a node's ``--log`` and say on stderr what it holds."""
    if log is None:
        return
    log.close()
    rotated = f", rotated into {len(log.files)} files" if log.rotated else ""
    print(f"{name or 'bus log'}: {log.frames} frames in {log.path}{rotated}", file=sys.stderr)


def add_monitor_arguments(p: argparse.ArgumentParser, *, replay: bool = False) -> None:
    """The gateway's deadlines and start-up warm-up (``docs/timing.md``)."""
    same = " (as the gateway that ran live used)" if replay else ""
    g = p.add_argument_group("deadlines, warm-up and fault confirmation" + same)
    g.add_argument(
        "--deadline-cycles",
        type=int_in(1),
        default=2,
        help="a position frame must arrive before the SYNC this many cycles later (default 2)",
    )
    g.add_argument(
        "--deadline-ms",
        type=ms_type(zero=False),
        default=None,
        help="... and within this many ms of its SYNC, on the frames' timestamps"
        " (default: deadline-cycles frame periods)",
    )
    g.add_argument(
        "--warmup-cycles",
        type=int_in(0),
        default=200,
        help="NOT_READY for at least this many cycles after the gateway starts (default 200);"
        " after a gap, and when it joins a running loop, the recovery bound decides",
    )
    g.add_argument(
        "--heal-ms",
        type=ms_type(zero=True),
        default=1000.0,
        help="a confirmed FAULT is reported until the per-cycle decision has passed this long"
        " on evaluated cycles (default 1000; 0: report the per-cycle decision itself, which"
        " flickers on a jam); GW_Status TestFailed carries the per-cycle decision",
    )


def ms_type(*, zero: bool) -> Callable[[str], float]:
    """An argparse type: a finite number of ms, > 0 (or >= 0 when ``zero``), else a usage
    error that says so."""
    return number_in(0.0, above=not zero, unit="ms")


def number_in(
    low: float, high: float = math.inf, *, above: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """An argparse type: a finite number ``>= low`` (``> low`` when ``above``) and ``<= high``,
    else a usage error that says so (NaN and infinities are refused)."""
    of = f" of {unit}" if unit else ""
    if math.isinf(high):
        bound = f"{'>' if above else '>='} {low:g}"
    else:
        bound = f"in {'(' if above else '['}{low:g}, {high:g}]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (
            math.isfinite(value) and (value > low if above else value >= low) and value <= high
        ):
            raise argparse.ArgumentTypeError(f"expected a number{of} {bound}, got {text!r}")
        return value

    return parse


def positive_numbers(example: str) -> Callable[[str], list[float]]:
    """An argparse type: comma-separated finite numbers > 0, at least one (``example`` shows
    one in the usage error, e.g. ``"0.01,0.1"``)."""

    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            values = []
        if not values or not all(math.isfinite(v) and v > 0 for v in values):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated numbers > 0, e.g. {example}, got {text!r}"
            )
        return values

    return parse


def int_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer ``low..high`` (``high`` None: ``>= low``), else a usage
    error that says so."""
    expected = f"an integer {low}..{high}" if high is not None else f"an integer >= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not (low <= value and (high is None or value <= high)):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


def monitor_config(args: argparse.Namespace, frame_period: float) -> MonitorConfig:
    """The :class:`MonitorConfig` of the options of :func:`add_monitor_arguments`."""
    ms = args.deadline_ms
    seconds = ms / 1e3 if ms is not None else args.deadline_cycles * frame_period
    return MonitorConfig(args.deadline_cycles, args.warmup_cycles, seconds, args.heal_ms / 1e3)


def add_connect_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="also stream the recording to a running Rerun viewer, 10 times a second, e.g."
        " rerun+http://127.0.0.1:9876/proxy (a viewer that is not there costs the loop at most"
        " 10 ms a push and the shutdown a few seconds; the files are complete all the same)",
    )


def add_idle_timeout_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--idle-timeout",
        type=number_in(0.0, above=True, unit="s"),
        default=None,
        help="exit this many seconds after the last frame the node acts on (SYNC, positions,"
        " status frames for the arbiter);"
        " before the first one the node waits as long as it takes, as nodes start before the"
        " FCC (default: run until a signal)",
    )


def add_realtime_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt-priority",
        type=int_in(1, 99),
        default=None,
        metavar="1..99",
        help="run the loop at SCHED_FIFO with this priority (needs CAP_SYS_NICE; the log says"
        " when it was refused); the garbage collector is paused inside the loop either way",
    )


def serve(
    name: str,
    bus: can.BusABC,
    node: Served,
    args: argparse.Namespace,
    frame_period: float,
    log: BusLogWriter | None,
    nap: float = 0.0,
) -> None:
    """Run one node's loop until a signal or its idle timeout: real-time scheduling as asked
    (``--rt-priority``, said on stderr), the collector paused, SIGINT/SIGTERM a clean stop."""
    with Shutdown() as stop:
        print(f"{name}: {set_realtime(args.rt_priority)}", file=sys.stderr, flush=True)
        print(
            f"{name}: listening on {bus.channel_info}, {receive_buffer(bus)}",
            file=sys.stderr,
            flush=True,
        )
        wall, cpu = time.monotonic(), time.process_time()
        try:
            with no_gc_pauses():
                run_node(
                    bus,
                    node,
                    stop,
                    idle_timeout=args.idle_timeout,
                    period=frame_period,
                    log=log,
                    nap=nap,
                )
        finally:
            cpu, wall = time.process_time() - cpu, time.monotonic() - wall
            print(cpu_line(name, cpu, wall), file=sys.stderr)


def cpu_line(name: str, cpu: float, wall: float) -> str:
    """What a node's loop cost the host: a rig that needs more than its cores falls behind."""
    share = f" ({100 * cpu / wall:.0f} % of one core)" if wall > 0 else ""
    return f"{name}: loop CPU {cpu:.2f} s in {wall:.2f} s{share}"
