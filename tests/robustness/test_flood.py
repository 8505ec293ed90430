"""A flood at the bus ceiling on the embedded bus (a scenario's ``bus_faults:`` flood rule).

The rig's own frames take 4,600 frames/s of the 9,009 a 1 Mbit/s classic CAN bus carries
(``gateway.bus.load``); the flood fills the rest, 4,409 frames/s, from 0.3 s to the end of a
1.5 s run: once with a foreign id of higher priority than every rig frame (0x050), once on
``ECU_Position_2``'s id with a junk payload. Figures (printed): frames flooded; every gateway
still decides every cycle (``monitor.processed`` == cycles) and sends its GW_Status every 10
cycles; no FAULT (decoded with cantools); the junk counted as bad frames by every gateway.
"""

from __future__ import annotations

import itertools
import threading
from typing import Any

import pytest
from runtime.status_tap import StatusTap

from gateway.bus.codec import FrameCodec
from gateway.bus.load import bus_load
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run
from gateway.store.config import scenario_from_mapping
from gateway.synthesis.design import FilterDesign

CODEC = FrameCodec()
RIG = bus_load({fid: 1.0 / p for fid, p in CODEC.cycle_times().items()}, 1_000_000)
HEADROOM = RIG.max_frames_per_second - RIG.frames_per_second  # 4,409 frames/s


@pytest.mark.parametrize(
    ("frame", "payload"), [("0x050", "FFFFFFFFFFFFFFFF"), ("ECU_Position_2", "DEADBEEF01234567")]
)
def test_a_flood_at_the_bus_ceiling_costs_no_cycle_and_no_fault(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    frame: str,
    payload: str,
) -> None:
    rule: dict[str, Any] = {
        "kind": "flood",
        "frame": frame,
        "rate_hz": HEADROOM,
        "from_s": 0.3,
        "payload": payload,
    }
    scenario = scenario_from_mapping(
        {"name": "flood", "duration": 1.5, "seed": 8, "bus_faults": [rule]}
    )
    tap = StatusTap()
    run = build_and_run(
        system,
        designs,
        thresholds,
        scenario,
        channel=f"test-robust-flood-{threading.get_ident()}",
        listeners=[tap],
    )
    (counts,) = run.bus_faults
    flooded = counts.flooded
    junk = frame != "0x050"
    print(
        f"\nflood {frame} at {HEADROOM:,.0f} frames/s (rig {RIG.frames_per_second:,.0f}, ceiling"
        f" {RIG.max_frames_per_second:,.0f}): {flooded:,} frames in {run.cycles:,} cycles;"
        + "".join(
            f" gateway {i}: {g.monitor.processed:,} decided, bad {dict(g.counters.bad)},"
            f" foreign {g.counters.foreign:,};"
            for i, g in run.gateways.items()
        )
    )
    assert flooded == pytest.approx(1.2 * HEADROOM, abs=5)
    for i, g in run.gateways.items():
        assert g.monitor.processed == run.cycles, i
        assert sum(g.counters.bad.values()) == (flooded if junk else 0), i
        assert g.counters.foreign == (0 if junk else flooded), i
        for agent in designs[i].members:
            states = tap.states(i, agent)
            cycles = [k for k, _ in states]
            assert max(b - a for a, b in itertools.pairwise(cycles)) <= 10
            assert cycles[-1] >= run.cycles - 10
            assert all(s != "FAULT" for _, s in states), (i, agent)
