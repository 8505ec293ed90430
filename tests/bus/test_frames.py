"""The bus definition (dbc/hil_fdi.dbc) and its codec (gateway.bus.codec).

Expected layouts are typed in from the frame specification, CRC values come from the CRC-8
SAE J1850 check value and the AUTOSAR CRC library test vectors, crafted frames are packed by
hand here, and decoded values are compared with cantools' own decoder: nothing is checked
against the codec's own output alone.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Callable
from itertools import product
from pathlib import Path

import can
import cantools
import pytest
from reference import cantools_dump, crc8_bitwise

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.bus.e2e import crc8_j1850, e2e_crc
from gateway.bus.frames import (
    BadFrameError,
    CommandFrame,
    ConsensusFrame,
    PositionFrame,
    ResidualFrame,
    StatusFrame,
)
from gateway.bus.load import bus_load, frame_bits, plan_bus
from gateway.bus.protocol import AgentState, EcuStatus
from gateway.errors import ConfigError, FrameError
from gateway.fdi.consensus import Consensus
from gateway.runtime.arbiter import ArbiterNode
from gateway.store.config import load_system

DBC = Path(__file__).resolve().parents[2] / "dbc" / "hil_fdi.dbc"
AGENTS = (1, 2, 3)
POSITION_LSB = {1: 2e-16, 2: 1e-11, 3: 2e-17}
COMMAND_LSB = 1 / 3000
RESIDUAL_LSB = 1e-4

# name: (id, sender, cycle ms, {signal: (start bit, length, signed)}), from the specification.
COUNTERS = {"CRC": (0, 8, False), "Alive": (8, 4, False)}
LAYOUT: dict[str, tuple[int, str, int, dict[str, tuple[int, int, bool]]]] = {
    "FCC_Command": (
        0x100,
        "FCC",
        1,
        {
            **COUNTERS,
            "Cycle": (12, 12, False),
            "U1": (24, 13, True),
            "U2": (37, 13, True),
            "U3": (50, 13, True),
        },
    ),
    **{
        f"ECU_Position_{q}": (
            0x110 + q,
            f"ECU_{q}",
            1,
            {
                **COUNTERS,
                "Status": (12, 4, False),
                "Cycle": (16, 12, False),
                "Position": (32, 32, True),
            },
        )
        for q in AGENTS
    },
    **{
        f"GW_Status_{q}": (
            0x120 + q,
            f"GW_{q}",
            10,
            {
                **COUNTERS,
                "Cycle": (12, 12, False),
                **{f"State_A{s}": (24 + 3 * (s - 1), 3, False) for s in AGENTS},
                "FaultMask": (33, 3, False),
                "TestFailed": (36, 3, False),
            },
        )
        for q in AGENTS
    },
    **{
        f"GW_Residual_{q}": (
            0x130 + q,
            f"GW_{q}",
            10,
            {
                "Cycle": (0, 12, False),
                "R1": (12, 16, True),
                "R2": (28, 16, True),
                "R3": (44, 16, True),
            },
        )
        for q in AGENTS
    },
    "FDI_Consensus": (
        0x130,
        "ARB",
        10,
        {
            **COUNTERS,
            "Cycle": (12, 12, False),
            **{f"State_A{s}": (24 + 3 * (s - 1), 3, False) for s in AGENTS},
            "FaultMask": (33, 3, False),
            "Disagreeing": (36, 3, False),
            "Silent": (39, 3, False),
        },
    ),
}
CRC_FRAMES = [name for name in LAYOUT if not name.startswith("GW_Residual")]


def pack(name: str, raws: dict[str, int]) -> bytes:
    """Pack raw values by hand (Intel layout from LAYOUT) and fill in the E2E CRC."""
    frame_id, _, _, signals = LAYOUT[name]
    word = 0
    for signal, raw in raws.items():
        start, length, _ = signals[signal]
        word |= (raw % (1 << length)) << start
    data = bytearray(word.to_bytes(8, "little"))
    if "CRC" in signals:
        data[0] = crc8_bitwise(frame_id.to_bytes(2, "little") + bytes(data[1:]))
    return bytes(data)


def message(frame_id: int, data: bytes, **kwargs: bool) -> can.Message:
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=data, **kwargs)


def reference(
    db: cantools.database.can.Database, frame_id: int, data: bytes | bytearray
) -> dict[str, float]:
    """cantools' own decoding of a frame (physical values, no value-table names)."""
    decoded = db.get_message_by_frame_id(frame_id).decode(bytes(data), decode_choices=False)
    assert isinstance(decoded, dict)
    return {k: float(v) for k, v in decoded.items() if isinstance(v, int | float)}


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    database = cantools.database.load_file(str(DBC), strict=True)
    assert isinstance(database, cantools.database.can.Database)
    return database


@pytest.fixture(scope="module")
def codec() -> FrameCodec:
    return FrameCodec(DBC, AGENTS)


