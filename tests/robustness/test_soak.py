"""The soak of the gateway path in CI: FCC, three ECUs and three gateways, fault-free, with 0
false FAULT in the GW_Status frames.

CI soaks :data:`CYCLES` cycles = 10 simulated minutes, not the 1 simulated hour the issue
asks: the rig runs about 2,200 cycles per CPU second on this 2-core machine (README,
"Reliability"), so 10 min is ~5 min of CPU and the hour would be ~30 min. The hour and the
100 h are ``scripts/soak --hours N`` (``hil-fdi soak``, the same :func:`soak`). Figures
(printed): cycles, decided cycles, GW_Status frames, FAULT verdicts counted by the project's
codec and by cantools (independently), CPU time and cycles per CPU second.
"""

from __future__ import annotations

import can
from runtime.status_tap import STATE, StatusTap

from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.soak import soak
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign

CYCLES = 600_000


class CantoolsFaults:
    """Counts GW_Status frames and FAULT verdicts, decoded with cantools from the DBC."""

    def __init__(self) -> None:
        db = StatusTap().db
        self.messages = {m.frame_id: m for m in db.messages if m.name.startswith("GW_Status_")}
        self.frames = 0
        self.faults = 0

    def on_message(self, msg: can.Message) -> list[can.Message]:
        message = self.messages.get(msg.arbitration_id)
        if message is not None:
            self.frames += 1
            signals = message.decode(msg.data, decode_choices=False)
            self.faults += sum(
                STATE.get(int(v)) == "FAULT" for k, v in signals.items() if k.startswith("State_A")
            )
        return []


def test_ten_simulated_minutes_of_the_gateway_path_raise_no_fault(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    tap = CantoolsFaults()
    summary = soak(system, designs, thresholds, load_scenario(), CYCLES, seed=500, listeners=[tap])
    processed = sum(b.processed for b in summary.blocks)
    status = sum(b.status_frames for b in summary.blocks)
    print(
        f"\nsoak: {summary.cycles:,} cycles = {summary.simulated_hours * 60:.1f} simulated min,"
        f" {processed:,} gateway cycles decided, {status:,} GW_Status frames"
        f" ({tap.frames:,} by cantools), FAULT {summary.faults} (cantools {tap.faults}),"
        f" bad frames {summary.bad_frames}, CPU {summary.cpu_seconds:.1f} s,"
        f" {summary.cycles_per_cpu_second:,.0f} cycles per CPU second"
    )
    assert summary.cycles == CYCLES
    assert processed == 3 * CYCLES
    assert tap.frames == status and status >= 3 * CYCLES // 10
    assert summary.faults == 0
    assert tap.faults == 0
    assert summary.bad_frames == 0
