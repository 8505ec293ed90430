"""The bus-fault injector alone: rules in, frames out, no bus and no clock.

Frames are made with the project's codec and what comes out is decoded twice: by the codec
(what a gateway sees: a CRC failure, a frozen alive counter, a value) and, for the values,
by cantools from the DBC.
"""

from __future__ import annotations

import math

import cantools
import pytest

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.bus.frames import BadFrameError, PositionFrame
from gateway.errors import ConfigError
from gateway.sim.bus_faults import BusFaultRule, FaultInjector, RawFrame
from gateway.sim.scenario import Scenario
from gateway.store.config import bus_fault_from_text, scenario_from_mapping

CODEC = FrameCodec()
POS2 = CODEC.frame_id("position", 2)
SYNC = CODEC.frame_id("command")
T = 0.001


def _position(k: int, agent: int = 2) -> RawFrame:
    msg = CODEC.encode_position(agent, k, k % 16, 0, 1e-6 * k).message
    return RawFrame(msg.arbitration_id, bytes(msg.data))


def _play(
    injector: FaultInjector[int], cycles: int, agent: int = 2
) -> list[tuple[int, RawFrame, int | None]]:
    """(cycle sent, frame, tag = cycle it was made in) of one position frame a cycle, the due
    frames first in each cycle, as the embedded bus does."""
    out: list[tuple[int, RawFrame, int | None]] = []
    for k in range(cycles):
        out += [(k, f, tag) for f, tag in injector.due(k, k * T)]
        out += [(k, f, tag) for f, tag in injector.offer(_position(k, agent), k, k, k * T)]
    return out


def _rule(**kwargs: object) -> BusFaultRule:
    return BusFaultRule(**kwargs)  # type: ignore[arg-type]


