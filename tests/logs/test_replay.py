"""Record and replay: a demo run's bus log replayed offline gives the live verdicts.

Verdicts are compared from the files: the GW_Status frames of the live log and of the replay's
output log, read with python-can's own reader and decoded with cantools, never from the
gateways' internals.
"""

from __future__ import annotations

import itertools
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import can
import cantools
import pytest
from conftest import RecordedRun
from rerun.chunk import RrdReader

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.cli import main
from gateway.fdi.thresholds import Thresholds
from gateway.logs.buslog import BusLogWriter, audit_for, read_log
from gateway.logs.replay import Pacer, gateway_inputs, play_to_bus, replay
from gateway.model.system import SystemConfig
from gateway.runtime.node import run_node
from gateway.runtime.rig import make_gateway_node
from gateway.synthesis.design import FilterDesign

STATUS_IDS = (0x121, 0x122, 0x123)
STATE = {0: "OK", 1: "FAULT", 2: "COMM_LOST", 3: "NOT_READY", 4: "DATA_INVALID", 7: "-"}
DB = cantools.database.load_file(str(default_dbc_path()), strict=True)


def status_frames(path: Path) -> dict[int, list[bytes]]:
    """The data of every GW_Status frame in a log, per id, in file order (python-can's reader)."""
    out: dict[int, list[bytes]] = {i: [] for i in STATUS_IDS}
    for msg in can.LogReader(path):
        if msg.arbitration_id in out:
            out[msg.arbitration_id].append(bytes(msg.data))
    return out


def transitions(frames: Sequence[bytes], gateway: int) -> dict[int, list[tuple[int, str]]]:
    """(cycle, state) at each change of gateway's verdict about each agent (cantools)."""
    message = DB.get_message_by_name(f"GW_Status_{gateway}")
    out: dict[int, list[tuple[int, str]]] = {a: [] for a in (1, 2, 3)}
    base = last = 0
    for data in frames:
        signals = message.decode(data, decode_choices=False)
        cycle = base + int(signals["Cycle"])
        if cycle < last:
            base += 4096
            cycle += 4096
        last = cycle
        for agent, changes in out.items():
            state = STATE[int(signals[f"State_A{agent}"])]
            if not changes or changes[-1][1] != state:
                changes.append((cycle, state))
    return out


def faults(path: Path) -> set[tuple[int, int, int]]:
    """(gateway, agent, cycle) of every change to FAULT in a log's status frames."""
    found = set()
    for fid, frames in status_frames(path).items():
        gateway = fid - 0x120
        for agent, changes in transitions(frames, gateway).items():
            found |= {(gateway, agent, c) for c, s in changes if s == "FAULT"}
    return found


def replay_argv(recorded: RecordedRun, log: Path, out: Path) -> list[str]:
    """``hil-fdi replay`` of ``log`` with the recording's design and thresholds."""
    design, thresholds = str(recorded.design), str(recorded.thresholds)
    return ["replay", str(log), "--design", design, "--thresholds", thresholds, "--out", str(out)]


def run_replay(
    recorded: RecordedRun, log: Path, out: Path, capsys: pytest.CaptureFixture[str], *extra: str
) -> str:
    code = main([*replay_argv(recorded, log, out), *extra])
    text = capsys.readouterr().out
    assert code == 0, text
    return text


