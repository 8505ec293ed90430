"""``hil-fdi monitor``'s state (:class:`gateway.runtime.bus_monitor.BusMonitor`): over the
demo's bus log it shows the verdicts the status frames carry (decoded here with cantools from
the DBC), and it counts what is wrong with frames one by one."""

from __future__ import annotations

import can
import cantools
from conftest import RecordedRun

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.bus.protocol import AgentState
from gateway.logs.buslog import audit_for, read_log
from gateway.runtime.bus_monitor import BusMonitor

ZERO = {1: 0.0, 2: 0.0, 3: 0.0}
STATE = {0: "OK", 1: "FAULT", 2: "COMM_LOST", 3: "NOT_READY", 4: "DATA_INVALID"}


def test_over_the_demos_log_it_shows_the_verdicts_of_the_newest_status_frames(
    recorded: RecordedRun,
) -> None:
    codec = FrameCodec()
    monitor = BusMonitor(codec, 0.001)
    db = cantools.database.load_file(str(default_dbc_path()), strict=True)
    newest: dict[tuple[int, int], str] = {}
    frames = list(read_log(recorded.log, audit_for(recorded.log, codec.frame_ids)))
    for msg in frames:
        monitor.on_message(msg)
        if 0x121 <= msg.arbitration_id <= 0x123:
            g = msg.arbitration_id - 0x120
            signals = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            for j in (1, 2, 3):
                newest[(g, j)] = STATE[int(signals[f"State_A{j}"])]  # type: ignore[arg-type]
    snap = monitor.snapshot()
    assert {k: v.state.name for k, v in snap.verdicts.items()} == newest
    # The demo's scenario: agent 1 at 2 s and agent 3 at 3.2 s, seen by every gateway.
    assert all(snap.verdicts[(g, 1)].state is AgentState.FAULT for g in (1, 2, 3))
    assert all(1.9 < snap.verdicts[(g, 1)].held < 2.0 for g in (1, 2, 3))
    health = {s.name: s for s in snap.sources}
    assert health["SYNC"].frames == health["ECU 2"].frames == 4000
    assert all(s.missing == s.late == s.crc == s.malformed == 0 for s in snap.sources)
    assert 4500 < snap.frames_per_second < 4700  # the loop's 4,600 frames/s
    assert snap.events[-1].endswith("gateway 3: agent 3 OK -> FAULT")


def test_each_kind_of_bad_frame_is_counted_where_it_belongs() -> None:
    codec = FrameCodec()
    monitor = BusMonitor(codec, 0.001)
    t = 0.0

    def send(msg: can.Message) -> None:
        nonlocal t
        t += 0.001
        msg.timestamp = t
        monitor.on_message(msg)

    for k in range(10):
        if k == 5:
            continue  # a SYNC lost: its alive counter jumps
        send(codec.encode_command(k, k, ZERO).message)
        send(codec.encode_position(2, k, k, 0, 0.0).message)
    send(codec.encode_position(2, 3, 10, 0, 0.0).message)  # answers an old SYNC: late
    bad = codec.encode_position(1, 9, 0, 0, 0.0).message
    bad.data = bytearray(bad.data)
    bad.data[5] ^= 0x10  # a flipped bit: the CRC fails
    send(bad)
    send(can.Message(arbitration_id=0x111, data=b"\x00\x01", is_extended_id=False))  # short
    send(can.Message(arbitration_id=0x050, data=bytes(8), is_extended_id=False))  # not ours
    snap = monitor.snapshot()
    health = {s.name: s for s in snap.sources}
    assert (health["SYNC"].frames, health["SYNC"].missing) == (9, 1)
    assert (health["ECU 2"].late, health["ECU 2"].missing) == (1, 1)
    assert (health["ECU 1"].crc, health["ECU 1"].malformed) == (1, 1)
    assert snap.foreign == 1
    assert snap.sync_cycle == 9