# --- specs --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"kind": "smash", "frame": 1},
            "bus_faults.kind: expected one of ['drop', 'delay', 'duplicate', 'freeze_alive',"
            " 'corrupt_crc', 'replace', 'flood'], got 'smash'",
        ),
        (
            {"kind": "drop", "frame": 0x800},
            "bus_faults.frame: expected a DBC frame name or an 11-bit id 0..0x7FF, got 2048",
        ),
        (
            {"kind": "drop", "frame": 1, "from_cycle": 5, "until_cycle": 5},
            "bus_faults.drop 0x001.until_cycle: expected more than from_cycle = 5, got 5",
        ),
        (
            {"kind": "drop", "frame": 1, "from_s": -1.0},
            "bus_faults.drop 0x001.from_s: expected a time >= 0 s, got -1.0",
        ),
        (
            {"kind": "drop", "frame": 1, "probability": 0.0},
            "bus_faults.drop 0x001.probability: expected a number in (0, 1], got 0.0",
        ),
        (
            {"kind": "drop", "frame": 1, "every": 0},
            "bus_faults.drop 0x001.every: expected an integer >= 1, got 0",
        ),
        (
            {"kind": "drop", "frame": "X", "cycles": 2},
            "bus_faults.drop X.cycles: expected no cycles for kind drop (it takes no"
            " parameters), got 2",
        ),
        (
            {"kind": "delay", "frame": "X"},
            "bus_faults.delay X: expected exactly one of cycles and ms for kind delay, got"
            " cycles=None, ms=None",
        ),
        (
            {"kind": "delay", "frame": "X", "cycles": 0},
            "bus_faults.delay X.cycles: expected an integer >= 1, got 0",
        ),
        (
            {"kind": "delay", "frame": "X", "ms": math.inf},
            "bus_faults.delay X.ms: expected a number of ms > 0, got inf",
        ),
        (
            {"kind": "corrupt_crc", "frame": "X", "xor": 0},
            "bus_faults.corrupt_crc X.xor: expected an integer 1..255, got 0",
        ),
        (
            {"kind": "replace", "frame": "X", "signal": "CRC", "value": 1.0},
            "bus_faults.replace X.signal: expected a signal other than CRC (the CRC is"
            " recomputed; to break it use kind corrupt_crc), got 'CRC'",
        ),
        (
            {"kind": "replace", "frame": "X", "signal": "Position"},
            "bus_faults.replace X.value: expected a finite number, got None",
        ),
        (
            {"kind": "flood", "frame": 5},
            "bus_faults.flood 0x005.rate_hz: expected a rate in frames/s > 0, got None",
        ),
        (
            {"kind": "flood", "frame": 5, "rate_hz": 10.0, "payload": bytes(9)},
            "bus_faults.flood 0x005.payload: expected 0..8 bytes, got " + repr(bytes(9)),
        ),
        (
            {"kind": "flood", "frame": 5, "rate_hz": 10.0, "every": 2},
            "bus_faults.flood 0x005: expected no every/probability for kind flood (it sends at"
            " rate_hz), got every=2, probability=1.0",
        ),
    ],
)
def test_bad_rules_are_refused_naming_field_expectation_and_value(
    kwargs: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        _rule(**kwargs)
    assert str(exc.value) == message


@pytest.mark.parametrize(
    ("rule", "message"),
    [
        (
            _rule(kind="drop", frame="ECU_Position_9"),
            "frame: expected one of FCC_Command, ECU_Position_1, GW_Status_1, GW_Residual_1,"
            " ECU_Position_2, GW_Status_2, GW_Residual_2, ECU_Position_3, GW_Status_3,"
            " GW_Residual_3, FDI_Consensus, got 'ECU_Position_9'",
        ),
        (
            _rule(kind="replace", frame="ECU_Position_2", signal="Speed", value=1.0),
            "ECU_Position_2.signal: expected one of Alive, Status, Cycle, Position, got 'Speed'",
        ),
        (
            _rule(kind="replace", frame="ECU_Position_2", signal="Status", value=3.0),
            "ECU_Position_2.Status: expected one of 0, 1, 2, got 3.0",
        ),
        (
            _rule(kind="replace", frame="FCC_Command", signal="U1", value=2.0),
            "FCC_Command.U1: expected a value in [-1.365, 1.365], got 2.0",
        ),
        (
            _rule(kind="freeze_alive", frame="ECU_Position_2", alive=16),
            "ECU_Position_2.Alive: expected a value in [0, 15], got 16",
        ),
        (
            _rule(kind="freeze_alive", frame="GW_Residual_1"),
            "GW_Residual_1.signal: expected one of Cycle, R1, R2, R3, got 'Alive'",
        ),
        (
            _rule(kind="corrupt_crc", frame="GW_Residual_1"),
            "GW_Residual_1: expected a frame with an E2E CRC, got none",
        ),
        (
            _rule(kind="corrupt_crc", frame=0x050),
            "frame 0x050: expected a frame of the DBC's agents [1, 2, 3] (only those can be"
            " edited), got a foreign id",
        ),
    ],
)
def test_rules_the_bus_definition_cannot_carry_are_refused(
    rule: BusFaultRule, message: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        FaultInjector([rule], editor=CODEC)
    assert str(exc.value) == message


def test_on_one_bus_drop_and_delay_are_refused_and_say_why() -> None:
    for rule in (
        _rule(kind="drop", frame="ECU_Position_2"),
        _rule(kind="delay", frame="ECU_Position_2", ms=1.0),
    ):
        with pytest.raises(ConfigError) as exc:
            FaultInjector([rule], editor=CODEC, removes=False)
        assert str(exc.value) == (
            f"bus_faults.{rule.kind} ECU_Position_2: expected a route between two buses for"
            f" kind {rule.kind}, got a single bus: a node on a bus cannot remove or hold back"
            " another node's frame, it can only add frames (duplicate, freeze_alive,"
            " corrupt_crc, replace, flood)"
        )


def test_a_scenario_and_a_command_line_rule_load_the_same_schema() -> None:
    scenario = scenario_from_mapping(
        {
            "duration": 1.0,
            "bus_faults": [
                {"kind": "delay", "frame": "ECU_Position_2", "cycles": 2, "from_cycle": 10},
                {"kind": "flood", "frame": "0x050", "rate_hz": 1000, "payload": "DE AD"},
            ],
        }
    )
    assert isinstance(scenario, Scenario)
    assert scenario.bus_faults == (
        _rule(kind="delay", frame="ECU_Position_2", cycles=2, from_cycle=10),
        _rule(kind="flood", frame=0x050, rate_hz=1000.0, payload=b"\xde\xad"),
    )
    assert (
        bus_fault_from_text("{kind: delay, frame: ECU_Position_2, cycles: 2, from_cycle: 10}")
        == (scenario.bus_faults[0])
    )
    with pytest.raises(ConfigError) as exc:
        scenario_from_mapping(
            {"duration": 1.0, "bus_faults": [{"kind": "drop", "frame": 1}, {"kind": "drop"}]}
        )
    assert str(exc.value) == "bus_faults[1]: missing required field 'frame'"
    with pytest.raises(ConfigError) as exc:
        scenario_from_mapping(
            {"duration": 1.0, "bus_faults": [{"kind": "delay", "frame": 1, "cycles": 0}]}
        )
    assert str(exc.value) == ("bus_faults[0].delay 0x001.cycles: expected an integer >= 1, got 0")
    with pytest.raises(ConfigError) as exc:
        bus_fault_from_text("{kind: flood, frame: 1, rate_hz: 1, payload: 0102}", "--rule 1")
    assert str(exc.value) == (
        "--rule 1.payload: expected hex data bytes as a string, e.g. '0102' in quotes, got 66"
    )
    with pytest.raises(ConfigError) as exc:
        bus_fault_from_text("{kind: drop, frame: 1, when: 3}", "--rule 1")
    assert str(exc.value).startswith("--rule 1: unknown fields ['when']; known: [")


# --- each kind ------------------------------------------------------------------------------


def test_drop_takes_the_frames_of_its_window_and_no_other() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="drop", frame="ECU_Position_2", from_cycle=3, until_cycle=6)], editor=CODEC
    )
    sent = _play(injector, 10)
    assert [tag for _, _, tag in sent] == [0, 1, 2, 6, 7, 8, 9]
    assert all(f == _position(tag) for _, f, tag in sent if tag is not None)
    (c,) = injector.counts
    assert (c.matched, c.applied, c.dropped) == (3, 3, 3)


