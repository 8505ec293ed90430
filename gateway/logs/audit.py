"""What is wrong with a recorded bus log, counted while it is read (sans I/O).

A replay never stops for a bad log: the reader (:mod:`gateway.logs.buslog`) tells a
:class:`LogAudit` about every frame and every line or record it could not read, and the
replay carries on with what it read. The :class:`ReplayReport` says how many of each problem
there were and where the first one is (line number in a text log, record number in a binary
one), so the file can be looked at.

Frames are always fed to the gateways in file order, whatever their timestamps say: that is
the order a node on the bus received them. Timestamps that go backwards or repeat are only
reported.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

LogUnit = Literal["line", "record"]


@dataclass(frozen=True, slots=True)
class Finding:
    """How often one problem occurred in a log, and its first occurrence.

    Attributes
    ----------
    count
        Occurrences.
    first
        Line (text logs) or record (binary logs) number of the first, counted from 1.
    detail
        What the first one was: the expected and the seen value.
    """

    count: int = 0
    first: int | None = None
    detail: str = ""

    def __post_init__(self) -> None:
        if self.count < 0 or (self.count > 0) != (self.first is not None):
            raise ValueError(
                f"Finding: expected a first occurrence exactly when count > 0,"
                f" got count={self.count}, first={self.first}"
            )


@dataclass(frozen=True, slots=True)
class ReplayReport:
    """The state of a log as a replay read it.

    Attributes
    ----------
    source
        The log file.
    unit
        ``"line"`` or ``"record"``: what :attr:`Finding.first` counts.
    frames
        Frames read and fed to the gateways.
    foreign
        Frames whose id is not in the DBC (other traffic on the same bus, error frames, 29-bit
        ids): fed like every frame (a live gateway sees them too), and ignored by the gateways.
    bad
        Lines or records that could not be read (malformed, truncated): not fed.
    reversals
        Frames whose timestamp is earlier than the previous frame's.
    duplicates
        Frames whose timestamp equals the previous frame's.
    """

    source: str
    unit: LogUnit
    frames: int
    foreign: Finding
    bad: Finding
    reversals: Finding
    duplicates: Finding

    @property
    def clean(self) -> bool:
        findings = (self.foreign, self.bad, self.reversals, self.duplicates)
        return all(f.count == 0 for f in findings)

    def lines(self) -> list[str]:
        """One line per problem found (none for a clean log)."""
        out = []
        for name, finding in (
            ("unreadable (not replayed)", self.bad),
            ("frames with ids not in the DBC", self.foreign),
            ("timestamps going backwards", self.reversals),
            ("timestamps repeating the previous one", self.duplicates),
        ):
            if finding.count:
                out.append(
                    f"{self.source}: {finding.count} {name}; first at {self.unit}"
                    f" {finding.first}: {finding.detail}"
                )
        return out


@dataclass
class _Tally:
    count: int = 0
    first: int | None = None
    detail: str = ""

    def add(self, where: int, detail: str) -> None:
        if self.first is None or where < self.first:  # a reader may report the end first
            self.first, self.detail = where, detail
        self.count += 1

    def finding(self) -> Finding:
        return Finding(self.count, self.first, self.detail)


@dataclass
class LogAudit:
    """Counts what is wrong with a log as its frames are read.

    Parameters
    ----------
    known_ids
        The 11-bit ids of the DBC: any other frame is foreign traffic.
    source
        Name of the log (for the report).
    unit
        What the reader counts: text ``"line"`` s or binary ``"record"`` s.
    """

    known_ids: frozenset[int]
    source: str = "log"
    unit: LogUnit = "line"
    frames: int = 0
    _foreign: _Tally = field(default_factory=_Tally)
    _bad: _Tally = field(default_factory=_Tally)
    _reversals: _Tally = field(default_factory=_Tally)
    _duplicates: _Tally = field(default_factory=_Tally)
    _last: float | None = None

    @classmethod
    def for_ids(cls, known_ids: Iterable[int], source: str, unit: LogUnit) -> LogAudit:
        return cls(frozenset(known_ids), source, unit)

    def frame(
        self,
        where: int,
        timestamp: float,
        arbitration_id: int,
        *,
        extended: bool = False,
        error: bool = False,
    ) -> None:
        """A frame was read at line or record ``where``."""
        self.frames += 1
        if error:
            self._foreign.add(where, "an error frame")
        elif extended or arbitration_id not in self.known_ids:
            shown = f"0x{arbitration_id:08X} (29-bit)" if extended else f"0x{arbitration_id:03X}"
            self._foreign.add(where, f"expected an id of the DBC, got {shown}")
        if self._last is not None:
            if timestamp < self._last:
                self._reversals.add(where, f"timestamp {timestamp:.6f} after {self._last:.6f}")
            elif timestamp == self._last:
                self._duplicates.add(where, f"timestamp {timestamp:.6f} again")
        self._last = timestamp

    def bad(self, where: int, detail: str) -> None:
        """Line or record ``where`` could not be read (``detail``: expected and seen)."""
        self._bad.add(where, detail)

    def report(self) -> ReplayReport:
        return ReplayReport(
            self.source,
            self.unit,
            self.frames,
            self._foreign.finding(),
            self._bad.finding(),
            self._reversals.finding(),
            self._duplicates.finding(),
        )


__all__ = ["Finding", "LogAudit", "LogUnit", "ReplayReport"]
