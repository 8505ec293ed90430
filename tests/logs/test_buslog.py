"""Bus logs: python-can's formats by suffix, rotation, robust reading, and the other tools.

Interoperability is checked with the tools themselves: a candump ``-L`` log as can-utils
writes it, a BLF written by python-can's ``can.Logger``, our logs read by ``can.LogReader``,
converted by ``python -m can.logconvert``, played by ``python -m can.player`` and decoded by
``cantools decode``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import pytest
from conftest import RecordedRun

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.cli import main
from gateway.errors import ConfigError
from gateway.logs.audit import Finding, LogAudit
from gateway.logs.buslog import (
    BusLogWriter,
    audit_for,
    log_format,
    mf4_available,
    parse_candump_line,
    read_log,
)

IDS = frozenset(FrameCodec().cycle_times())  # the loop's frames (no arbiter on the bus here)


def frames(n: int, start: float = 1_700_000_000.0) -> list[can.Message]:
    return [
        can.Message(
            timestamp=start + k * 1e-3,
            arbitration_id=(0x100, 0x111, 0x112, 0x113)[k % 4],
            data=bytes([k % 256, (k * 7) % 256, 1, 2, 3, 4, 5, 6]),
            is_extended_id=False,
        )
        for k in range(n)
    ]


def content(messages: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in messages]


def read(path: Path) -> tuple[list[can.Message], LogAudit]:
    audit = audit_for(path, IDS)
    return list(read_log(path, audit)), audit


# --- writing -------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_each_format_round_trips(tmp_path: Path, suffix: str) -> None:
    written = frames(500)
    path = tmp_path / f"bus{suffix}"
    with BusLogWriter(path) as log:
        for msg in written:
            log(msg)
    assert log.frames == 500
    got, audit = read(path)
    assert content(got) == content(written)
    assert audit.report().clean, audit.report().lines()
    # python-can's own reader reads it the same.
    assert content(list(can.LogReader(path))) == content(written)


def test_unknown_suffixes_are_refused_with_the_supported_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as exc:
        BusLogWriter(tmp_path / "bus.csv")
    message = str(exc.value)
    assert "bus.csv: expected a bus log suffix of .log (candump -L text (can-utils))" in message
    assert ".asc (Vector ASC text), .blf (Vector BLF binary), .mf4" in message
    assert message.endswith("got '.csv'")
    with pytest.raises(ConfigError, match="got 'no suffix'"):
        log_format("bus")


def test_mf4_needs_its_extra(tmp_path: Path) -> None:
    if mf4_available():
        written = frames(50)
        with BusLogWriter(tmp_path / "bus.mf4") as log:
            for msg in written:
                log(msg)
        got, _ = read(tmp_path / "bus.mf4")
        assert content(got) == content(written)
    else:
        with pytest.raises(ConfigError, match=r"MF4 needs asammdf: pip install 'python-can\[mf4"):
            BusLogWriter(tmp_path / "bus.mf4")


def test_a_size_limit_rotates_the_log(tmp_path: Path) -> None:
    written = frames(2000)
    path = tmp_path / "bus.log"
    with BusLogWriter(path, max_bytes=20_000) as log:
        for msg in written:
            log(msg)
    assert len(log.files) >= 4  # 2,000 lines of 50 bytes
    assert all(f.exists() and f.stat().st_size <= 20_100 for f in log.files)
    assert {f.name for f in tmp_path.iterdir()} == {f.name for f in log.files}
    got = [m for f in log.files for m in read(f)[0]]
    assert content(got) == content(written)
    if mf4_available():
        with pytest.raises(ConfigError, match="rotation"):
            BusLogWriter(tmp_path / "bus.mf4", max_bytes=1000)


def test_a_demo_writes_the_log_where_asked_or_not_at_all(
    recorded: RecordedRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [
        "demo",
        "--scenario",
        str(tmp_path / "s.yaml"),
        "--design",
        str(recorded.design),
        "--thresholds",
        str(recorded.thresholds),
    ]
    (tmp_path / "s.yaml").write_text("name: tiny\nduration: 0.3\nseed: 1\n")
    assert main([*args, "--out-dir", str(tmp_path / "a"), "--log", str(tmp_path / "a.blf")]) == 0
    assert main([*args, "--out-dir", str(tmp_path / "b"), "--no-log"]) == 0
    assert main([*args, "--out-dir", str(tmp_path / "c"), "--log", str(tmp_path / "c.txt")]) == 2
    captured = capsys.readouterr()
    assert "c.txt: expected a bus log suffix" in captured.err
    got, audit = read(tmp_path / "a.blf")
    assert audit.report().clean
    assert sum(m.arbitration_id == 0x100 for m in got) == 300
    assert not (tmp_path / "b" / "bus.log").exists()


# --- reading -------------------------------------------------------------------------------------

CANDUMP = """\
(1700000000.000000) vcan0 100#5D0000AFC19DD81D
(1700000000.000120) vcan0 111#5800000000000000
(1700000000.000240) vcan0 18DAF110#0322F190
(1700000000.000360) vcan0 7DF#R
(1700000000.000480) vcan0 123##1001122
(1700000000.000600) vcan0 20000080#0000000000000000
(1700000000.000720) can1 112#F700000000000000 T
"""


def test_candump_lines_as_can_utils_writes_them(tmp_path: Path) -> None:
    path = tmp_path / "candump.log"
    path.write_text(CANDUMP)
    got, audit = read(path)
    assert [m.arbitration_id for m in got] == [0x100, 0x111, 0x18DAF110, 0x7DF, 0x123, 0x80, 0x112]
    assert got[0].data == bytes.fromhex("5D0000AFC19DD81D") and got[0].channel == "vcan0"
    assert got[2].is_extended_id and got[2].dlc == 4
    assert got[3].is_remote_frame
    assert got[4].is_fd and got[4].bitrate_switch and got[4].data == bytes.fromhex("001122")
    assert got[5].is_error_frame
    assert not got[6].is_rx and got[6].channel == "can1"
    report = audit.report()
    assert report.foreign == Finding(
        3, 3, "expected an id of the DBC, got 0x18DAF110 (29-bit)"
    )  # and the OBD request, the error frame
    assert report.bad.count == 0 and report.reversals.count == 0


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("garbage", "expected '(<seconds>) <interface> <id>#<data>', got 'garbage'"),
        ("(1.0) vcan0 1234#00", "expected '(<seconds>) <interface> <id>#<data>'"),
        ("(1.0) vcan0 100#001", "expected up to 8 data bytes as hex pairs, got '001'"),
        ("(1.0) vcan0 100#" + "00" * 9, "expected up to 8 data bytes as hex pairs"),
        ("(1.0) vcan0 100#RX", "expected a remote frame 'R' or 'R<dlc>', got 'RX'"),
    ],
)
def test_malformed_candump_lines_say_what_was_expected(line: str, expected: str) -> None:
    with pytest.raises(ValueError, match="expected") as exc:
        parse_candump_line(line)
    assert expected in str(exc.value)


def test_a_bad_line_is_counted_and_reading_carries_on(tmp_path: Path) -> None:
    lines = CANDUMP.splitlines(keepends=True)
    path = tmp_path / "bad.log"
    path.write_text("".join([*lines[:2], "(1700000000.0002) vcan0 100#zz\n", *lines[2:]]))
    got, audit = read(path)
    assert len(got) == 7
    assert audit.report().bad == Finding(1, 3, "expected up to 8 data bytes as hex pairs, got 'zz'")
    # python-can's reader stops at the same line.
    with pytest.raises(ValueError):
        list(can.LogReader(path))


def test_truncated_asc_drops_the_cut_line(tmp_path: Path) -> None:
    written = frames(300)
    path = tmp_path / "bus.asc"
    with BusLogWriter(path) as log:
        for msg in written:
            log(msg)
    text = path.read_text()
    cut = tmp_path / "cut.asc"
    cut.write_text(text[: text.index(" 0.150000 1 ") + 40])  # inside the data bytes
    got, audit = read(cut)
    assert content(got) == content(written[:150])  # python-can's reader would add a bad frame
    report = audit.report()
    assert report.bad.count == 1 and report.bad.first == 151
    assert "cut off (the file was truncated)" in report.bad.detail


def test_a_blf_never_closed_is_reported(tmp_path: Path) -> None:
    written = frames(3000)
    path = tmp_path / "open.blf"
    writer = can.BLFWriter(path)
    for msg in written:
        writer.on_message_received(msg)
    writer.file.flush()  # what a killed process leaves: containers, no final header
    snapshot = path.read_bytes()
    writer.stop()
    open_blf = tmp_path / "killed.blf"
    open_blf.write_bytes(snapshot)
    got, audit = read(open_blf)
    assert 0 < len(got) <= 3000
    assert content(got) == content(written[: len(got)])
    assert "header that was never written back" in audit.report().bad.detail


def test_timestamps_going_backwards_or_repeating_are_reported() -> None:
    audit = LogAudit.for_ids(IDS, "x.log", "line")
    for where, t in enumerate([1.0, 1.1, 1.1, 1.05, 1.2, 1.0], start=1):
        audit.frame(where, t, 0x100)
    report = audit.report()
    assert report.frames == 6
    assert report.duplicates == Finding(1, 3, "timestamp 1.100000 again")
    assert report.reversals == Finding(2, 4, "timestamp 1.050000 after 1.100000")
    assert report.lines()[0].startswith("x.log: 2 timestamps going backwards; first at line 4")


# --- other tools on our logs, our replay on theirs -----------------------------------------------


def test_python_can_reads_converts_and_plays_our_log(recorded: RecordedRun, tmp_path: Path) -> None:
    ours = list(can.LogReader(recorded.log))
    assert len(ours) > 18_000 and {m.arbitration_id for m in ours} == set(IDS)
    head = tmp_path / "head.log"
    head.write_text("".join(recorded.log.read_text().splitlines(keepends=True)[:400]))
    converted = tmp_path / "head.asc"
    done = subprocess.run(
        [sys.executable, "-m", "can.logconvert", str(head), str(converted)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert content(list(can.LogReader(converted))) == content(list(can.LogReader(head)))
    played = subprocess.run(
        [sys.executable, "-m", "can.player", "-i", "virtual", "-c", "player", str(head)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert played.returncode == 0, played.stderr


def test_cantools_decodes_our_candump_log_with_the_dbc(recorded: RecordedRun) -> None:
    head = "".join(recorded.log.read_text().splitlines(keepends=True)[:2000])
    done = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(default_dbc_path())],
        input=head,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    out = done.stdout
    for name in (
        "FCC_Command(",
        "ECU_Position_1(",
        "GW_Status_3(",
        "GW_Residual_2(",
        "Cycle:",
        "U1:",
        "Position:",
        "State_A1: NOT_READY",
    ):
        assert name in out, name
    assert out.count(" R ::\n") == 2000  # every line decoded


def _status(path: Path) -> list[tuple[int, bytes]]:
    return [
        (m.arbitration_id, bytes(m.data))
        for m in can.LogReader(path)
        if m.arbitration_id in (0x121, 0x122, 0x123)
    ]


@pytest.mark.parametrize("writer", ["candump -L", "can.Logger BLF"])
def test_logs_of_other_tools_replay_to_the_live_verdicts(
    recorded: RecordedRun, tmp_path: Path, writer: str, capsys: pytest.CaptureFixture[str]
) -> None:
    messages = list(can.LogReader(recorded.log))
    if writer == "candump -L":
        # As can-utils' candump -L writes it (no direction field), written here by hand.
        path = tmp_path / "candump-2024-01-01_000000.log"
        path.write_text(
            "".join(
                f"({m.timestamp:.6f}) vcan0 {m.arbitration_id:03X}#{m.data.hex().upper()}\n"
                for m in messages
            )
        )
    else:
        path = tmp_path / "python-can.blf"
        with can.Logger(path) as logger:
            for m in messages:
                logger.on_message_received(m)
    out = tmp_path / "replay.log"
    code = main(
        [
            "replay",
            str(path),
            "--design",
            str(recorded.design),
            "--thresholds",
            str(recorded.thresholds),
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "no problem found" in text
    live = [
        (i, d)
        for i, d in ((m.arbitration_id, bytes(m.data)) for m in messages)
        if i in (0x121, 0x122, 0x123)
    ]
    replayed = _status(out)
    for fid in (0x121, 0x122, 0x123):
        assert [d for i, d in replayed if i == fid] == [d for i, d in live if i == fid]
