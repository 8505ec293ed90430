"""A gateway's events are bounded: the first and the latest are kept, the rest counted."""

from __future__ import annotations

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import EcuStatus
from gateway.fdi.thresholds import Thresholds
from gateway.runtime.node import EventLog
from gateway.runtime.rig import make_gateway_node
from gateway.synthesis.design import FilterDesign


def test_the_log_keeps_its_head_and_its_tail_and_counts_the_rest() -> None:
    log = EventLog(head=3, tail=4)
    log.extend(f"e{k}" for k in range(20))
    assert (log.total, len(log), log.dropped) == (20, 7, 13)
    assert list(log) == ["e0", "e1", "e2", "e16", "e17", "e18", "e19"]
    assert log.lines() == [
        "e0",
        "e1",
        "e2",
        "... 13 events not kept ...",
        "e16",
        "e17",
        "e18",
        "e19",
    ]
    small = EventLog(head=3, tail=4)
    small.extend(["a", "b"])
    assert (small.lines(), small.dropped) == (["a", "b"], 0)


def test_a_source_lost_every_other_cycle_does_not_grow_the_gateway(
    designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    # Agent 2's position frame is lost every other cycle: two events per two cycles (lost,
    # back), 6,000 in 6,000 cycles; the gateway keeps the first 200 and the latest 2,000.
    codec = FrameCodec(agents=(1, 2, 3))
    node = make_gateway_node(1, designs, thresholds, codec)
    alive = dict.fromkeys((1, 2, 3), 0)
    counters = codec.counters
    for k in range(6_000):
        command = codec.encode_command(
            counters.cycle.wrap(k), counters.alive.wrap(k), {1: 0.0, 2: 0.0, 3: 0.0}
        )
        node.on_message(command.message)
        for j in (1, 2, 3):
            if j == 2 and k % 2:
                continue
            position = codec.encode_position(j, counters.cycle.wrap(k), alive[j], EcuStatus.OK, 0.0)
            alive[j] = counters.alive.advance(alive[j])
            node.on_message(position.message)
    total = node.events.total
    assert total > 5_900, total
    assert len(node.events) == 2_200
    assert node.events.lines()[200] == f"... {total - 2_200} events not kept ..."
    assert node.events.head[0].startswith("agent 2: COMM_LOST")
