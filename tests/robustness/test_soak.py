"""The soak of the gateway path in CI: FCC, three ECUs and three gateways, fault-free, with 0
false FAULT in the GW_Status frames, for one simulated hour.

The hour is six blocks of 10 simulated minutes (fresh nodes, seeds 500..505, so it also soaks
six start-ups), run two at a time in two processes (``soak(jobs=2)``): the rig runs about
2,000 cycles per CPU second, so the hour is ~30 min of CPU and ~15 min on this 2-core
machine. The 100 h are ``scripts/soak --hours 100 --jobs N`` (``hil-fdi soak``, the same
:func:`soak`). The FAULT verdicts are counted by :class:`FaultCounter`, which decodes the
GW_Status frames with cantools from the DBC, not with the codec the gateways encode with.
Figures (printed): cycles, decided cycles, GW_Status frames, FAULT verdicts, CPU time and
cycles per CPU second.
"""

from __future__ import annotations

import dataclasses

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import AgentState
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.soak import FaultCounter, soak
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign

HOUR = 3_600_000  # cycles at the 1 ms preset
BLOCK = 600_000  # 10 simulated minutes


def test_the_fault_counter_counts_every_fault_in_a_status_frame() -> None:
    codec = FrameCodec()
    counter = FaultCounter(codec)
    states = {1: AgentState.FAULT, 2: AgentState.OK, 3: AgentState.FAULT}
    counter.on_message(codec.encode_status(2, 77, 0, states).message)
    counter.on_message(codec.encode_status(1, 78, 0, {j: AgentState.OK for j in states}).message)
    assert (counter.status_frames, counter.faults) == (2, 2)
    assert counter.first == [(2, 1, 77), (2, 3, 77)]


def test_blocks_run_in_parallel_are_the_blocks_run_in_turn(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    scenario = load_scenario()
    one = soak(system, designs, thresholds, scenario, 5_000, block_cycles=2_000, seed=7)
    two = soak(system, designs, thresholds, scenario, 5_000, block_cycles=2_000, seed=7, jobs=2)
    assert [b.cycles for b in one.blocks] == [2_000, 2_000, 1_000]

    def same(summary: object) -> list[object]:
        return [dataclasses.replace(b, cpu_seconds=0.0) for b in summary.blocks]  # type: ignore[attr-defined]

    assert same(one) == same(two)


def test_one_simulated_hour_of_the_gateway_path_raises_no_fault(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    summary = soak(
        system, designs, thresholds, load_scenario(), HOUR, block_cycles=BLOCK, seed=500, jobs=2
    )
    processed = sum(b.processed for b in summary.blocks)
    status = sum(b.status_frames for b in summary.blocks)
    for b in summary.blocks:
        print(
            f"\nblock {b.index} (seed {b.seed}): {b.cycles:,} cycles, {b.processed:,} decided,"
            f" {b.status_frames:,} GW_Status, FAULT {b.faults}, bad frames {b.bad_frames},"
            f" CPU {b.cpu_seconds:.1f} s"
        )
    print(
        f"soak: {summary.cycles:,} cycles = {summary.simulated_hours:.2f} simulated h,"
        f" {processed:,} gateway cycles decided, {status:,} GW_Status frames,"
        f" FAULT {summary.faults}, bad frames {summary.bad_frames},"
        f" CPU {summary.cpu_seconds:.1f} s, {summary.cycles_per_cpu_second:,.0f} cycles per CPU"
        " second"
    )
    assert summary.cycles == HOUR and len(summary.blocks) == HOUR // BLOCK
    assert processed == 3 * HOUR
    assert status >= 3 * HOUR // 10
    assert summary.faults == 0
    assert summary.bad_frames == 0
