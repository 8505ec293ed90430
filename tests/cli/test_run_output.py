"""What a run says while it goes on (each verdict change, a status line with the real-time
factor) and, after a failed diagnosis, why: on frames made with the codec, as on the bus."""

from __future__ import annotations

import io
from pathlib import Path

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import AgentState
from gateway.cli._output import VerdictEvents, failure_causes
from gateway.model.system import SystemConfig
from gateway.runtime.node import StatusObserver

OK, FAULT, LOST, NR = AgentState.OK, AgentState.FAULT, AgentState.COMM_LOST, AgentState.NOT_READY
ZERO = {1: 0.0, 2: 0.0, 3: 0.0}


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_each_verdict_change_is_said_as_it_comes_and_a_status_line_every_few_seconds() -> None:
    codec = FrameCodec()
    out, clock = io.StringIO(), Clock()
    events = VerdictEvents(codec, 0.001, stream=out, every=5.0, clock=clock)
    alive = 0
    for k in range(5001):
        clock.now = 100.0 + k * 0.002  # the loop runs at half real time
        events.on_message(codec.encode_command(k % 4096, k % 16, ZERO).message)
        if k % 10 == 0:
            states = {1: NR, 2: NR, 3: NR} if k < 200 else {1: OK, 2: OK, 3: OK}
            if k >= 3000:
                states[2] = FAULT
            events.on_message(codec.encode_status(1, k % 4096, alive, states).message)
            alive = (alive + 1) % 16
    lines = out.getvalue().splitlines()
    changes = [line for line in lines if "gateway 1:" in line]
    # The first NOT_READY is how every gateway starts: not said. Then each change, once.
    assert changes == [
        "cycle 200 (0.200 s): gateway 1: agent 1 NOT_READY -> OK",
        "cycle 200 (0.200 s): gateway 1: agent 2 NOT_READY -> OK",
        "cycle 200 (0.200 s): gateway 1: agent 3 NOT_READY -> OK",
        "cycle 3,000 (3.000 s): gateway 1: agent 2 OK -> FAULT",
    ]
    # The counter wraps at 4096; the cycles said go on. Every 5 s of wall time, a status line.
    status = [line for line in lines if line.startswith("demo: cycle")]
    assert status == [
        "demo: cycle 2,500, 2.5 s of bus time in 5.0 s (0.50x real time), 3 verdict changes",
        "demo: cycle 5,000, 5.0 s of bus time in 10.0 s (0.50x real time), 4 verdict changes",
    ]
    assert events.changes == 4


def test_a_gateway_far_behind_the_sync_has_its_changes_said_at_their_own_cycle() -> None:
    """A gateway that falls behind (it takes 10 cycles in the time the SYNC makes 16) sends the
    FAULT of cycle 4,000 when the SYNC is at 6,400: it is said at cycle 4,000, not where the
    SYNC's counter would put it (8,096)."""
    codec = FrameCodec()
    out, clock = io.StringIO(), Clock()
    events = VerdictEvents(codec, 0.001, stream=out, every=1e9, clock=clock)
    alive, sent = 0, 0
    for k in range(8_000):
        events.on_message(codec.encode_command(k % 4096, k % 16, ZERO).message)
        while sent * 16 <= k * 10:
            cycle, sent = sent, sent + 1
            if cycle % 10:
                continue
            states = {1: NR, 2: NR, 3: NR} if cycle < 100 else {1: OK, 2: OK, 3: OK}
            if cycle >= 4_000:
                states[2] = FAULT
            events.on_message(codec.encode_status(1, cycle % 4096, alive, states).message)
            alive = (alive + 1) % 16
    assert sent > 4_000 and 8_000 - sent > 2_048  # it was that far behind
    changes = [line for line in out.getvalue().splitlines() if "gateway 1:" in line]
    assert changes == [
        "cycle 100 (0.100 s): gateway 1: agent 1 NOT_READY -> OK",
        "cycle 100 (0.100 s): gateway 1: agent 2 NOT_READY -> OK",
        "cycle 100 (0.100 s): gateway 1: agent 3 NOT_READY -> OK",
        "cycle 4,000 (4.000 s): gateway 1: agent 2 OK -> FAULT",
    ]


def test_a_failed_run_says_per_gateway_what_it_could_not_judge_and_where_its_log_is(
    system: SystemConfig,
) -> None:
    codec = FrameCodec()
    observer = StatusObserver(codec)
    alive = 0
    for k in range(0, 1000, 10):
        for g in (1, 2, 3):
            states = {1: OK, 2: OK, 3: OK}
            if g == 2 and 300 <= k < 500:
                states[3] = LOST  # 200 cycles: ECU 3's frames missing
            if g == 2 and 500 <= k < 550:
                states[3] = NR
            if g == 3 and k < 100:
                states = {1: NR, 2: NR, 3: NR}
            observer.on_message(codec.encode_status(g, k, alive, states).message)
        alive = (alive + 1) % 16
    lines = failure_causes(system, observer, 1000, Path("runs/x/logs"))
    assert lines == [
        "gateway 1: every verdict judged; its log: runs/x/logs/gateway_1.log",
        "gateway 2: agent 3: COMM_LOST 200 cycles (0.20 s), NOT_READY 50 cycles (0.05 s);"
        " its log: runs/x/logs/gateway_2.log",
        "gateway 3: agent 1: NOT_READY 100 cycles (0.10 s); agent 2: NOT_READY 100 cycles"
        " (0.10 s); agent 3: NOT_READY 100 cycles (0.10 s); its log: runs/x/logs/gateway_3.log",
    ]
    # The embedded bus has no node logs.
    assert failure_causes(system, observer, 1000)[0] == "gateway 1: every verdict judged"
