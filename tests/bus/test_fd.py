"""CAN FD frames: the codec on a generated FD layout, against cantools and python-can's logs.

The six-actuator system's FD bus description (``hil-fdi dbc --fd``) is generated into a
temporary file; every frame the codec encodes is decoded by cantools' own decoder, its CRC
recomputed bit by bit here, and written to and read back from each log format python-can
writes.
"""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import pytest
from reference import crc8_bitwise

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import BadFrameError, CommandFrame, ConsensusFrame, StatusFrame
from gateway.bus.generate import BusLayout, dbc_text
from gateway.bus.load import BusPlan, FdFrameBits, fd_frame_bits, plan_bus
from gateway.bus.protocol import AgentState, EcuStatus
from gateway.errors import ConfigError
from gateway.logs.buslog import BusLogWriter, audit_for, read_log
from gateway.runtime.node import message_of
from gateway.sim.bus_faults import RawFrame
from gateway.store.config import load_system

SIX = Path("gateway/presets/six.yaml")
AGENTS = (1, 2, 3, 4, 5, 6)


@pytest.fixture(scope="module")
def fd_dbc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fd") / "six_fd.dbc"
    path.write_text(dbc_text(load_system(SIX), BusLayout(fd=True)), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def codec(fd_dbc: Path) -> FrameCodec:
    return FrameCodec(fd_dbc, AGENTS)


@pytest.fixture(scope="module")
def db(fd_dbc: Path) -> cantools.database.can.Database:
    loaded = cantools.database.load_file(str(fd_dbc), strict=True)
    assert isinstance(loaded, cantools.database.can.Database)
    return loaded


def every_frame(codec: FrameCodec) -> list[can.Message]:
    commands = {q: 0.25 * q - 0.8 for q in AGENTS}
    frames = [codec.encode_command(4095, 15, commands).message]
    frames += [
        codec.encode_position(q, 17, q, EcuStatus.OK, 1e3 * q * 1e-17).message for q in AGENTS
    ]
    for q in AGENTS:
        slots = codec.status_slots(q)
        states = {j: AgentState.FAULT if j == q else AgentState.OK for j in slots}
        frames.append(codec.encode_status(q, 18, 3, states, test_failed=1 << (q - 1)).message)
        frames.append(codec.encode_residual(q, 19, [0.1, -0.2, 0.3]).message)
    frames.append(
        codec.encode_consensus(
            20, 4, {j: AgentState.OK for j in AGENTS}, disagreeing=(2,), silent=(6,)
        ).message
    )
    return frames


def test_fd_frames_round_trip_against_cantools(
    codec: FrameCodec, db: cantools.database.can.Database
) -> None:
    for msg in every_frame(codec):
        message = db.get_message_by_frame_id(msg.arbitration_id)
        assert msg.is_fd and msg.bitrate_switch and not msg.is_extended_id
        assert len(msg.data) == msg.dlc == message.length
        decoded = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
        frame = codec.decode(msg)
        if "CRC" in decoded:  # over the Data ID and data bytes 1..n-1, whatever n
            data_id = msg.arbitration_id.to_bytes(2, "little")
            assert decoded["CRC"] == crc8_bitwise(data_id + bytes(msg.data[1:])), message.name
        if isinstance(frame, CommandFrame):
            assert message.length == 16  # 24 + 6 x 13 bits
            for q in AGENTS:
                assert decoded[f"U{q}"] == pytest.approx(frame.commands[q], abs=1e-12)
                assert frame.commands[q] == pytest.approx(0.25 * q - 0.8, abs=0.5 / 3000)
        elif isinstance(frame, StatusFrame):
            slots = codec.status_slots(frame.agent)
            bit = 1 << slots.index(frame.agent)  # the masks carry a bit per slot
            assert (decoded["FaultMask"], decoded["TestFailed"]) == (bit, bit)
            assert frame.fault_mask == frame.test_failed == 1 << (frame.agent - 1)
        elif isinstance(frame, ConsensusFrame):
            assert (decoded["Disagreeing"], decoded["Silent"]) == (0b000010, 0b100000)
        else:
            assert frame is not None
            assert decoded["Cycle"] in (17, 19)


def test_fd_and_classic_frames_do_not_pass_for_each_other(codec: FrameCodec) -> None:
    command = every_frame(codec)[0]
    classic = can.Message(arbitration_id=0x100, is_extended_id=False, data=command.data[:8])
    with pytest.raises(BadFrameError) as info:
        codec.decode(classic)
    assert info.value.kind == "format" and "expected a CAN FD data frame" in str(info.value)
    short = can.Message(
        arbitration_id=0x100, is_extended_id=False, is_fd=True, data=bytes(command.data[:12])
    )
    with pytest.raises(BadFrameError) as info:
        codec.decode(short)
    assert info.value.kind == "length" and "expected 16 data bytes" in str(info.value)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_fd_frames_survive_the_logs(codec: FrameCodec, tmp_path: Path, suffix: str) -> None:
    sent = every_frame(codec)
    path = tmp_path / f"bus{suffix}"
    with BusLogWriter(path) as log:
        for n, msg in enumerate(sent):
            msg.timestamp = 1_700_000_000.0 + n * 1e-3
            log(msg)
    audit = audit_for(path, codec.frame_ids)
    read = list(read_log(path, audit))
    assert audit.report().bad.count == 0
    assert [(m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch) for m in read] == [
        (m.arbitration_id, bytes(m.data), True, True) for m in sent
    ]
    for msg in read:  # and the codec decodes what the log gives back
        assert codec.decode(msg) == codec.decode(sent[read.index(msg)])
    if suffix == ".log":
        text = path.read_text(encoding="utf-8")
        assert "100##1" in text  # candump's FD form: '##' and the flags (1: bit-rate switch)


def test_fd_frame_bits_by_hand() -> None:
    sof, ident, rrs, ide, fdf, res, brs = 1, 11, 1, 1, 1, 1, 1
    ack, ack_delim, eof, ifs = 1, 1, 7, 3
    nominal = sof + ident + rrs + ide + fdf + res + brs + ack + ack_delim + eof + ifs
    for n, crc, fixed in ((8, 17, 6), (16, 17, 6), (24, 21, 7), (64, 21, 7)):
        esi, dlc, stuff_count, crc_delim = 1, 4, 4, 1
        data = esi + dlc + 8 * n + stuff_count + crc + fixed + crc_delim
        dynamic = (sof + ident + rrs + ide + fdf + res + brs + esi + dlc + 8 * n - 1) // 4
        assert fd_frame_bits(n) == FdFrameBits(nominal, nominal + 4, data, data + dynamic - 4)
    assert fd_frame_bits(8) == FdFrameBits(29, 33, 97, 114)
    with pytest.raises(ConfigError, match="CAN FD"):
        fd_frame_bits(10)


def fd_plan(codec: FrameCodec, frame_period: float) -> BusPlan:
    """The bus plan of the codec's frames at ``frame_period`` on CAN FD at 1/5 Mbit/s."""
    return plan_bus(
        codec.cycle_times(),
        codec.frame_id("command"),
        frame_period,
        1_000_000,
        formats=codec.frame_formats(),
        data_bitrate=5_000_000,
    )


def test_the_six_actuator_system_fits_can_fd_at_1_ms(fd_dbc: Path, codec: FrameCodec) -> None:
    assert codec.data_bitrate == 5_000_000 and codec.baudrate == 1_000_000
    plan = fd_plan(codec, 0.001)
    # one 16-byte command and six 8-byte positions at 1 kHz, 12 gateway frames at 100 Hz
    command = 29e-6 + 161 / 5e6
    frame = 29e-6 + 97 / 5e6
    assert plan.load.frames_per_second == pytest.approx(8200)
    assert plan.load.load == pytest.approx(1000 * command + 7200 * frame)  # 41.0 %
    worst = 1000 * (33e-6 + 194 / 5e6) + 7200 * (33e-6 + 114 / 5e6)
    assert plan.load.load_worst == pytest.approx(worst)  # 47.4 %
    assert plan.refusal(0.80) is None
    assert "47.4% worst case" in plan.describe() and "CAN FD at 1,000,000/5,000,000" in (
        plan.describe()
    )
    # Four times the frames (a 0.25 ms period) is refused with what would fit.
    tight = fd_plan(codec, 0.00025).refusal(0.80)
    assert (
        tight is not None and f"frame period of at least {0.25 * 4 * worst / 0.8:.3g} ms" in tight
    )
    assert "no data-phase bit rate: the phases at the nominal rate alone take" in tight


def test_a_classic_plan_over_the_limit_says_what_can_fd_would_load() -> None:
    classic = FrameCodec(Path(__file__).parents[2] / "dbc" / "hil_fdi.dbc")
    plan = plan_bus(classic.cycle_times(), 0x100, 0.0005, 1_000_000)
    refusal = plan.refusal(0.80)
    assert refusal is not None
    # the same 4,600 frames/s x 2 as FD frames of 8 bytes: (29 + 4 + (97 + 17) / 5) us each
    as_fd = 9200 * (33e-6 + 114 / 5e6)
    assert f"would load {as_fd:.1%} worst case" in refusal and "hil-fdi dbc --fd" in refusal


def test_an_edited_fd_frame_is_sent_as_a_can_fd_frame(codec: FrameCodec) -> None:
    # the fault injector hands back a frame with new data: it must stay on the FD bus as FD
    command = every_frame(codec)[0]
    data = codec.with_signal(0x100, bytes(command.data), "U6", 0.5)
    sent = message_of(RawFrame(0x100, data), like=command)
    assert sent.is_fd and sent.bitrate_switch and bytes(sent.data) == data
    frame = codec.decode(sent)
    assert isinstance(frame, CommandFrame) and frame.commands[6] == pytest.approx(0.5, abs=2e-4)
    assert not message_of(RawFrame(0x7F0, b"\x00"), like=None).is_fd  # foreign: classic