# --- the DBC ---------------------------------------------------------------------------------


def test_dbc_loads_strictly_with_the_specified_layout(
    db: cantools.database.can.Database,
) -> None:
    assert sorted(m.name for m in db.messages) == sorted(LAYOUT)
    nodes = ["FCC", "ECU_1", "ECU_2", "ECU_3", "GW_1", "GW_2", "GW_3", "ARB"]
    assert [n.name for n in db.nodes] == nodes
    assert db.dbc is not None
    assert db.dbc.attributes["BusType"].value == "CAN"
    assert db.dbc.attributes["Baudrate"].value == 1_000_000
    assert db.buses[0].baudrate == 1_000_000
    for name, (frame_id, sender, cycle_ms, signals) in LAYOUT.items():
        msg = db.get_message_by_name(name)
        assert msg.frame_id == frame_id
        assert msg.length == 8
        assert not msg.is_extended_frame and not msg.is_fd
        assert msg.senders == [sender]
        assert msg.cycle_time == cycle_ms
        assert msg.comment
        spontaneous = name.startswith(("GW_Status", "FDI_Consensus"))
        expected_send = "CyclicAndSpontan" if spontaneous else "Cyclic"
        assert msg.send_type == expected_send
        layout = {s.name: (s.start, s.length, s.is_signed) for s in msg.signals}
        assert layout == signals, name
        for s in msg.signals:
            assert s.byte_order == "little_endian"
            assert s.comment, f"{name}.{s.name} has no comment"
    assert sum(length for _, length, _ in LAYOUT["FCC_Command"][3].values()) == 63


def test_dbc_scaling_ranges_and_value_tables(db: cantools.database.can.Database) -> None:
    command = db.get_message_by_name("FCC_Command")
    for q in AGENTS:
        u = command.get_signal_by_name(f"U{q}")
        assert u.scale == pytest.approx(1 / 3000, rel=1e-15)
        assert u.unit == "cmd"
        assert (u.minimum, u.maximum) == pytest.approx((-4095 / 3000, 4095 / 3000))
        residual = db.get_message_by_name(f"GW_Residual_{q}").get_signal_by_name("R1")
        assert residual.scale == 1e-4 and residual.unit == "cmd"
        position = db.get_message_by_name(f"ECU_Position_{q}").get_signal_by_name("Position")
        assert position.unit == "pos"
        status = db.get_message_by_name(f"ECU_Position_{q}").get_signal_by_name("Status")
        assert {int(k): str(v) for k, v in (status.choices or {}).items()} == {
            0: "OK",
            1: "DEGRADED",
            2: "FAILED",
        }
        for s in AGENTS:
            state = db.get_message_by_name(f"GW_Status_{q}").get_signal_by_name(f"State_A{s}")
            assert {int(k): str(v) for k, v in (state.choices or {}).items()} == {
                0: "OK",
                1: "FAULT",
                2: "COMM_LOST",
                3: "NOT_READY",
                4: "DATA_INVALID",
                7: "NOT_MONITORED",
            }


def test_cantools_dump_prints_the_dbc() -> None:
    output = cantools_dump(DBC)
    for name in LAYOUT:
        assert re.search(rf"Name:\s+{name}\n", output), name


def test_position_factors_are_the_configured_resolutions(
    db: cantools.database.can.Database,
) -> None:
    system = load_system()
    assert set(system.models) == set(AGENTS)
    for q, model in system.models.items():
        signal = db.get_message_by_name(f"ECU_Position_{q}").get_signal_by_name("Position")
        assert signal.scale == model.position_resolution
        assert signal.scale == POSITION_LSB[q]
        limit = (2**31 - 1) * model.position_resolution
        assert signal.maximum == pytest.approx(limit, rel=1e-12)
        assert signal.minimum == pytest.approx(-limit, rel=1e-12)


# --- CRC -------------------------------------------------------------------------------------


def test_crc8_check_value_and_autosar_vectors() -> None:
    assert crc8_j1850(b"123456789") == 0x4B
    # AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850) test vectors.
    vectors = {
        "00000000": 0x59,
        "F20183": 0x37,
        "0FAA0055": 0x79,
        "00FF5511": 0xB8,
        "332255AABBCCDDEEFF": 0xCB,
        "926B55": 0x8C,
        "FFFFFFFF": 0x74,
    }
    for text, crc in vectors.items():
        assert crc8_j1850(bytes.fromhex(text)) == crc, text
    rng = random.Random(7)
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
        assert crc8_j1850(data) == crc8_bitwise(data)


def test_e2e_crc_covers_data_id_and_bytes_1_to_7() -> None:
    data = bytes([0xAA, 1, 2, 3, 4, 5, 6, 7])
    assert e2e_crc(0x112, data) == crc8_bitwise(bytes([0x12, 0x01, 1, 2, 3, 4, 5, 6, 7]))
    assert e2e_crc(0x112, data) == e2e_crc(0x112, bytes([0x00]) + data[1:])
    assert e2e_crc(0x112, data) != e2e_crc(0x113, data)