def test_other_ids_pass_unchanged_as_the_same_object() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="drop", frame="ECU_Position_2")], editor=CODEC
    )
    frame = _position(4, agent=1)
    assert not injector.watches(frame.frame_id)
    ((out, tag),) = injector.offer(frame, 4, 4, 4 * T)
    assert out is frame and tag == 4
    assert injector.counts[0].matched == 0


def test_delay_by_cycles_sends_after_the_sync_of_the_cycle_due_in_hold_order() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="delay", frame="ECU_Position_2", cycles=2, from_cycle=3, until_cycle=5)],
        editor=CODEC,
    )
    sent = _play(injector, 8)
    assert [(k, tag) for k, _, tag in sent] == [
        (0, 0),
        (1, 1),
        (2, 2),
        (5, 3),  # due at 3 + 2, before cycle 5's own frame
        (5, 5),
        (6, 4),
        (6, 6),
        (7, 7),
    ]
    (c,) = injector.counts
    assert (c.matched, c.delayed, c.undelivered) == (2, 2, 0)


def test_delay_by_ms_is_due_at_its_time_and_held_frames_are_counted_at_the_end() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="delay", frame=POS2, ms=2.5)], editor=CODEC
    )
    frame = _position(0)
    assert injector.offer(frame, 0, 0, 0.0100) == []
    assert injector.next_due() == pytest.approx(0.0125)
    assert injector.due(99, 0.0124) == []
    assert injector.counts[0].undelivered == 1
    assert injector.due(0, 0.0125) == [(frame, 0)]
    assert injector.counts[0].undelivered == 0


def test_duplicate_sends_identical_copies_right_after_the_frame() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="duplicate", frame="ECU_Position_2", copies=2, every=3)], editor=CODEC
    )
    sent = _play(injector, 7)
    assert [tag for _, _, tag in sent] == [0, 0, 0, 1, 2, 3, 3, 3, 4, 5, 6, 6, 6]
    assert all(f == _position(tag) for _, f, tag in sent if tag is not None)
    assert len({id(f) for _, f, _ in sent}) == len(sent)  # each one a frame of its own
    (c,) = injector.counts
    assert (c.matched, c.applied, c.duplicated) == (7, 3, 6)


def test_freeze_alive_holds_the_counter_and_recomputes_the_crc() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="freeze_alive", frame="ECU_Position_2", from_cycle=2, until_cycle=6)],
        editor=CODEC,
    )
    sent = _play(injector, 8)
    decoded = [CODEC.decode(_msg(f)) for _, f, _ in sent]  # every CRC passes
    assert all(isinstance(d, PositionFrame) for d in decoded)
    assert [d.alive for d in decoded] == [0, 1, 2, 2, 2, 2, 6, 7]  # type: ignore[union-attr]
    assert [d.cycle for d in decoded] == list(range(8))  # type: ignore[union-attr]
    assert injector.counts[0].modified == 4
    held: FaultInjector[int] = FaultInjector(
        [_rule(kind="freeze_alive", frame="ECU_Position_2", alive=9)], editor=CODEC
    )
    assert {CODEC.decode(_msg(f)).alive for _, f, _ in _play(held, 5)} == {9}  # type: ignore[union-attr]


def test_corrupt_crc_fails_the_gateways_crc_check_and_changes_nothing_else() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [_rule(kind="corrupt_crc", frame="ECU_Position_2", xor=0x0F)], editor=CODEC
    )
    original = _position(5)
    ((bad, _),) = injector.offer(original, 5, 5, 5 * T)
    assert bad.data[0] == original.data[0] ^ 0x0F and bad.data[1:] == original.data[1:]
    with pytest.raises(BadFrameError) as exc:
        CODEC.decode(_msg(bad))
    assert exc.value.kind == "crc"


