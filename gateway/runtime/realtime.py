"""What a node process asks to keep a 1 ms loop: real-time scheduling, short and rare GC pauses.

Each request says in the node's log whether it was granted; none is required (a node without
``CAP_SYS_NICE`` runs at normal priority and says so).

On a small host, do not give every node ``SCHED_FIFO``: the kernel lets real-time tasks use
``sched_rt_runtime_us`` of every ``sched_rt_period_us`` (950 ms of each second by default) and
then stops them all until the period ends, which on two busy cores shows as a stall of the whole
rig of ~45 ms once a second (``docs/timing.md``). ``hil-fdi demo --rt-priority`` gives it to the
FCC and the ECUs only.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gateway.errors import ConfigError

MIN_PRIORITY, MAX_PRIORITY = 1, 99


def set_realtime(priority: int | None) -> str:
    """Ask for ``SCHED_FIFO`` at ``priority`` (None: leave the scheduling alone); what happened,
    for the node's log."""
    if priority is None:
        return "normal scheduling (no --rt-priority)"
    if not (isinstance(priority, int) and MIN_PRIORITY <= priority <= MAX_PRIORITY):
        raise ConfigError(
            f"--rt-priority: expected an integer {MIN_PRIORITY}..{MAX_PRIORITY}, got {priority!r}"
        )
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc.strerror or exc}): normal scheduling"
    return f"SCHED_FIFO priority {priority}; {rt_budget()}"


def rt_budget() -> str:
    """The kernel's budget for real-time tasks, as it reads in /proc."""
    root = Path("/proc/sys/kernel")
    try:
        runtime = int((root / "sched_rt_runtime_us").read_text())
        period = int((root / "sched_rt_period_us").read_text())
    except (OSError, ValueError):
        return "real-time budget unknown"
    if runtime < 0:
        return "real-time budget unlimited"
    return f"real-time budget {runtime / 1e3:g} ms of every {period / 1e3:g} ms per CPU"


YOUNG_THRESHOLD = 20_000  # allocations between two collections of the young generation


@contextmanager
def no_gc_pauses() -> Iterator[None]:
    """Inside: what exists is frozen out of the collector (never scanned again) and the young
    generation is collected only every ``YOUNG_THRESHOLD`` allocations, so a collection is
    rare and short; garbage such as the traceback of a caught bad frame is still freed.
    On exit both are restored."""
    thresholds = gc.get_threshold()
    gc.collect()
    gc.freeze()
    gc.set_threshold(YOUNG_THRESHOLD, thresholds[1], thresholds[2])
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        gc.unfreeze()