# --- encode / decode -------------------------------------------------------------------------


def half_lsb(lsb: float) -> float:
    return 0.5 * lsb * (1 + 1e-9)


def test_command_round_trip(codec: FrameCodec, db: cantools.database.can.Database) -> None:
    rng = random.Random(1)
    limit = 4095 / 3000
    for n in range(300):
        commands = {q: rng.uniform(-limit, limit) for q in AGENTS}
        if n == 0:
            commands = {1: -limit, 2: 0.0, 3: limit}
        encoded = codec.encode_command(n * 37, n, commands)
        assert encoded.clamped == ()
        frame = codec.decode(encoded.message)
        assert isinstance(frame, CommandFrame)
        assert (frame.cycle, frame.alive) == ((n * 37) % 4096, n % 16)
        assert frame.commands.keys() == commands.keys()
        decoded = reference(db, 0x100, encoded.message.data)
        for q in AGENTS:
            assert abs(frame.commands[q] - commands[q]) <= half_lsb(COMMAND_LSB)
            assert frame.commands[q] == pytest.approx(decoded[f"U{q}"], abs=1e-15)
    assert codec.decode(
        codec.encode_command(0, 0, {1: 0.5, 2: -0.25, 3: 1.0}).message
    ) == CommandFrame(cycle=0, alive=0, commands={1: 0.5, 2: -0.25, 3: 1.0})


def test_position_round_trip(codec: FrameCodec, db: cantools.database.can.Database) -> None:
    rng = random.Random(2)
    for q, lsb in POSITION_LSB.items():
        limit = (2**31 - 1) * lsb
        values = [rng.uniform(-limit, limit) for _ in range(300)] + [-limit, 0.0, limit, lsb]
        for n, position in enumerate(values):
            status = list(EcuStatus)[n % 3]
            encoded = codec.encode_position(q, n, n + 1, status, position)
            assert encoded.clamped == ()
            frame = codec.decode(encoded.message)
            assert isinstance(frame, PositionFrame)
            assert (frame.agent, frame.cycle, frame.alive, frame.status) == (
                q,
                n % 4096,
                (n + 1) % 16,
                status,
            )
            assert abs(frame.position - position) <= half_lsb(lsb)
            decoded = reference(db, 0x110 + q, encoded.message.data)
            assert decoded["Position"] == pytest.approx(frame.position, rel=1e-15, abs=0)
            assert decoded["Status"] == status and decoded["Cycle"] == n % 4096


def test_status_round_trip(codec: FrameCodec, db: cantools.database.can.Database) -> None:
    for q in AGENTS:
        for values in product(list(AgentState), repeat=3):
            states = dict(zip((1, 2, 3), values, strict=True))
            encoded = codec.encode_status(q, 4095, 15, states)
            frame = codec.decode(encoded.message)
            assert isinstance(frame, StatusFrame)
            expected_mask = sum(1 << (s - 1) for s, v in states.items() if v == AgentState.FAULT)
            assert frame == StatusFrame(
                agent=q,
                cycle=4095,
                alive=15,
                states=states,
                fault_mask=expected_mask,
            )
            decoded = reference(db, 0x120 + q, encoded.message.data)
            assert decoded["FaultMask"] == expected_mask
            assert [decoded[f"State_A{s}"] for s in (1, 2, 3)] == list(values)
    # A mask that agrees with the states is accepted as given.
    msg = codec.encode_status(1, 0, 0, {1: AgentState.OK, 2: AgentState.FAULT}, 0b10).message
    assert codec.decode(msg) == codec.decode(
        codec.encode_status(1, 0, 0, {1: AgentState.OK, 2: AgentState.FAULT}).message
    )


def test_consensus_round_trip(codec: FrameCodec, db: cantools.database.can.Database) -> None:
    for values in product(list(AgentState), repeat=3):
        states = dict(zip((1, 2, 3), values, strict=True))
        encoded = codec.encode_consensus(4095, 15, states, disagreeing=(2,), silent=(1, 3))
        frame = codec.decode(encoded.message)
        expected_mask = sum(1 << (s - 1) for s, v in states.items() if v == AgentState.FAULT)
        assert frame == ConsensusFrame(
            cycle=4095,
            alive=15,
            states=states,
            fault_mask=expected_mask,
            disagreeing=0b010,
            silent=0b101,
        )
        decoded = reference(db, 0x130, encoded.message.data)
        assert (decoded["FaultMask"], decoded["Disagreeing"], decoded["Silent"]) == (
            expected_mask,
            0b010,
            0b101,
        )
        assert [decoded[f"State_A{s}"] for s in (1, 2, 3)] == list(values)
    with pytest.raises(BadFrameError, match=r"Silent: expected gateways 1..3, got \[7\]"):
        codec.encode_consensus(0, 0, {}, silent=(7,))
    with pytest.raises(BadFrameError, match="expected agent slots"):
        codec.encode_consensus(0, 0, {9: AgentState.OK})
    bad = pack("FDI_Consensus", {"Alive": 0, "Cycle": 0, "State_A1": 1, "FaultMask": 0})
    expect_bad(codec, message(0x130, bad), "format")


