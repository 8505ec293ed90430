"""Bus logs on disk: python-can's writers by suffix, and readers that survive bad files.

Writing (:class:`BusLogWriter`) goes through ``can.Logger`` or, with a size limit,
``can.SizedRotatingLogger``, so the formats are python-can's and every tool that reads those
reads ours: candump ``.log`` (can-utils' ``candump -L`` text), Vector ``.asc`` and ``.blf``,
and ASAM ``.mf4`` when python-can's ``mf4`` extra (asammdf) is installed.

Reading (:func:`read_log`) yields the frames in file order and tells a
:class:`gateway.logs.audit.LogAudit` what it could not read; it never raises for a bad line or
record after the file is open:

- candump ``.log`` is parsed line by line here (python-can's reader stops at the first bad
  line): a malformed line is counted and skipped; a last line without its line end was cut off
  mid-write and is counted, not replayed (it may look like a valid shorter frame).
- ``.asc`` goes through python-can's reader, after the cut-off last line is dropped the same
  way; a frame whose data is shorter than its DLC is counted and skipped; a file without its
  ``End TriggerBlock`` was not closed and is reported.
- ``.blf`` and ``.mf4`` go through python-can's readers; an exception ends the file there (what
  was read is kept). A BLF shorter than its header says, or with fewer objects, was truncated;
  one whose header was never written back was not closed. Both are reported.
"""

from __future__ import annotations

import io
import itertools
import re
from collections.abc import Generator, Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, Final

import can

from gateway.errors import ConfigError
from gateway.logs.audit import LogAudit, LogUnit

FORMATS: Final[dict[str, str]] = {
    ".log": "candump -L text (can-utils)",
    ".asc": "Vector ASC text",
    ".blf": "Vector BLF binary",
    ".mf4": "ASAM MDF 4 (needs python-can[mf4], i.e. asammdf)",
}
ROTATING: Final = frozenset({".log", ".asc", ".blf"})  # what can.SizedRotatingLogger writes


