"""The fault injector on buses: between two python-can ``virtual`` channels (``InjectRouter``),
on one channel, through ``hil-fdi inject``, and on the embedded bus from a scenario's
``bus_faults:``, where the gateways' verdicts are decoded from their GW_Status frames with
cantools (``status_tap``), not read from the gateways.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import threading
import time
from collections.abc import Iterator

import can
import pytest
from status_tap import StatusTap

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import BadFrameError, PositionFrame
from gateway.cli import main
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.inject import InjectRouter
from gateway.runtime.rig import build_and_run
from gateway.sim.bus_faults import BusFaultRule, FaultInjector
from gateway.store.config import scenario_from_mapping
from gateway.synthesis.design import FilterDesign

CODEC = FrameCodec()
SYNC = CODEC.frame_id("command")
POS = {j: CODEC.frame_id("position", j) for j in (1, 2, 3)}
T = 0.001
_names = itertools.count()


@contextlib.contextmanager
def _buses(n: int) -> Iterator[list[can.BusABC]]:
    """``n`` bus objects on ``virtual`` channels a and b of this test: [ECU side (a), router
    on a, router on b, gateway side (b)] for n = 4."""
    tag = f"test-inject-{threading.get_ident()}-{next(_names)}"
    channels = ["a", "a", "b", "b"][:n]
    buses = [
        can.Bus(interface="virtual", channel=f"{tag}-{c}", receive_own_messages=False)
        for c in channels
    ]
    try:
        yield buses
    finally:
        for bus in buses:
            bus.shutdown()


def _cycle(k: int) -> list[can.Message]:
    """The SYNC of cycle ``k`` and the three positions answering it."""
    sync = CODEC.encode_command(k, k % 16, {1: 0.1, 2: 0.2, 3: 0.3}).message
    return [sync] + [CODEC.encode_position(j, k, k % 16, 0, 1e-9 * k).message for j in (1, 2, 3)]


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    msg = bus.recv(timeout=0)
    while msg is not None:
        out.append(msg)
        msg = bus.recv(timeout=0)
    return out


def _route(
    rules: list[BusFaultRule], cycles: int
) -> tuple[list[tuple[int, can.Message]], InjectRouter]:
    """Cycles of frames sent on channel a, routed to b through ``rules``; what b received,
    with the cycle in which it came."""
    with _buses(4) as (ecus, on_a, on_b, gateways):
        injector: FaultInjector[can.Message] = FaultInjector(rules, editor=CODEC)
        router = InjectRouter(on_a, on_b, injector, SYNC)
        seen: list[tuple[int, can.Message]] = []
        for k in range(cycles):
            for msg in _cycle(k):
                ecus.send(msg)
            router.step(k * T)
            seen += [(k, m) for m in _drain(gateways)]
        return seen, router


def _positions(seen: list[tuple[int, can.Message]], j: int) -> list[tuple[int, int]]:
    """(cycle received, cycle the frame carries) of agent ``j``'s position frames."""
    out = []
    for k, m in seen:
        if m.arbitration_id == POS[j]:
            frame = CODEC.decode(m)
            assert isinstance(frame, PositionFrame)
            out.append((k, frame.cycle))
    return out


# --- between two buses ----------------------------------------------------------------------


def test_a_route_without_a_matching_rule_forwards_every_frame_unchanged_in_order() -> None:
    rules = [BusFaultRule(kind="drop", frame="ECU_Position_1", from_cycle=100)]
    seen, router = _route(rules, 20)
    expected = [m for k in range(20) for m in _cycle(k)]
    assert [(m.arbitration_id, bytes(m.data)) for _, m in seen] == [
        (m.arbitration_id, bytes(m.data)) for m in expected
    ]
    counts = router.counts
    assert (counts.received, counts.sent, counts.cycles) == (80, 80, 20)