def test_a_bus_definition_without_the_arbiter_frame_still_serves_the_loop(
    tmp_path: Path,
) -> None:
    text = DBC.read_text()
    start = text.index("BO_ 304 FDI_Consensus")
    end = text.index("BO_ 305 ", start)
    lines = [
        line
        for line in (text[:start] + text[end:]).splitlines()
        if " 304 " not in line and not line.startswith("CM_ BU_ ARB")
    ]
    path = tmp_path / "no_arbiter.dbc"
    path.write_text("\n".join(lines).replace(" GW_3 ARB", " GW_3") + "\n")
    codec = FrameCodec(path)
    assert codec.decode(codec.encode_status(1, 0, 0, {1: AgentState.OK}).message) is not None
    assert not codec.has("consensus") and codec.has("status", 1)
    with pytest.raises(ConfigError, match="expected a message 'FDI_Consensus', found none"):
        codec.encode_consensus(0, 0, {})
    # ... and the arbiter, which sends that frame, refuses it before any frame.
    consensus = Consensus.of_topology({1: (1, 2, 3)}, codec.counters.cycle)
    with pytest.raises(ConfigError, match="arbiter sends 'FDI_Consensus'; expected it"):
        ArbiterNode(codec, consensus)


def test_residual_round_trip(codec: FrameCodec, db: cantools.database.can.Database) -> None:
    rng = random.Random(3)
    limit = 3.2767
    for q in AGENTS:
        for n in range(200):
            residuals = tuple(rng.uniform(-limit, limit) for _ in range(3))
            encoded = codec.encode_residual(q, n, residuals)
            assert encoded.clamped == ()
            frame = codec.decode(encoded.message)
            assert isinstance(frame, ResidualFrame)
            assert (frame.agent, frame.cycle) == (q, n)
            for got, sent in zip(frame.residuals, residuals, strict=True):
                assert abs(got - sent) <= half_lsb(RESIDUAL_LSB)
            decoded = reference(db, 0x130 + q, encoded.message.data)
            assert [decoded[f"R{k}"] for k in (1, 2, 3)] == pytest.approx(frame.residuals)
    short = codec.decode(codec.encode_residual(2, 1, (0.5,)).message)
    assert isinstance(short, ResidualFrame)
    assert short.residuals == pytest.approx((0.5, 0.0, 0.0))


def test_decode_of_frames_packed_by_hand(codec: FrameCodec) -> None:
    data = pack("ECU_Position_2", {"Alive": 9, "Status": 1, "Cycle": 4000, "Position": -12345})
    frame = codec.decode(message(0x112, data))
    assert isinstance(frame, PositionFrame)
    assert (frame.agent, frame.cycle, frame.alive, frame.status) == (2, 4000, 9, EcuStatus.DEGRADED)
    assert frame.position == pytest.approx(-12345e-11, rel=1e-15)
    data = pack("FCC_Command", {"Alive": 1, "Cycle": 2, "U1": 3000, "U2": -1500, "U3": 4095})
    frame = codec.decode(message(0x100, data))
    assert isinstance(frame, CommandFrame)
    assert frame.commands == pytest.approx({1: 1.0, 2: -0.5, 3: 1.365})
    # Encoding gives exactly the bytes packed by hand.
    assert bytes(codec.encode_command(2, 1, {1: 1.0, 2: -0.5, 3: 1.365}).message.data) == data


def test_counters_wrap(codec: FrameCodec) -> None:
    frame = codec.decode(codec.encode_position(1, 4096 + 5, 16 + 3, EcuStatus.OK, 0.0).message)
    assert isinstance(frame, PositionFrame)
    assert (frame.cycle, frame.alive) == (5, 3)


def test_encoded_frames_are_classic_8_byte_standard_frames(codec: FrameCodec) -> None:
    msg = codec.encode_command(1, 1, {1: 0.0, 2: 0.0, 3: 0.0}).message
    assert (msg.arbitration_id, msg.dlc, len(msg.data)) == (0x100, 8, 8)
    assert not (msg.is_extended_id or msg.is_fd or msg.is_remote_frame or msg.is_error_frame)
    # Reserved bits are sent as 0.
    pos = codec.encode_position(3, 4095, 15, EcuStatus.FAILED, -1e-8).message
    assert pos.data[3] & 0xF0 == 0
    res = codec.encode_residual(1, 4095, (-3.2767, -3.2767, -3.2767)).message
    assert res.data[7] & 0xF0 == 0
    status = codec.encode_status(2, 4095, 15, {}).message
    assert status.data[6] == status.data[7] == 0