def log_format(path: Path | str) -> str:
    """The format of a log file from its suffix (``.log``, ``.asc``, ``.blf`` or ``.mf4``).

    Raises
    ------
    ConfigError
        For any other suffix (the message lists the supported ones), and for ``.mf4`` when
        asammdf is missing.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        supported = ", ".join(f"{s} ({d})" for s, d in FORMATS.items())
        raise ConfigError(
            f"{path}: expected a bus log suffix of {supported}, got {suffix or 'no suffix'!r}"
        )
    if suffix == ".mf4" and not mf4_available():
        raise ConfigError(
            f"{path}: MF4 needs asammdf: pip install 'python-can[mf4]' (or hil-fdi[mf4])"
        )
    return suffix


def mf4_available() -> bool:
    """Whether python-can can read and write MF4 here (its ``mf4`` extra is installed)."""
    from can.io import mf4  # noqa: PLC0415 (python-can imports asammdf lazily too)

    return getattr(mf4, "asammdf", None) is not None


# --- writing -----------------------------------------------------------------------------------


class BusLogWriter:
    """Writes every frame it is given to ``path``, in the format of its suffix.

    Parameters
    ----------
    path
        The log file (its directory is made). Existing files are overwritten.
    max_bytes
        Rotate when the file reaches this size (0: never). The full file is renamed
        ``<stem>_<date>T<time>_#<n><suffix>`` and a new ``path`` started (python-can's
        ``SizedRotatingLogger``); not for MF4.

    Call it with each frame; :meth:`close` (or leaving the ``with`` block) flushes and closes
    the file: binary formats are only complete after it.
    """

    def __init__(self, path: Path | str, max_bytes: int = 0) -> None:
        self.path = Path(path)
        suffix = log_format(self.path)
        if max_bytes < 0:
            raise ConfigError(f"--log-max-bytes: expected a size >= 0, got {max_bytes}")
        if max_bytes and suffix not in ROTATING:
            raise ConfigError(
                f"{self.path}: rotation (--log-max-bytes) expected a log of"
                f" {', '.join(sorted(ROTATING))}, got {suffix}"
            )
        self.rotated: list[Path] = []
        self.frames = 0
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            writer: Any
            if max_bytes:
                writer = can.SizedRotatingLogger(self.path, max_bytes=max_bytes)
                writer.namer = self._name_rotated
            else:
                writer = can.Logger(self.path)
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot write the bus log ({exc})") from exc
        self._writer: can.Listener = writer

    def _name_rotated(self, default: str | Path) -> str | Path:
        self.rotated.append(Path(default))
        return default

    def __call__(self, msg: can.Message) -> None:
        self._writer.on_message_received(msg)
        self.frames += 1

    @property
    def files(self) -> list[Path]:
        """Every file written, oldest first (the rotated ones, then ``path``)."""
        return [*self.rotated, self.path]

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.stop()

    def __enter__(self) -> BusLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open_log(path: Path | str | None, max_bytes: int = 0) -> BusLogWriter | None:
    """A writer for ``path``, or ``None`` when no log is wanted."""
    return None if path is None else BusLogWriter(path, max_bytes)


# --- reading -----------------------------------------------------------------------------------

CAN_EFF_FLAG: Final = 0x80000000
CAN_ERR_FLAG: Final = 0x20000000
_CANDUMP_LINE: Final = re.compile(
    r"\((?P<timestamp>\d+(?:\.\d*)?)\)\s+(?P<channel>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<payload>\S*)(?:\s+(?P<direction>[RT]))?"
)
_HEX_PAIRS: Final = re.compile(r"(?:[0-9A-Fa-f]{2})*")


def parse_candump_line(line: str) -> can.Message:
    """One line of ``candump -L`` (or python-can's ``.log``) as a frame.

    ``(1700000000.000100) vcan0 100#0011223344556677``, with 3 hex digits for an 11-bit id,
    8 for a 29-bit one, ``R`` (optionally with a DLC) for a remote frame, ``##<flags>`` for
    CAN FD, an error frame by its error flag, and python-can's trailing `` R``/`` T``.

    Raises
    ------
    ValueError
        Saying what was expected and what the line holds.
    """
    text = line.strip()
    match = _CANDUMP_LINE.fullmatch(text)
    if match is None:
        raise ValueError(f"expected '(<seconds>) <interface> <id>#<data>', got {text[:60]!r}")
    id_text = match["id"]
    raw_id = int(id_text, 16)
    extended = len(id_text) == 8
    payload = match["payload"]
    common: dict[str, Any] = {
        "timestamp": float(match["timestamp"]),
        "channel": match["channel"],
        "is_rx": match["direction"] != "T",
    }
    if extended and raw_id & CAN_ERR_FLAG:
        data = _hex_data(payload, 8, text)
        return can.Message(
            is_error_frame=True, arbitration_id=raw_id & 0x1FFFFFFF, data=data, **common
        )
    arbitration_id = raw_id & 0x1FFFFFFF
    if payload[:1] in ("R", "r"):
        dlc_text = payload[1:]
        if not (dlc_text == "" or (len(dlc_text) == 1 and dlc_text.isdigit())):
            raise ValueError(f"expected a remote frame 'R' or 'R<dlc>', got {payload!r}")
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_remote_frame=True,
            dlc=int(dlc_text or 0),
            **common,
        )
    if payload.startswith("#"):
        flags_text, data_text = payload[1:2], payload[2:]
        if not flags_text or flags_text not in "0123456789ABCDEFabcdef":
            raise ValueError(f"expected CAN FD flags after '##', got {payload[:3]!r}")
        flags = int(flags_text, 16)
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_fd=True,
            bitrate_switch=bool(flags & 1),
            error_state_indicator=bool(flags & 2),
            data=_hex_data(data_text, 64, text),
            **common,
        )
    data_text = payload.partition("_")[0]  # candump -8 appends '_<dlc>' for a DLC above 8
    data = _hex_data(data_text, 8, text)
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=data, **common)


def _hex_data(text: str, limit: int, line: str) -> bytes:
    if _HEX_PAIRS.fullmatch(text) is None or len(text) > 2 * limit:
        raise ValueError(f"expected up to {limit} data bytes as hex pairs, got {text!r}")
    return bytes.fromhex(text)


def read_log(path: Path | str, audit: LogAudit) -> Iterator[can.Message]:
    """The frames of a log in file order; what cannot be read goes to ``audit``.

    Raises
    ------
    ConfigError
        If the file cannot be opened, or its suffix is not a log format (see
        :func:`log_format`); nothing after that.
    """
    path = Path(path)
    suffix = log_format(path)
    if not path.is_file():
        raise ConfigError(f"{path}: expected a bus log file, found none")
    if suffix == ".log":
        return _read_candump(path, audit)
    if suffix == ".asc":
        return _read_asc(path, audit)
    return _read_binary(path, suffix, audit)


def require_frames(frames: Iterator[can.Message], audit: LogAudit) -> Iterator[can.Message]:
    """``frames`` (of :func:`read_log`), once the log is seen to hold at least one frame.

    Raises
    ------
    ConfigError
        If it holds none: the file is empty, or nothing in it could be read (not a bus log, or
        another format under this suffix); the message says which, with the first bad line.
    """
    first = next(frames, None)
    if first is None:
        bad = audit.report().bad
        why = (
            f"{bad.count} unreadable {audit.unit}s, first at {audit.unit} {bad.first}: {bad.detail}"
            if bad.count
            else "the file is empty"
        )
        raise ConfigError(f"{audit.source}: expected CAN frames, found none ({why})")
    return itertools.chain([first], frames)


def audit_for(path: Path | str, known_ids: Iterable[int]) -> LogAudit:
    """An empty audit of the log at ``path``: candump logs count lines, the others records."""
    unit: LogUnit = "line" if Path(path).suffix.lower() == ".log" else "record"
    return LogAudit.for_ids(known_ids, str(path), unit)


def _text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the bus log ({exc})") from exc


def _complete_lines(text: str) -> tuple[list[str], str | None]:
    """The lines that were written completely, and the last one if it was cut off (no end)."""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        return lines[:-1], lines[-1]
    return lines, None


def _cut_off(cut: str) -> str:
    return f"expected a complete line, got {cut[:60]!r} cut off (the file was truncated)"


def _read_candump(path: Path, audit: LogAudit) -> Iterator[can.Message]:
    lines, cut = _complete_lines(_text(path))
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            msg = parse_candump_line(line)
        except ValueError as exc:
            audit.bad(number, str(exc))
            continue
        _seen(audit, number, msg)
        yield msg
    if cut is not None:
        audit.bad(len(lines) + 1, _cut_off(cut))


def _read_asc(path: Path, audit: LogAudit) -> Iterator[can.Message]:
    lines, cut = _complete_lines(_text(path))
    closed = any(line.strip().lower() == "end triggerblock" for line in lines[-3:])
    reader = can.ASCReader(io.StringIO("".join(lines)))
    read = yield from _read_records(reader, audit)
    if cut is not None:
        audit.bad(read + 1, _cut_off(cut))
    elif not closed:
        audit.bad(read + 1, "expected 'End TriggerBlock' at the end: the log was not closed")


def _read_binary(path: Path, suffix: str, audit: LogAudit) -> Iterator[can.Message]:
    try:
        reader: Any = can.BLFReader(path) if suffix == ".blf" else can.MF4Reader(path)
    except Exception as exc:  # python-can raises several types for a file it cannot open
        audit.bad(1, f"expected a {FORMATS[suffix]} file, got one it cannot open ({exc})")
        return
    read = yield from _read_records(reader, audit)
    if suffix == ".blf":
        _check_blf(path, reader, read, audit)


def _read_records(reader: Any, audit: LogAudit) -> Generator[can.Message, None, int]:
    """Records of a python-can reader; returns how many were read."""
    number = 0
    try:
        iterator = iter(reader)
        while True:
            try:
                msg = next(iterator)
            except StopIteration:
                break
            except Exception as exc:  # a malformed record: the rest of the file is lost
                audit.bad(
                    number + 1,
                    f"expected a readable record, got {type(exc).__name__}:"
                    f" {exc}; the rest of the file is not read",
                )
                break
            number += 1
            if not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd) and (
                len(msg.data) != msg.dlc
            ):
                audit.bad(number, f"expected {msg.dlc} data bytes (the DLC), got {len(msg.data)}")
                continue
            _seen(audit, number, msg)
            yield msg
    finally:
        reader.stop()
    return number


def _check_blf(path: Path, reader: Any, read: int, audit: LogAudit) -> None:
    size = path.stat().st_size
    header_size: int = reader.file_size
    objects: int = reader.object_count
    if objects == 0 and read > 0:
        audit.bad(
            read + 1,
            "expected a closed BLF, got a header that was never written back"
            " (the writer did not stop): its object count is 0",
        )
    elif header_size > size:
        audit.bad(
            read + 1,
            f"expected {header_size} bytes (the BLF header's size), got {size}:"
            " the file was truncated",
        )
    elif read < objects:
        audit.bad(read + 1, f"expected {objects} objects (the BLF header's count), read {read}")


def _seen(audit: LogAudit, where: int, msg: can.Message) -> None:
    audit.frame(
        where,
        float(msg.timestamp),
        msg.arbitration_id,
        extended=msg.is_extended_id,
        error=msg.is_error_frame,
    )


__all__ = [
    "FORMATS",
    "BusLogWriter",
    "audit_for",
    "log_format",
    "mf4_available",
    "open_log",
    "parse_candump_line",
    "read_log",
    "require_frames",
]