def test_drop_and_delay_between_two_buses() -> None:
    rules = [
        BusFaultRule(kind="drop", frame="ECU_Position_2", from_cycle=5, until_cycle=8),
        BusFaultRule(kind="delay", frame="ECU_Position_3", cycles=2, every=4),
        BusFaultRule(kind="delay", frame="ECU_Position_1", ms=3.0, from_cycle=10, until_cycle=11),
    ]
    seen, router = _route(rules, 20)
    assert _positions(seen, 2) == [(k, k) for k in range(20) if not 5 <= k < 8]
    # Every 4th frame of agent 3 (cycles 0, 4, ... 16) two cycles late, each after the SYNC
    # of the cycle it was due in; none left over.
    late3 = [(k, c) for k, c in _positions(seen, 3) if k != c]
    assert late3 == [(c + 2, c) for c in (0, 4, 8, 12, 16)]
    assert sorted(c for _, c in _positions(seen, 3)) == list(range(20))
    # Agent 1's frame of cycle 10 at 10 ms + 3 ms: with the SYNC of cycle 13.
    assert [(k, c) for k, c in _positions(seen, 1) if k != c] == [(13, 10)]
    order = [m.arbitration_id for k, m in seen if k == 13]
    assert order[:2] == [SYNC, POS[1]]  # forwarded as the router woke up for the SYNC
    drop, delay3, delay1 = router.rule_counts
    assert (drop.matched, drop.dropped) == (3, 3)
    assert (delay3.matched, delay3.applied, delay3.delayed, delay3.undelivered) == (20, 5, 5, 0)
    assert (delay1.delayed, delay1.undelivered) == (1, 0)
    assert router.counts.sent == 80 - 3


def test_duplicate_freeze_corrupt_replace_between_two_buses_are_what_the_gateway_sees() -> None:
    rules = [
        BusFaultRule(kind="duplicate", frame="ECU_Position_1", from_cycle=2, until_cycle=3),
        BusFaultRule(kind="freeze_alive", frame="ECU_Position_2", from_cycle=2, until_cycle=5),
        BusFaultRule(kind="corrupt_crc", frame="FCC_Command", from_cycle=3, until_cycle=4),
        BusFaultRule(
            kind="replace", frame="ECU_Position_3", signal="Position", value=-1e-8, from_cycle=4
        ),
    ]
    seen, router = _route(rules, 6)
    by_cycle = {k: [m for c, m in seen if c == k] for k in range(6)}
    assert [m.arbitration_id for m in by_cycle[2]] == [SYNC, POS[1], POS[1], POS[2], POS[3]]
    assert by_cycle[2][1].data == by_cycle[2][2].data
    alive2 = [CODEC.decode(m).alive for _, m in seen if m.arbitration_id == POS[2]]  # type: ignore[union-attr]
    assert alive2 == [0, 1, 2, 2, 2, 5]
    sync3 = by_cycle[3][0]
    with pytest.raises(BadFrameError) as exc:
        CODEC.decode(sync3)
    assert exc.value.kind == "crc"
    positions3 = [CODEC.decode(m) for _, m in seen if m.arbitration_id == POS[3]]
    assert [p.position for p in positions3[4:]] == pytest.approx([-1e-8, -1e-8], abs=1e-16)  # type: ignore[union-attr]
    assert [p.cycle for p in positions3] == list(range(6))  # type: ignore[union-attr]
    dup, freeze, crc, replace = router.rule_counts
    assert (dup.duplicated, freeze.modified, crc.modified, replace.modified) == (1, 3, 1, 2)


def test_a_single_bus_only_gets_the_added_frames() -> None:
    with _buses(2) as (ecus, on_a):
        rules = [
            BusFaultRule(kind="duplicate", frame="ECU_Position_1", copies=2, until_cycle=1),
            BusFaultRule(kind="freeze_alive", frame="ECU_Position_2", alive=0, from_cycle=3),
        ]
        injector: FaultInjector[can.Message] = FaultInjector(rules, editor=CODEC, removes=False)
        router = InjectRouter(on_a, None, injector, SYNC)
        added: list[tuple[int, can.Message]] = []
        for k in range(5):
            for msg in _cycle(k):
                ecus.send(msg)
            router.step(k * T)
            added += [(k, m) for m in _drain(ecus)]  # the ECU side hears the injector
    assert [(k, m.arbitration_id) for k, m in added] == [
        (0, POS[1]),
        (0, POS[1]),
        (3, POS[2]),
        (4, POS[2]),
    ]
    forged = [CODEC.decode(m) for k, m in added if k >= 3]
    assert [(f.cycle, f.alive) for f in forged] == [(3, 0), (4, 0)]  # type: ignore[union-attr]
    assert router.counts.sent == 4


# --- the command line -----------------------------------------------------------------------


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def test_inject_help_says_what_it_does_on_one_bus_and_on_two() -> None:
    code, out, _ = _cli(["inject", "--help"])
    assert code == 0
    for words in (
        "--to-interface",
        "--to-channel",
        "--both-ways",
        "--faults FILE",
        "--rule YAML",
        "like cangw",
        "drop and delay",
        "are refused there",
        "freeze_alive",
        "corrupt_crc",
        "replace",
        "flood",
    ):
        assert words in out, words