# --- saturation and sender errors ------------------------------------------------------------


def test_saturated_position_is_clamped_and_flagged(codec: FrameCodec) -> None:
    lsb = POSITION_LSB[2]
    limit = (2**31 - 1) * lsb
    for sent, expected in ((1.0, limit), (-1.0, -limit), (math.inf, limit)):
        encoded = codec.encode_position(2, 1, 1, EcuStatus.OK, sent)
        assert encoded.clamped == ("Position",) and encoded.saturated
        frame = codec.decode(encoded.message)
        assert isinstance(frame, PositionFrame)
        assert frame.position == pytest.approx(expected, rel=1e-15)
    # Within half an LSB beyond the maximum is quantisation, not saturation.
    assert codec.encode_position(2, 1, 1, EcuStatus.OK, limit + 0.4 * lsb).clamped == ()
    assert codec.encode_position(2, 1, 1, EcuStatus.OK, limit + 0.6 * lsb).clamped == ("Position",)


def test_clamped_commands_and_residuals_are_named(codec: FrameCodec) -> None:
    encoded = codec.encode_command(0, 0, {1: 2.0, 2: 0.1, 3: -9.0})
    assert encoded.clamped == ("U1", "U3")
    frame = codec.decode(encoded.message)
    assert isinstance(frame, CommandFrame)
    assert frame.commands == pytest.approx({1: 1.365, 2: 0.1, 3: -1.365}, abs=COMMAND_LSB / 2)
    assert codec.encode_residual(1, 0, (0.0, 4.0, 0.0)).clamped == ("R2",)


def test_sender_errors_raise(codec: FrameCodec) -> None:
    cases: list[tuple[Callable[[], object], str]] = [
        (lambda: codec.encode_position(1, 0, 0, EcuStatus.OK, math.nan), "range"),
        (lambda: codec.encode_position(1, 0, 0, 3, 0.0), "range"),
        (lambda: codec.encode_command(0, 0, {1: 0.0, 2: 0.0}), "format"),
        (lambda: codec.encode_command(0, 0, {1: 0.0, 2: 0.0, 3: 0.0, 4: 0.0}), "format"),
        (lambda: codec.encode_command(0, 0, {1: math.nan, 2: 0.0, 3: 0.0}), "range"),
        (lambda: codec.encode_status(1, 0, 0, {1: 5}), "range"),
        (lambda: codec.encode_status(1, 0, 0, {7: AgentState.OK}), "range"),
        (lambda: codec.encode_status(1, 0, 0, {2: AgentState.FAULT}, fault_mask=0), "format"),
        (lambda: codec.encode_residual(1, 0, (0.0, 0.0, 0.0, 0.0)), "format"),
        (lambda: codec.encode_residual(1, 0, (math.nan,)), "range"),
    ]
    for call, kind in cases:
        with pytest.raises(FrameError) as info:
            call()
        assert isinstance(info.value, BadFrameError) and info.value.kind == kind, info.value


# --- bad frames on receipt -------------------------------------------------------------------


def valid_frames(codec: FrameCodec) -> dict[str, can.Message]:
    frames = {"FCC_Command": codec.encode_command(77, 5, {1: 0.3, 2: -0.7, 3: 1.1}).message}
    for q in AGENTS:
        frames[f"ECU_Position_{q}"] = codec.encode_position(
            q, 77, 5, EcuStatus.DEGRADED, -1234.5 * POSITION_LSB[q]
        ).message
        frames[f"GW_Status_{q}"] = codec.encode_status(
            q, 77, 5, {1: AgentState.FAULT, 2: AgentState.COMM_LOST, 3: AgentState.OK}
        ).message
        frames[f"GW_Residual_{q}"] = codec.encode_residual(q, 77, (0.1, -0.2, 0.3)).message
    frames["FDI_Consensus"] = codec.encode_consensus(
        77, 5, {1: AgentState.FAULT, 2: AgentState.NOT_READY, 3: AgentState.OK}, (1,), (3,)
    ).message
    return frames


def expect_bad(codec: FrameCodec, msg: can.Message, kind: str) -> BadFrameError:
    with pytest.raises(BadFrameError) as info:
        codec.decode(msg)
    assert info.value.kind == kind, str(info.value)
    return info.value


