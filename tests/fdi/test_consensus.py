"""The k-of-n consensus of the gateways' verdicts (:mod:`gateway.fdi.consensus`)."""

from __future__ import annotations

import random
from collections.abc import Mapping

import pytest

from gateway.bus.protocol import AgentState, Counter
from gateway.errors import ConfigError
from gateway.fdi.consensus import Consensus, ConsensusConfig

OK, FAULT, LOST, NR = AgentState.OK, AgentState.FAULT, AgentState.COMM_LOST, AgentState.NOT_READY
CYCLE = Counter(4096)
ALL = {1: (1, 2, 3), 2: (1, 2, 3), 3: (1, 2, 3)}  # the paper: every gateway watches everyone


def consensus(config: ConsensusConfig | None = None, cycle: int = 0) -> Consensus:
    """A consensus whose SYNC clock is at ``cycle``."""
    c = Consensus.of_topology(ALL, CYCLE, config)
    c.on_cycle(cycle)
    return c


def test_two_of_three_outvote_one_that_always_says_ok_or_always_fault() -> None:
    for lie in (OK, FAULT):
        c = consensus(cycle=10)
        truth = {1: OK, 2: FAULT, 3: OK}
        c.on_status(1, 10, {j: lie for j in truth})
        c.on_status(2, 10, truth)
        c.on_status(3, 10, truth)
        report = c.decide()
        assert report.states == truth, lie
        assert report.disagreeing == {1}, lie
        assert report.silent == frozenset()
        assert report.fault_mask == 0b010


def test_no_quorum_is_not_ready_and_abstentions_do_not_vote() -> None:
    c = consensus(cycle=5)
    c.on_status(1, 5, {1: FAULT, 2: LOST, 3: OK})
    c.on_status(2, 5, {1: OK, 2: NR, 3: OK})
    c.on_status(3, 5, {1: LOST, 2: LOST, 3: NR})
    report = c.decide()
    assert report.states == {1: NR, 2: NR, 3: OK}
    assert report.votes == {1: (1, 1), 2: (0, 0), 3: (2, 0)}
    assert report.disagreeing == frozenset()  # nobody contradicts a consolidated verdict


def test_a_gateway_without_status_for_the_silence_time_is_silent_and_does_not_vote() -> None:
    c = consensus(ConsensusConfig(silence_cycles=50), cycle=4090)
    for g in (1, 2, 3):
        c.on_status(g, 4090, {1: FAULT, 2: OK, 3: OK})
    for k in range(4091, 4096 + 60):  # the counter wraps: 4095 -> 0
        c.on_cycle(k % 4096)
        c.on_status(2, k % 4096, {1: FAULT, 2: OK, 3: OK})
        c.on_status(3, k % 4096, {1: FAULT, 2: OK, 3: OK})
    report = c.decide()
    assert report.cycle == 4096 + 59
    assert report.silent == {1}
    assert report.states == {1: FAULT, 2: OK, 3: OK}  # the two others agree: 2 of 3
    c.on_status(3, 4096 + 59, {1: OK, 2: OK, 3: OK})
    assert c.decide().states[1] is NR  # 1 of the 2 left says FAULT: no quorum of 2
    # Never heard from: silent once the silence time has passed since the first SYNC.
    late = consensus(ConsensusConfig(silence_cycles=50))
    for k in range(61):
        late.on_cycle(k)
        late.on_status(1, k, {1: OK, 2: OK, 3: OK})
        if k == 50:
            assert late.decide().silent == frozenset()
    assert late.decide().silent == {2, 3}


def test_a_quorum_of_one_lets_a_fault_win_a_tie() -> None:
    c = consensus(ConsensusConfig(quorum=1))
    c.on_status(1, 0, {1: FAULT, 2: OK, 3: OK})
    c.on_status(2, 0, {1: OK, 2: OK, 3: OK})
    assert c.decide().states[1] is FAULT