def test_replace_sets_the_value_with_a_correct_crc() -> None:
    db = cantools.database.load_file(str(default_dbc_path()), strict=True)
    injector: FaultInjector[int] = FaultInjector(
        [
            _rule(kind="replace", frame="ECU_Position_2", signal="Position", value=0.0123),
            _rule(kind="replace", frame="ECU_Position_2", signal="Status", value=2),
        ],
        editor=CODEC,
    )
    original = _position(5)
    ((out, _),) = injector.offer(original, 5, 5, 5 * T)
    frame = CODEC.decode(_msg(out))
    assert isinstance(frame, PositionFrame)
    assert frame.position == pytest.approx(0.0123, abs=1e-11)
    assert (frame.status, frame.cycle, frame.alive) == (2, 5, 5)
    signals = db.get_message_by_name("ECU_Position_2").decode(out.data, decode_choices=False)
    assert signals["Position"] == pytest.approx(0.0123, abs=1e-11)
    assert signals["Status"] == 2 and signals["Cycle"] == 5


def test_probability_is_seeded_and_hits_about_that_fraction() -> None:
    def hits(seed: int) -> list[int | None]:
        injector: FaultInjector[int] = FaultInjector(
            [_rule(kind="drop", frame=POS2, probability=0.3, seed=seed)], editor=CODEC
        )
        kept = {tag for _, _, tag in _play(injector, 4000)}
        return [k for k in range(4000) if k not in kept]

    a = hits(11)
    assert a == hits(11) and a != hits(12)
    n, p = 4000, 0.3
    assert abs(len(a) - n * p) <= 5 * math.sqrt(n * p * (1 - p))


def test_flood_sends_at_its_rate_for_its_duration() -> None:
    rule = _rule(kind="flood", frame=0x050, rate_hz=2000.0, from_s=0.010, duration_s=0.005)
    injector: FaultInjector[int] = FaultInjector([rule])
    out: list[tuple[int, RawFrame]] = []
    for k in range(30):
        out += [(k, f) for f, tag in injector.due(k, k * T) if tag is None]
    # 2 frames a millisecond from 10 ms for 5 ms: 10 frames, at 10.0, 10.5, ... 14.5 ms.
    assert [k for k, _ in out] == [10, 11, 11, 12, 12, 13, 13, 14, 14, 15]
    assert {(f.frame_id, f.data) for _, f in out} == {(0x050, bytes(8))}
    (c,) = injector.counts
    assert c.flooded == 10


def test_on_one_bus_only_the_additions_come_out() -> None:
    injector: FaultInjector[int] = FaultInjector(
        [
            _rule(kind="duplicate", frame="ECU_Position_2", from_cycle=1, until_cycle=2),
            _rule(kind="corrupt_crc", frame="ECU_Position_2", from_cycle=3, until_cycle=4),
        ],
        editor=CODEC,
        removes=False,
    )
    sent = _play(injector, 5)
    assert [(k, f.data == _position(k).data) for k, f, _ in sent] == [(1, True), (3, False)]


def _msg(frame: RawFrame):  # type: ignore[no-untyped-def]
    import can

    return can.Message(arbitration_id=frame.frame_id, is_extended_id=False, data=frame.data)


def test_every_kind_describes_itself_for_the_summary() -> None:
    rules = [
        _rule(kind="drop", frame="ECU_Position_2", from_cycle=3, until_cycle=6),
        _rule(kind="delay", frame=POS2, ms=2.5, probability=0.5, seed=4),
        _rule(kind="delay", frame=POS2, cycles=2, every=3),
        _rule(kind="duplicate", frame=POS2),
        _rule(kind="freeze_alive", frame=POS2, from_s=1.0),
        _rule(kind="corrupt_crc", frame=POS2, xor=1),
        _rule(kind="replace", frame=POS2, signal="Position", value=0.5),
        _rule(kind="flood", frame=0x050, rate_hz=5000.0, duration_s=0.1),
    ]
    assert [r.describe() for r in rules] == [
        "drop ECU_Position_2, cycles 3..6",
        "delay 0x112, p 0.5 seed 4, by 2.5 ms",
        "delay 0x112, every 3, by 2 cycles",
        "duplicate 0x112, copies 1",
        "freeze_alive 0x112, 1..end s, alive of the first frame",
        "corrupt_crc 0x112, xor 0x01",
        "replace 0x112, Position = 0.5",
        "flood 0x050, 5000 frames/s for 0.1 s",
    ]