def test_inject_refuses_drop_on_one_bus_and_a_bad_rule_before_opening_a_bus() -> None:
    base = ["inject", "--interface", "virtual", "--channel", f"never-{threading.get_ident()}"]
    code, _, err = _cli([*base, "--rule", "{kind: drop, frame: ECU_Position_2}"])
    assert code == 2
    assert "bus_faults.drop ECU_Position_2: expected a route between two buses" in err
    code, _, err = _cli([*base, "--rule", "{kind: delay, frame: ECU_Position_2, cycles: 0}"])
    assert code == 2
    assert "--rule 1.delay ECU_Position_2.cycles: expected an integer >= 1, got 0" in err
    code, _, err = _cli(base)
    assert code == 2 and "rules: expected at least one" in err


def test_inject_floods_one_bus_and_prints_what_each_rule_did() -> None:
    channel = f"test-inject-cli-{threading.get_ident()}"
    with can.Bus(interface="virtual", channel=channel, receive_own_messages=False) as listener:
        code, out, _ = _cli(
            [
                "inject",
                "--interface",
                "virtual",
                "--channel",
                channel,
                "--rule",
                "{kind: flood, frame: 0x050, rate_hz: 1000, duration_s: 0.05, payload: '0102'}",
                "--duration",
                "0.1",
            ]
        )
        got = _drain(listener)
    assert code == 0, out
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x050, b"\x01\x02")] * 50
    assert "flood 0x050, 1000 frames/s for 0.05 s" in out
    (row,) = [line for line in out.splitlines() if line.lstrip().startswith("flood 0x050")]
    assert row.split()[-2] == "50"  # the flooded column


def test_inject_routes_between_two_buses_drops_by_rule_and_forwards_back() -> None:
    """``hil-fdi inject --to-channel --both-ways`` as a process would run it: the frames sent
    on the first bus reach the second through the rules (agent 2's positions dropped), and a
    frame sent on the second comes back to the first unchanged."""
    tag = f"test-inject-route-{threading.get_ident()}"
    a, b = f"{tag}-a", f"{tag}-b"
    sent = [m for k in range(5) for m in _cycle(k)]
    answer = can.Message(arbitration_id=0x121, data=bytes(range(8)), is_extended_id=False)
    with (
        can.Bus(interface="virtual", channel=a, receive_own_messages=False) as ecus,
        can.Bus(interface="virtual", channel=b, receive_own_messages=False) as gateways,
    ):

        def drive() -> None:
            # Once the injector's bus objects are on both channels, the rig's frames go out.
            channels = can.interfaces.virtual.channels
            while not (len(channels.get(a, [])) == len(channels.get(b, [])) == 2):
                time.sleep(0.005)
            for msg in sent:
                ecus.send(msg)
            gateways.send(answer)

        driver = threading.Thread(target=drive)
        driver.start()
        code, out, err = _cli(
            [
                "inject",
                "--interface",
                "virtual",
                "--channel",
                a,
                "--to-channel",
                b,
                "--both-ways",
                "--rule",
                "{kind: drop, frame: ECU_Position_2}",
                "--duration",
                "3",
            ]
        )
        driver.join()
        routed, back = _drain(gateways), _drain(ecus)
    assert code == 0, err
    assert f"routing Virtual bus channel {a} -> Virtual bus channel {b} (and back" in err
    kept = [m for m in sent if m.arbitration_id != POS[2]]
    assert [(m.arbitration_id, bytes(m.data)) for m in routed] == [
        (m.arbitration_id, bytes(m.data)) for m in kept
    ]
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(0x121, bytes(range(8)))]
    assert "inject: 20 frames received, 15 sent, 1 forwarded back, 5 SYNCs" in out
    (row,) = [line for line in out.splitlines() if line.lstrip().startswith("drop ")]
    assert "5" in row.split()  # the five position frames of agent 2


# --- on the embedded bus, from a scenario ------------------------------------------------


def _embedded(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    rules: list[dict[str, object]],
    duration: float = 0.6,
) -> tuple[StatusTap, tuple[object, ...], list[can.Message]]:
    scenario = scenario_from_mapping(
        {"name": "bus faults", "duration": duration, "seed": 3, "bus_faults": rules}
    )
    tap = StatusTap()
    frames: list[can.Message] = []
    run = build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        channel=f"test-inject-embedded-{threading.get_ident()}",
        listeners=[tap],
        log=frames.append,
    )
    return tap, run.bus_faults, frames


def _per_cycle(tap: StatusTap, gateway: int, agent: int, cycles: int) -> list[str]:
    """The state each cycle, as the last status frame of ``gateway`` said it."""
    states = ["-"] * cycles
    for (start, state), (end, _) in itertools.pairwise([*tap.states(gateway, agent), (cycles, "")]):
        states[start:end] = [state] * (end - start)
    return states


