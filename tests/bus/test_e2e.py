"""The SYNC's sequence check (:class:`gateway.bus.e2e.SequenceReceiver`), frame by frame."""

from __future__ import annotations

import pytest

from gateway.bus.e2e import E2EState, E2EStatus, SequenceReceiver, SequenceWindow
from gateway.bus.protocol import Counter, Counters
from gateway.errors import ConfigError

COUNTERS = Counters(alive=Counter(16), cycle=Counter(4096))  # the DBC's moduli
OK, LOST, REP, BEHIND, WRONG, RESYNC = (
    E2EStatus.OK,
    E2EStatus.OK_SOME_LOST,
    E2EStatus.REPEATED,
    E2EStatus.BEHIND,
    E2EStatus.WRONG_SEQUENCE,
    E2EStatus.RESYNC,
)


def frame(k: int, alive_steps: int = 0) -> tuple[int, int]:
    """The FCC's frame of cycle ``k``: its alive counter is ``k`` on the bus (plus a jump)."""
    return k, COUNTERS.alive.advance(COUNTERS.alive.wrap(k), alive_steps)


# (case, frames after frame(100), their statuses, the cycle followed at the end)
CASES = [
    ("in sequence", [frame(101), frame(102)], [OK, OK], 102),
    ("some lost", [frame(105), frame(120)], [LOST, LOST], 120),
    ("repeated", [frame(100)], [REP], 100),
    ("overtaken", [frame(102), frame(101)], [LOST, BEHIND], 102),
    ("alive jumped", [frame(101, 5), frame(101)], [WRONG, OK], 101),
    ("alive stood still", [frame(103, -3)], [WRONG], 100),
    ("one past the window", [frame(116), frame(101)], [WRONG, OK], 101),
    ("far ahead, once", [frame(2147), frame(101), frame(102)], [WRONG, OK, OK], 102),
    ("far behind, once", [frame(-1900), frame(101)], [WRONG, OK], 101),
    # Refused frames in sequence with each other: the sender restarted (or a long gap).
    ("restart", [frame(7), frame(8), frame(9)], [WRONG, RESYNC, OK], 9),
    ("long gap", [frame(3000), frame(3001)], [WRONG, RESYNC], 3001),
    # Two refused frames not in sequence with each other: neither is followed.
    ("two forged", [frame(2000), frame(1000), frame(101)], [WRONG, WRONG, OK], 101),
    ("forged, then alive off", [frame(2000), frame(2001, 3)], [WRONG, WRONG], 100),
]


@pytest.mark.parametrize(
    ("frames", "statuses", "followed"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_each_frame_is_accepted_or_refused(
    frames: list[tuple[int, int]], statuses: list[E2EStatus], followed: int
) -> None:
    receiver = SequenceReceiver(COUNTERS)
    assert receiver.state is E2EState.NODATA
    assert receiver.check(*frame(100)) is OK
    assert receiver.state is E2EState.INIT
    seen = [receiver.check(cycle, alive) for cycle, alive in frames]
    assert seen == statuses
    assert receiver.cycle == followed
    assert receiver.refused == statuses.count(WRONG)
    assert receiver.resyncs == statuses.count(RESYNC)
    # INVALID after a refused frame; VALID after an accepted one; a repeated frame or one
    # behind changes nothing (INIT: only the first frame was accepted)
    accepted = [s for s in statuses if s not in (REP, BEHIND)]
    if not accepted:
        assert receiver.state is E2EState.INIT
    else:
        assert receiver.state is (E2EState.INVALID if accepted[-1] is WRONG else E2EState.VALID)


def test_the_counter_wraps_in_sequence() -> None:
    receiver = SequenceReceiver(COUNTERS)
    receiver.check(4094, COUNTERS.alive.wrap(4094))
    assert receiver.check(4095, COUNTERS.alive.wrap(4095)) is OK
    assert receiver.check(4096, COUNTERS.alive.wrap(4096)) is OK  # unwrapped by the caller


def test_a_restart_to_a_lower_counter_is_followed_in_its_own_numbering() -> None:
    """The refused run is compared by the counters on the bus: a caller that unwraps each
    frame near its latest accepted one (2,000 back, then 2,096 on) still sees a run."""
    receiver = SequenceReceiver(COUNTERS)
    receiver.check(*frame(3000))
    assert receiver.check(1000, COUNTERS.alive.wrap(1000)) is WRONG
    assert receiver.check(1001, COUNTERS.alive.wrap(1001)) is RESYNC
    assert receiver.cycle == 1001
    receiver.renumber(1001 + 4096)
    assert receiver.check(1002 + 4096, COUNTERS.alive.wrap(1002)) is OK


@pytest.mark.parametrize(
    ("window", "message"),
    [
        (lambda: SequenceWindow(max_delta=0), "max_delta: expected an integer >= 1, got 0"),
        (lambda: SequenceWindow(resync_frames=1), "resync_frames: expected an integer >= 2, got 1"),
        (
            lambda: SequenceReceiver(COUNTERS, SequenceWindow(max_delta=16)),
            "max_delta: expected at most 15 (the alive counter has 16 values), got 16",
        ),
    ],
)
def test_bad_windows_are_refused(window: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        window()  # type: ignore[operator]


def test_renumbering_by_other_than_whole_wraps_is_an_error() -> None:
    receiver = SequenceReceiver(COUNTERS)
    receiver.check(*frame(5))
    with pytest.raises(ValueError, match="whole wraps from 5, got 6"):
        receiver.renumber(6)