def test_an_older_status_frame_does_not_replace_a_newer_one() -> None:
    c = consensus(cycle=100)
    c.on_status(1, 100, {1: FAULT, 2: OK, 3: OK})
    c.on_status(2, 100, {1: FAULT, 2: OK, 3: OK})
    c.on_status(1, 99, {1: OK, 2: OK, 3: OK})  # overtaken on the way
    assert c.decide().states[1] is FAULT


def test_a_status_frame_outside_the_sync_clock_is_refused() -> None:
    """A gateway reports cycles the SYNCs have reached: a CRC-valid frame of a cycle ahead of
    the clock (junk, or forged) or older than the silence time is not taken as its vote."""
    c = consensus(cycle=100)
    assert not Consensus.of_topology(ALL, CYCLE).on_status(1, 0, {1: FAULT})  # no SYNC yet
    assert c.on_status(1, 100, {1: OK, 2: OK, 3: OK})
    assert c.on_status(2, 101, {1: OK, 2: OK, 3: OK})  # one ahead: overtaken on the way
    assert not c.on_status(1, 102, {1: FAULT, 2: FAULT, 3: FAULT})
    assert not c.on_status(1, 1_500, {1: FAULT, 2: FAULT, 3: FAULT})
    assert not c.on_status(3, 49, {1: FAULT, 2: FAULT, 3: FAULT})  # 51 cycles old
    assert c.decide().states == {1: OK, 2: OK, 3: OK}


def test_a_ring_watches_each_agent_with_three_gateways() -> None:
    ring = {1: (1, 2, 4), 2: (2, 3, 1), 3: (3, 4, 2), 4: (4, 1, 3)}  # monitored per gateway
    c = Consensus.of_topology(ring, CYCLE)
    assert c.watchers == {1: (1, 2, 4), 2: (1, 2, 3), 3: (2, 3, 4), 4: (1, 3, 4)}
    assert c.quorum == {1: 2, 2: 2, 3: 2, 4: 2}


def test_bad_quorum_and_silence_are_refused_with_the_numbers() -> None:
    with pytest.raises(ConfigError, match="quorum: expected an integer >= 1 or None, got 0"):
        ConsensusConfig(quorum=0)
    with pytest.raises(ConfigError, match="silence_cycles: expected an integer >= 1, got -5"):
        ConsensusConfig(silence_cycles=-5)
    with pytest.raises(ConfigError, match=r"watched by 3 gateways .* quorum of 4 can never"):
        consensus(ConsensusConfig(quorum=4))


Event = tuple[int, int | None, Mapping[int, AgentState]]  # (counter, gateway or None: SYNC, ...)


def feed(c: Consensus, event: Event) -> None:
    counter, gateway, states = event
    if gateway is None:
        c.on_cycle(counter)
    else:
        c.on_status(gateway, counter, states)


@pytest.mark.parametrize("watchers", [ALL, {1: (1, 2), 2: (1, 2, 3), 3: (2, 3)}])
def test_a_decision_kept_between_status_frames_is_the_one_made_afresh(
    watchers: dict[int, tuple[int, ...]],
) -> None:
    """The consensus keeps its last decision until a status frame is taken or a gateway's
    silence begins: at every step of a random history (SYNCs, some skipped, status frames of
    the three gateways with random verdicts and ages, the counter wrapping), it decides as a
    fresh consensus fed the same history does."""
    rng = random.Random(15)
    config = ConsensusConfig(silence_cycles=5)
    kept = Consensus.of_topology(watchers, CYCLE, config)
    history: list[Event] = []
    k = 4000
    for _ in range(600):
        if rng.random() < 0.5:
            k += rng.choice((1, 1, 1, 3, 11))
            event: Event = (k % 4096, None, {})
        else:
            states = {j: rng.choice(list(AgentState)) for j in (1, 2, 3)}
            event = ((k - rng.randint(0, 7)) % 4096, rng.choice((1, 2, 3)), states)
        history.append(event)
        feed(kept, event)
        if not kept.heard:
            continue
        fresh = Consensus.of_topology(watchers, CYCLE, config)
        for e in history:
            feed(fresh, e)
        assert kept.decide() == fresh.decide(), history[-4:]