@pytest.mark.parametrize(
    ("kind", "bad"),
    [("corrupt_crc", range(400, 410)), ("freeze_alive", range(401, 411))],
)
def test_a_burst_of_bad_position_frames_is_data_invalid_never_fault(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    kind: str,
    bad: range,
) -> None:
    """ECU 3's frames of cycles 400-409 with a bad CRC, or with the alive counter of 400:
    every gateway reports agent 3 DATA_INVALID for exactly those cycles (a frozen counter:
    401-409, and 410, whose counter jumps back), gateway 3 every agent (without its own
    position no component is evaluated), and no gateway reports FAULT."""
    tap, counts, _ = _embedded(
        system,
        designs,
        thresholds,
        [{"kind": kind, "frame": "ECU_Position_3", "from_cycle": 400, "until_cycle": 410}],
    )
    (c,) = counts
    assert (c.matched, c.applied, c.modified) == (10, 10, 10)  # type: ignore[attr-defined]
    for gateway in system.agent_ids:
        for agent in system.agent_ids:
            states = _per_cycle(tap, gateway, agent, 600)
            assert "FAULT" not in states, (gateway, agent)
            invalid = [k for k, s in enumerate(states) if s == "DATA_INVALID"]
            hit = agent == 3 or gateway == 3
            assert invalid == (list(bad) if hit else []), (gateway, agent, invalid)
            assert states[300:400] == ["OK"] * 100
            assert states[-1] == "OK", (gateway, agent, states[-50:])


def test_a_replaced_position_passes_e2e_and_is_a_fault(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    """The same burst as a value (re-encoded, correct CRC): never DATA_INVALID, and every
    gateway's decision fails on agent 3 within the burst (FAULT, TestFailed)."""
    tap, _, frames = _embedded(
        system,
        designs,
        thresholds,
        [
            {
                "kind": "replace",
                "frame": "ECU_Position_3",
                "signal": "Position",
                "value": 4e-8,
                "from_cycle": 400,
                "until_cycle": 410,
            }
        ],
    )
    replaced = [CODEC.decode(m) for m in frames if m.arbitration_id == POS[3]]  # every CRC passes
    assert [p.position for p in replaced[400:410]] == pytest.approx([4e-8] * 10, abs=1e-16)  # type: ignore[union-attr]
    for gateway in system.agent_ids:
        history = tap.history(gateway, 3)
        assert all(state != "DATA_INVALID" for _, state, _ in history)
        raised = [k for k, state, failed in history if state == "FAULT" and failed]
        assert raised and 400 <= raised[0] < 410, (gateway, history[35:50])


def test_a_flood_on_the_embedded_bus_is_sent_at_its_rate_and_hurts_no_verdict(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    tap, counts, frames = _embedded(
        system,
        designs,
        thresholds,
        [
            {
                "kind": "flood",
                "frame": "0x050",
                "rate_hz": 5000,
                "from_s": 0.3,
                "duration_s": 0.02,
                "payload": "FFFFFFFFFFFFFFFF",
            },
            {"kind": "drop", "frame": "GW_Status_1", "from_cycle": 500},
        ],
    )
    flood, drop = counts
    assert flood.flooded == 100  # type: ignore[attr-defined]
    sync_times = [m.timestamp for m in frames if m.arbitration_id == SYNC]
    start = sync_times[0]
    flooded = [m for m in frames if m.arbitration_id == 0x050]
    assert len(flooded) == 100 and {bytes(m.data) for m in flooded} == {b"\xff" * 8}
    # Due at 300.0, 300.2, ... 319.8 ms; each goes out right after the first SYNC at or
    # after its time: 1 with the SYNC of cycle 300, then 5 a cycle, the last 4 with 320.
    cycles = [int((m.timestamp - start) / T) for m in flooded]
    assert cycles == [300] + [k for k in range(301, 320) for _ in range(5)] + [320] * 4
    assert all(a.timestamp < b.timestamp for a, b in itertools.pairwise(frames))
    # The status frames of gateway 1 stop at cycle 500; the verdicts stay OK throughout.
    assert max(c for c, _ in tap.states(1, 1)) < 500
    assert drop.dropped >= 10  # type: ignore[attr-defined]
    for gateway in system.agent_ids:
        for agent in system.agent_ids:
            states = _per_cycle(tap, gateway, agent, 600)
            assert set(states[300:]) <= {"OK"}, (gateway, agent)
