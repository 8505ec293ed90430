"""A live progress line on stderr (a bar on a terminal, sparse lines in a log)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressLine:
    """``update(done, total)`` redraws ``label [#####.....] 50% 1.2 s`` in place on a TTY; in
    a log (CI) it writes a line at every 10 % so the log stays readable."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.started = time.perf_counter()
        self._last_decile = -1

    def update(self, done: int, total: int, note: str = "") -> None:
        fraction = done / total if total else 1.0
        elapsed = time.perf_counter() - self.started
        if self.tty:
            width = 30
            bar = "#" * int(width * fraction) + "." * (width - int(width * fraction))
            self.stream.write(
                f"\r{self.label} [{bar}] {fraction:4.0%} {elapsed:6.1f} s {note}"[:120].ljust(80)
            )
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()
            return
        decile = int(fraction * 10)
        if decile != self._last_decile:
            self._last_decile = decile
            self.stream.write(f"{self.label}: {fraction:4.0%} ({elapsed:.1f} s) {note}\n")
            self.stream.flush()

    def message(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r" + f"{self.label}: {text}"[:120].ljust(80))
        else:
            self.stream.write(f"{self.label}: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