def test_any_flipped_bit_is_a_crc_error(codec: FrameCodec) -> None:
    frames = valid_frames(codec)
    for name in CRC_FRAMES:
        good = frames[name]
        assert codec.decode(good) is not None
        for bit in range(64):
            data = bytearray(good.data)
            data[bit // 8] ^= 1 << (bit % 8)
            error = expect_bad(codec, message(good.arbitration_id, bytes(data)), "crc")
            assert error.frame == name
            assert re.search(r"expected CRC 0x[0-9A-F]{2}, got 0x[0-9A-F]{2}", str(error))
            assert name in str(error)


def test_a_frame_sent_under_another_id_is_a_crc_error(codec: FrameCodec) -> None:
    # The Data ID is in the CRC: ECU 1's bytes on ECU 2's id are not ECU 2's position.
    data = codec.encode_position(1, 0, 0, EcuStatus.OK, 0.0).message.data
    expect_bad(codec, message(0x112, bytes(data)), "crc")


def test_wrong_dlc_is_a_length_error(codec: FrameCodec) -> None:
    for name, good in valid_frames(codec).items():
        for length in range(8):
            msg = message(good.arbitration_id, bytes(good.data[:length]))
            error = expect_bad(codec, msg, "length")
            assert f"expected 8 data bytes, got DLC {length}" in str(error), name


def test_out_of_range_raw_values_are_range_errors(codec: FrameCodec) -> None:
    base = {"Alive": 1, "Cycle": 2}
    crafted = [
        ("ECU_Position_1", {**base, "Status": 0, "Position": -(2**31)}, "Position"),
        ("ECU_Position_2", {**base, "Status": 3, "Position": 0}, "Status"),
        ("ECU_Position_3", {**base, "Status": 15, "Position": 0}, "Status"),
        ("FCC_Command", {**base, "U1": 0, "U2": -4096, "U3": 0}, "U2"),
        (
            "GW_Status_1",
            {
                **base,
                "State_A1": 5,
                "State_A2": 7,
                "State_A3": 7,
            },
            "State_A1",
        ),
        (
            "GW_Status_3",
            {
                **base,
                "State_A1": 0,
                "State_A2": 0,
                "State_A3": 6,
            },
            "State_A3",
        ),
        ("GW_Residual_2", {"Cycle": 2, "R1": 0, "R2": 0, "R3": -(2**15)}, "R3"),
    ]
    for name, raws, signal in crafted:
        frame_id = LAYOUT[name][0]
        error = expect_bad(codec, message(frame_id, pack(name, raws)), "range")
        assert error.frame == name and signal in str(error), str(error)
    # The same frames one step inside the range decode.
    inside = pack("ECU_Position_1", {**base, "Status": 2, "Position": -(2**31) + 1})
    frame = codec.decode(message(0x111, inside))
    assert isinstance(frame, PositionFrame)
    assert frame.status == EcuStatus.FAILED
    assert frame.position == pytest.approx(-(2**31 - 1) * 2e-16, rel=1e-15)


def test_fault_mask_contradicting_the_states_is_a_format_error(codec: FrameCodec) -> None:
    states = {
        "State_A1": 1,
        "State_A2": 0,
        "State_A3": 0,
    }
    good = pack("GW_Status_2", {"Alive": 0, "Cycle": 0, **states, "FaultMask": 0b001})
    frame = codec.decode(message(0x122, good))
    assert isinstance(frame, StatusFrame) and frame.fault_mask == 1
    for mask in (0b000, 0b011, 0b101):
        data = pack("GW_Status_2", {"Alive": 0, "Cycle": 0, **states, "FaultMask": mask})
        expect_bad(codec, message(0x122, data), "format")


def test_remote_fd_and_error_frames_are_format_errors(codec: FrameCodec) -> None:
    good = valid_frames(codec)["ECU_Position_1"]
    remote = can.Message(arbitration_id=0x111, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert "remote frame" in str(expect_bad(codec, remote, "format"))
    fd = can.Message(arbitration_id=0x111, is_extended_id=False, is_fd=True, data=good.data)
    assert "CAN FD" in str(expect_bad(codec, fd, "format"))
    error = can.Message(arbitration_id=0x0, is_error_frame=True, is_extended_id=False)
    expect_bad(codec, error, "format")


def test_foreign_traffic_decodes_to_none(codec: FrameCodec) -> None:
    for frame_id in (0x000, 0x0FF, 0x101, 0x110, 0x114, 0x120, 0x124, 0x134, 0x7FF):
        assert codec.decode(message(frame_id, bytes(8))) is None
        assert codec.decode(message(frame_id, bytes(3))) is None
    # Same number, 29-bit id: a different frame.
    data = valid_frames(codec)["ECU_Position_1"].data
    assert codec.decode(can.Message(arbitration_id=0x111, is_extended_id=True, data=data)) is None
    # A codec for agent 1 only does not handle agent 2's frames.
    single = FrameCodec(DBC, (1,))
    assert single.decode(valid_frames(codec)["ECU_Position_2"]) is None
    assert isinstance(single.decode(valid_frames(codec)["ECU_Position_1"]), PositionFrame)


# --- construction ----------------------------------------------------------------------------


def test_default_dbc_is_the_repository_file() -> None:
    assert default_dbc_path() == DBC
    assert FrameCodec().path == DBC


def test_lookups(codec: FrameCodec) -> None:
    assert codec.frame_id("command") == 0x100
    for q in AGENTS:
        assert codec.frame_id("position", q) == 0x110 + q
        assert codec.frame_id("status", q) == 0x120 + q
        assert codec.frame_id("residual", q) == 0x130 + q
        assert codec.name(0x120 + q) == f"GW_Status_{q}"
    with pytest.raises(ConfigError, match="position"):
        codec.frame_id("position", 4)
    assert codec.frame_id("consensus") == 0x130
    # The loop's and the gateways' frames: the arbiter's is on the bus only when it runs.
    loop = [name for name in LAYOUT if name != "FDI_Consensus"]
    expected = {LAYOUT[name][0]: LAYOUT[name][2] / 1000 for name in loop}
    assert codec.cycle_times() == pytest.approx(expected)
    assert codec.baudrate == 1_000_000


def edited_dbc(tmp_path: Path, pattern: str, replacement: str) -> Path:
    text = DBC.read_text(encoding="utf-8")
    edited, count = re.subn(pattern, replacement, text, flags=re.MULTILINE)
    assert count, pattern
    path = tmp_path / "edited.dbc"
    path.write_text(edited, encoding="utf-8")
    return path


def test_missing_message_or_signal_is_a_config_error(tmp_path: Path) -> None:
    # ECU_Position_3 renamed away: the codec for agents 1..3 must name it and the file.
    path = edited_dbc(tmp_path, r"^BO_ 275 ECU_Position_3:", "BO_ 275 ECU_Pos_3:")
    with pytest.raises(ConfigError) as info:
        FrameCodec(path, AGENTS)
    assert "ECU_Position_3" in str(info.value) and str(path) in str(info.value)
    FrameCodec(path, (1, 2))  # agents that do not need it still load

    path = edited_dbc(tmp_path, r"^( SG_ )Position( : 32\|32@1- \(1e-11)", r"\1Pos\2")
    with pytest.raises(ConfigError) as info:
        FrameCodec(path, AGENTS)
    assert "ECU_Position_2" in str(info.value) and "'Position'" in str(info.value)
    assert str(path) in str(info.value)

    with pytest.raises(ConfigError, match="'U4'"):
        FrameCodec(DBC, (1, 2, 3, 4))


def test_bad_dbc_files_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        FrameCodec(tmp_path / "absent.dbc")
    # Overlapping signals: only a strict load rejects them.
    path = edited_dbc(
        tmp_path, r"^( SG_ Alive : )8(\|4@1\+ \(1,0\) \[0\|15\] \"\"  ECU_1)", r"\g<1>4\2"
    )
    with pytest.raises(ConfigError, match="not a valid strict DBC"):
        FrameCodec(path)
    # A value table that disagrees with the code's states.
    path = edited_dbc(tmp_path, r'^(VAL_ 289 State_A1 0 "OK" 1 )"FAULT"', r'\1"FAILED"')
    with pytest.raises(ConfigError, match="State_A1"):
        FrameCodec(path)


# --- bus load --------------------------------------------------------------------------------


def stuff_bits(bits: list[int]) -> int:
    """Stuff bits a CAN transmitter inserts into ``bits`` (after 5 equal bits, one opposite;
    the stuff bit counts towards the next run)."""
    count, run, last = 0, 0, None
    for bit in bits:
        if bit == last:
            run += 1
        else:
            run, last = 1, bit
        if run == 5:
            count += 1
            run, last = 1, 1 - bit
    return count


def test_worst_case_stuffing_formula_by_exhaustion() -> None:
    # floor((n - 1) / 4) is the maximum over all n-bit sequences.
    for n in range(1, 15):
        worst = max(stuff_bits([(x >> i) & 1 for i in range(n)]) for x in range(1 << n))
        assert worst == (n - 1) // 4, n
    # The stuffed region of an 8-byte base frame is 98 bits: 24 stuff bits at most, reached by
    # 5 equal bits followed by alternating runs of 4.
    pattern = [0] * 5 + [1 - (k // 4) % 2 for k in range(93)]
    assert len(pattern) == 98 and stuff_bits(pattern) == 24


def test_frame_bits_by_hand() -> None:
    sof, ident, rtr, ide, r0, dlc, crc = 1, 11, 1, 1, 1, 4, 15
    crc_delim, ack, ack_delim, eof, ifs = 1, 1, 1, 7, 3
    stuffed = sof + ident + rtr + ide + r0 + dlc + 64 + crc
    nominal = stuffed + crc_delim + ack + ack_delim + eof + ifs
    assert (stuffed, nominal) == (98, 111)
    assert frame_bits(8) == (111, 135)
    assert frame_bits(0) == (47, 47 + 8)
    with pytest.raises(ConfigError):
        frame_bits(9)


def test_bus_load_by_hand(codec: FrameCodec) -> None:
    fast = {0x100: 1000.0, 0x111: 1000.0, 0x112: 1000.0, 0x113: 1000.0}
    slow = {fid: 100.0 for fid in (0x121, 0x122, 0x123, 0x131, 0x132, 0x133)}
    load = bus_load(fast, 1_000_000)
    assert load.frames_per_second == 4000
    assert load.load == pytest.approx(4000 * 111 / 1e6) == pytest.approx(0.444)
    assert load.load_worst == pytest.approx(4000 * 135 / 1e6) == pytest.approx(0.540)
    load = bus_load(slow, 1_000_000)
    assert (load.load, load.load_worst) == pytest.approx((0.0666, 0.081))
    total = bus_load({fid: 1 / t for fid, t in codec.cycle_times().items()}, 1_000_000)
    assert total.frames_per_second == pytest.approx(4600)
    assert (total.load, total.load_worst) == pytest.approx((0.5106, 0.621))
    assert total.max_frames_per_second == pytest.approx(9009.009, rel=1e-6)
    assert total.max_frames_per_second_worst == pytest.approx(7407.407, rel=1e-6)
    assert bus_load({}, 500_000).load == 0.0
    with pytest.raises(ConfigError):
        bus_load(fast, 0)
    with pytest.raises(ConfigError):
        bus_load({0x100: -1.0}, 1_000_000)


def test_the_bus_plan_scales_the_dbc_cycle_times_to_the_frame_period(codec: FrameCodec) -> None:
    sync = codec.frame_id("command")
    at_1ms = plan_bus(codec.cycle_times(), sync, 0.001, 1_000_000)
    assert at_1ms.load.frames_per_second == pytest.approx(4600)  # 4 x 1000 + 6 x 100
    assert at_1ms.load.load_worst == pytest.approx(0.621)
    assert at_1ms.refusal(0.80) is None
    # The VM's 80 ms: every frame keeps its ratio to the SYNC (status every 10 SYNCs).
    at_80ms = plan_bus(codec.cycle_times(), sync, 0.08, 1_000_000)
    assert at_80ms.load.frames_per_second == pytest.approx(4600 / 80)
    assert "57.5 frames/s at a frame period of 80 ms: 0.6% of 1,000,000" in at_80ms.describe()
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="frame_period: expected seconds > 0"):
            plan_bus(codec.cycle_times(), sync, bad, 1_000_000)
    with pytest.raises(ConfigError, match="command_id: expected one of the frames given"):
        plan_bus(codec.cycle_times(), 0x7FF, 0.001, 1_000_000)


def test_a_bus_plan_over_its_limit_is_refused_with_what_would_fit(codec: FrameCodec) -> None:
    sync = codec.frame_id("command")
    slow = plan_bus(codec.cycle_times(), sync, 0.001, 500_000)
    message = slow.refusal(0.80)
    assert message is not None
    # 4,600 frames/s x 135 bits worst case / 500 kbit/s = 124.2 %: 1.55 times the limit.
    for figure in ("4,600 frames/s", "500,000 bit/s to 124.2%", "(102.1% without)",
                   "limit of 80%", "frame period of at least 1.55 ms",
                   "bit rate of at least 776,250 bit/s"):  # fmt: skip
        assert figure in message, (figure, message)
    # Where even classic CAN's 1 Mbit/s is too slow, it says so instead of naming a bit rate.
    tight = plan_bus(codec.cycle_times(), sync, 0.001, 1_000_000).refusal(0.50)
    assert tight is not None
    assert "1,242,000 bit/s, more than classic CAN's 1,000,000: no bit rate fits" in tight
    assert "frame period of at least 1.24 ms" in tight
    # Exactly at the limit it fits.
    assert slow.refusal(slow.load.load_worst) is None


def test_status_carries_the_per_cycle_decision_in_test_failed(
    codec: FrameCodec, db: cantools.database.can.Database
) -> None:
    states = {1: AgentState.FAULT, 2: AgentState.OK, 3: AgentState.FAULT}
    for test_failed in (0, 0b001, 0b100, 0b111):
        encoded = codec.encode_status(2, 7, 3, states, test_failed=test_failed)
        frame = codec.decode(encoded.message)
        assert isinstance(frame, StatusFrame)
        assert (frame.test_failed, frame.fault_mask) == (test_failed, 0b101)
        decoded = reference(db, 0x122, encoded.message.data)
        assert (decoded["TestFailed"], decoded["FaultMask"]) == (test_failed, 0b101)
    # the frame has a slot per monitored agent, so a bit for any other agent is the sender's bug
    with pytest.raises(BadFrameError, match=r"TestFailed: expected bits of the agents \[1, 2, 3\]"):
        codec.encode_status(2, 7, 3, states, test_failed=0b1000)