@pytest.fixture(scope="module")
def clean(recorded: RecordedRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The replay output log of the clean recording."""
    out = tmp_path_factory.mktemp("clean") / "replay.log"
    assert main(replay_argv(recorded, recorded.log, out)) == 0
    return out


def test_replayed_status_frames_equal_the_live_ones_cycle_for_cycle(
    recorded: RecordedRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert "bus log: " in recorded.stdout and str(recorded.log) in recorded.stdout
    out = tmp_path / "replay.log"
    text = run_replay(
        recorded,
        recorded.log,
        out,
        capsys,
        "--record",
        str(tmp_path / "rrd"),
        "--scenario",
        str(recorded.scenario),
    )
    live = status_frames(recorded.log)
    replayed = status_frames(out)
    for fid in STATUS_IDS:
        assert len(live[fid]) >= 400  # every 10 cycles over 4,000 cycles, plus changes
        assert replayed[fid] == live[fid]  # ids, data bytes (CRC, alive, cycle, states), order
    # Not vacuous: both faults are in those frames, detected within 20 ms, nothing before.
    found = faults(out)
    for gateway in (1, 2, 3):
        first = {
            a: min((c for g, a2, c in found if g == gateway and a2 == a), default=None)
            for a in (1, 2, 3)
        }
        assert first[1] is not None and 2000 <= first[1] < 2020
        assert first[3] is not None and 3200 <= first[3] < 3220
        assert first[2] is None
    assert "no problem found" in text
    assert "every fault detected and isolated" in text
    assert "FAULT at" in text  # the per-gateway transitions table
    for i in (1, 2, 3):
        reader = RrdReader(tmp_path / "rrd" / f"gateway_{i}.rrd")
        rows = sum(
            chunk.num_rows
            for chunk in reader.stream()
            if chunk.entity_path == f"/agent_{i}/residual" and not chunk.is_static
        )
        assert rows == 4000
    # With --scenario, the fault onsets beside them, as events of the same recording.
    reader = RrdReader(tmp_path / "rrd" / "scenario.rrd")
    assert [r.recording_id for r in reader.recordings()] == [f"hil-fdi-replay-{recorded.log.stem}"]
    assert {str(c.entity_path) for c in reader.stream()} >= {"/events/scenario"}


def test_a_replay_can_use_other_thresholds(
    recorded: RecordedRun,
    thresholds: Thresholds,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import dataclasses

    from gateway.store.artifacts import save_thresholds

    # Thresholds 100x wider than calibrated: the 0.3 faults no longer reach them.
    wide = dataclasses.replace(
        thresholds,
        gateways={
            i: dataclasses.replace(t, upper=t.upper * 100, lower=t.lower * 100)
            for i, t in thresholds.gateways.items()
        },
    )
    path = tmp_path / "wide.json"
    save_thresholds(path, wide)
    out = tmp_path / "wide.log"
    code = main(
        [
            "replay",
            str(recorded.log),
            "--design",
            str(recorded.design),
            "--thresholds",
            str(path),
            "--out",
            str(out),
            "--agent",
            "1",
        ]
    )
    capsys.readouterr()
    assert code == 0
    assert faults(out) == set()
    assert status_frames(out)[0x122] == []  # --agent 1 only


def test_a_jittered_run_replays_to_its_live_verdicts(
    recorded: RecordedRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The recorded scenario again, with position frames delayed by up to 5 cycles and dropped
    # (far more often than the demo's 0.05:5 and 0.001, so that a 4 s run has many of each).
    out_dir = tmp_path / "demo"
    argv = ["demo", "--scenario", str(recorded.scenario), "--design", str(recorded.design)]
    argv += ["--thresholds", str(recorded.thresholds), "--out-dir", str(out_dir)]
    code = main([*argv, "--jitter", "0.2:5", "--drop", "0.01", "--jitter-seed", "7"])
    text = capsys.readouterr().out
    log = out_dir / "bus.log"
    assert code in (0, 1), text  # the verdicts are whatever they are; they must replay
    line = next(x for x in text.splitlines() if x.startswith("jitter on the embedded bus"))
    assert "(seed 7): of 12,000 position frames" in line and "delayed by 1-5 cycles" in line
    # The log is in send order: strictly increasing timestamps, positions out of cycle order.
    frames = list(can.LogReader(log))
    assert all(a.timestamp < b.timestamp for a, b in itertools.pairwise(frames))
    codec = FrameCodec(agents=(1, 2, 3))
    sync_cycle = late = 0
    positions = 0
    for msg in frames:
        if msg.arbitration_id == 0x100:
            sync_cycle = codec.decode(msg).cycle  # type: ignore[union-attr]
        elif msg.arbitration_id in (0x111, 0x112, 0x113):
            positions += 1
            late += codec.decode(msg).cycle != sync_cycle  # type: ignore[union-attr]
    found = re.search(r"([\d,]+) delayed .*?(?:\((\d+) of them.*\))?, ([\d,]+) dropped", line)
    assert found is not None, line
    delayed, undelivered, dropped = (int((g or "0").replace(",", "")) for g in found.groups())
    assert late == delayed - undelivered and 0.15 * 12_000 < late < 0.25 * 12_000
    assert positions == 12_000 - dropped - undelivered and dropped > 50
    out = tmp_path / "replay.log"
    run_replay(recorded, log, out, capsys)
    live, replayed = status_frames(log), status_frames(out)
    for fid in STATUS_IDS:
        assert len(live[fid]) >= 400
        assert replayed[fid] == live[fid]


# --- bad logs ------------------------------------------------------------------------------------


def _lines(recorded: RecordedRun) -> list[str]:
    return recorded.log.read_text().splitlines(keepends=True)


def _nth(lines: list[str], frame_id: str, n: int) -> int:
    """Index of the n-th line (from 0) carrying ``frame_id`` (e.g. '111')."""
    hits = [k for k, line in enumerate(lines) if line.split()[2].startswith(frame_id + "#")]
    return hits[n]


def _replay_lines(
    recorded: RecordedRun, lines: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> tuple[str, Path]:
    """Replay an edited copy of the recording: (printed summary, output log)."""
    path = tmp_path / "edited.log"
    path.write_text("".join(lines))
    out = tmp_path / "out.log"
    return run_replay(recorded, path, out, capsys), out


def _first(out: Path, agent: int, state: str) -> list[int | None]:
    """Per gateway 1..3, the first cycle it reported ``state`` about ``agent``."""
    frames = status_frames(out)
    return [
        next((c for c, s in transitions(frames[0x120 + g], g)[agent] if s == state), None)
        for g in (1, 2, 3)
    ]


def _is_prefix(short: list[bytes], full: list[bytes]) -> bool:
    return full[: len(short)] == short


def test_truncated_candump_log_is_reported_and_replayed_up_to_the_cut(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(recorded)
    cut_at = _nth(lines, "111", 3000)
    cut = tmp_path / "cut.log"
    cut.write_text("".join(lines[:cut_at]) + lines[cut_at][:25])  # mid-line, no line end
    text = run_replay(recorded, cut, tmp_path / "out.log", capsys)
    assert f"1 unreadable (not replayed); first at line {cut_at + 1}: expected a complete" in text
    replayed, full = status_frames(tmp_path / "out.log"), status_frames(clean)
    for fid in STATUS_IDS:
        assert len(replayed[fid]) > 250
        assert _is_prefix(replayed[fid], full[fid])  # nothing it would not have said live


def test_truncated_blf_is_reported_and_replayed_up_to_the_cut(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blf = tmp_path / "bus.blf"
    with BusLogWriter(blf) as writer:
        for msg in can.LogReader(recorded.log):
            writer(msg)
    data = blf.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3])
    text = run_replay(recorded, cut, tmp_path / "out.log", capsys)
    assert "1 unreadable (not replayed); first at record" in text
    assert "the file was truncated" in text
    replayed, full = status_frames(tmp_path / "out.log"), status_frames(clean)
    for fid in STATUS_IDS:
        assert len(replayed[fid]) > 150
        assert _is_prefix(replayed[fid], full[fid])


def test_foreign_traffic_and_malformed_lines_are_counted_and_ignored(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(recorded)
    out: list[str] = []
    foreign = [
        "vcan0 7DF#0201050000000000",  # an OBD request
        "vcan0 18DAF110#0322F19000000000",  # a 29-bit diagnostic frame
        "vcan0 114#00112233",  # an id the DBC does not have
        "vcan0 20000080#0000000000000000",  # an error frame
    ]
    first_foreign = first_bad = None
    for k, line in enumerate(lines):
        out.append(line)
        if k % 500 == 100:
            stamp = line.split()[0]
            for f in foreign:
                out.append(f"{stamp} {f}\n")
                first_foreign = first_foreign or len(out)
            out.append("this is not a candump line\n")
            out.append(f"{stamp} vcan0 100#00112\n")  # odd number of hex digits
            first_bad = first_bad or len(out) - 1
    inserted = sum(1 for k in range(len(lines)) if k % 500 == 100)
    text, replayed = _replay_lines(recorded, out, tmp_path, capsys)
    assert f"{4 * inserted} frames with ids not in the DBC; first at line {first_foreign}" in text
    assert f"{2 * inserted} unreadable (not replayed); first at line {first_bad}" in text
    assert status_frames(replayed) == status_frames(clean)


def test_timestamps_going_backwards_are_reported_and_frames_kept_in_file_order(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(recorded)
    k = _nth(lines, "112", 700)
    a, b = lines[k].split(" ", 1), lines[k + 1].split(" ", 1)
    lines[k], lines[k + 1] = f"{b[0]} {a[1]}", f"{a[0]} {b[1]}"  # timestamps swapped
    text, out = _replay_lines(recorded, lines, tmp_path, capsys)
    assert f"1 timestamps going backwards; first at line {k + 2}" in text
    assert status_frames(out) == status_frames(clean)


def test_a_position_frame_out_of_order_is_late_never_a_fault(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(recorded)
    k = _nth(lines, "113", 900)
    later = _nth(lines, "100", 903)  # after the SYNC of two cycles later: past its deadline
    moved = lines.pop(k)
    lines.insert(later, moved)  # (the pop shifted `later` by one: it lands after that SYNC)
    text, out = _replay_lines(recorded, lines, tmp_path, capsys)
    assert f"1 timestamps going backwards; first at line {later + 1}" in text
    assert all(c is not None and 900 <= c <= 902 for c in _first(out, 3, "COMM_LOST"))
    assert faults(out) == faults(clean)


def test_a_duplicated_position_frame_is_data_invalid_never_a_fault(
    recorded: RecordedRun, clean: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(recorded)
    k = _nth(lines, "111", 1000)
    lines.insert(k + 1, lines[k])  # the same frame twice, same timestamp
    text, out = _replay_lines(recorded, lines, tmp_path, capsys)
    assert f"1 timestamps repeating the previous one; first at line {k + 2}" in text
    assert all(c is not None and 1000 <= c <= 1002 for c in _first(out, 1, "DATA_INVALID"))
    assert faults(out) == faults(clean)


def test_unknown_log_format_is_refused_with_the_supported_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bus.csv"
    path.write_text("")
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err
    assert "bus.csv: expected a bus log suffix of .log (candump" in err
    for suffix in (".asc", ".blf", ".mf4"):
        assert suffix in err


# --- onto a bus ----------------------------------------------------------------------------------


def _head(recorded: RecordedRun, path: Path, cycles: int) -> list[can.Message]:
    """The first ``cycles`` cycles of the recording as a log of its own."""
    lines = _lines(recorded)
    path.write_text("".join(lines[: _nth(lines, "100", cycles)]))
    return list(can.LogReader(path))


def _drain(bus: can.BusABC) -> list[can.Message]:
    got = []
    while (msg := bus.recv(timeout=0)) is not None:
        got.append(msg)
    return got


def test_to_bus_plays_the_fcc_and_ecu_frames_at_recorded_timing(
    recorded: RecordedRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _head(recorded, tmp_path / "head.log", 300)
    channel = f"to-bus-{id(log)}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        started = time.perf_counter()
        code = main(
            [
                "replay",
                str(tmp_path / "head.log"),
                "--to-bus",
                "--interface",
                "virtual",
                "--channel",
                channel,
            ]
        )
        elapsed = time.perf_counter() - started
        got = _drain(listener)
        assert (
            main(
                [
                    "replay",
                    str(tmp_path / "head.log"),
                    "--to-bus",
                    "--all-frames",
                    "--interface",
                    "virtual",
                    "--channel",
                    channel,
                ]
            )
            == 0
        )
        everything = _drain(listener)
    finally:
        listener.shutdown()
    assert code == 0
    inputs = {0x100, 0x111, 0x112, 0x113}
    expected = [(m.arbitration_id, bytes(m.data)) for m in log if m.arbitration_id in inputs]
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == expected
    assert [(m.arbitration_id, bytes(m.data)) for m in everything] == [
        (m.arbitration_id, bytes(m.data)) for m in log
    ]
    assert elapsed >= 0.9 * (log[-1].timestamp - log[0].timestamp)  # not faster than recorded
    assert "1200 frames sent, 0 refused" in capsys.readouterr().out


def test_a_gateway_under_test_driven_from_the_log_answers_as_live(
    recorded: RecordedRun,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    """--to-bus drives a live gateway node (real time, its own clock) with the recorded inputs;
    its status frames, and its own log, hold what the recorded gateway said."""
    log = _head(recorded, tmp_path / "head.log", 2200)
    codec = FrameCodec(agents=system.agent_ids)
    channel = f"under-test-{id(log)}"
    gateway_bus = can.Bus(interface="virtual", channel=channel)
    player_bus = can.Bus(interface="virtual", channel=channel)
    node = make_gateway_node(1, designs, thresholds, codec)
    stop = threading.Event()
    own_log = tmp_path / "gateway_1.log"
    writer = BusLogWriter(own_log)
    thread = threading.Thread(
        target=run_node, args=(gateway_bus, node, stop), kwargs={"log": writer}
    )
    thread.start()
    try:
        sent, refused = play_to_bus(log, player_bus, ids=gateway_inputs(codec), pacer=Pacer())
        time.sleep(0.2)
    finally:
        stop.set()
        thread.join()
        writer.close()
        answers = _drain(player_bus)
        gateway_bus.shutdown()
        player_bus.shutdown()
    assert refused == 0 and sent == 4 * 2200
    live = [bytes(m.data) for m in log if m.arbitration_id == 0x121]
    answered = [bytes(m.data) for m in answers if m.arbitration_id == 0x121]
    assert answered[: len(live)] == live
    assert any(s == "FAULT" for _, s in transitions(live, 1)[1])
    # After the log's last SYNC the gateway's watchdog says the FCC is lost, and nothing else.
    after = transitions(answered[len(live) :], 1)
    assert after == {a: [(2199, "COMM_LOST")] for a in (1, 2, 3)}
    # The gateway's own log: its inputs (R) and its outputs (T), in the order it saw/sent them.
    text = own_log.read_text().splitlines()
    assert sum(line.endswith(" R") for line in text) == sent
    outputs = [line.split()[2].split("#") for line in text if line.endswith(" T")]
    assert [bytes.fromhex(d) for i, d in outputs if i == "121"] == answered


# --- live logs are complete on a signal ----------------------------------------------------------


@pytest.mark.parametrize(("signum", "suffix"), [(signal.SIGTERM, ".blf"), (signal.SIGINT, ".log")])
def test_a_node_log_is_complete_after_sigterm_or_sigint(
    tmp_path: Path, system: SystemConfig, signum: int, suffix: str
) -> None:
    path = tmp_path / f"fcc{suffix}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gateway",
            "fcc",
            "--interface",
            "virtual",
            "--channel",
            "x",
            "--log",
            str(path),
            "--cycles",
            "100000",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # some hundreds of SYNCs
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    sent = int(err.split("fcc: sent ")[1].split()[0])
    assert sent > 100
    codec = FrameCodec(agents=system.agent_ids)
    audit = audit_for(path, codec.frame_ids)
    frames = list(read_log(path, audit))
    assert audit.report().clean, audit.report().lines()  # a closed BLF: header written back
    assert len(frames) == sent
    assert [codec.decode(m).cycle for m in frames] == list(range(sent))  # type: ignore[union-attr]
    assert f"bus log: {sent} frames in {path}" in err


def test_a_replay_needs_a_gateway() -> None:
    with pytest.raises(ValueError, match="one or more gateways"):
        replay([], {}, FrameCodec(), period=0.001)
