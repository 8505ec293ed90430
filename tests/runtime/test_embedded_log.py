"""The embedded rig on the zero-copy bus writes the same bus log as on python-can's ``virtual``
bus (which copies every frame for every receiver and filters nothing)."""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import pytest

from gateway.bus.codec import FrameCodec
from gateway.fdi.thresholds import Thresholds
from gateway.logs.buslog import BusLogWriter
from gateway.model.system import SystemConfig
from gateway.runtime.node import receive_filters, run_embedded
from gateway.runtime.rig import build_and_run
from gateway.sim.bus_faults import BusJitter
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuFaults, EcuGroup, ecu_for

SCENARIO = Scenario(
    "embedded-log",
    duration=1.2,
    seed=5,
    faults=(FaultSpec(agent=2, kind="step", onset=0.6, size=0.4),),
)
START = 1_700_000_000.0  # the bus clock's start: the same for both runs

_runs = itertools.count()


def _logged_run(
    tmp_path: Path,
    interface: str,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    **kwargs: object,
) -> tuple[bytes, object]:
    path = tmp_path / f"{interface}.log"
    with BusLogWriter(path) as log:
        run = build_and_run(
            system,
            designs,
            thresholds,
            SCENARIO,
            channel=f"embedded-log-{next(_runs)}",
            log=log,
            interface=interface,
            start_time=START,
            **kwargs,  # type: ignore[arg-type]
        )
    return path.read_bytes(), run


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {
            "jitter": BusJitter(delay_fraction=0.2, max_delay_cycles=3, drop_fraction=0.02, seed=3),
            "ecu_faults": {1: EcuFaults(corrupt={300: "crc", 500: "length"})},
        },
    ],
    ids=["plain", "jitter-and-bad-frames"],
)
def test_the_bus_log_is_byte_identical_to_the_virtual_bus(
    tmp_path: Path,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    kwargs: dict[str, object],
) -> None:
    virtual, before = _logged_run(tmp_path, "virtual", system, designs, thresholds, **kwargs)
    embedded, after = _logged_run(tmp_path, "hil-embedded", system, designs, thresholds, **kwargs)
    assert virtual.count(b"\n") > 1200 * 4  # SYNC and three positions a cycle, at least
    assert embedded == virtual
    assert after.observer.frames == before.observer.frames  # type: ignore[attr-defined]
    # The gateways still hear every frame: their bus-health counters are unchanged.
    for i, g in after.gateways.items():  # type: ignore[attr-defined]
        assert g.counters == before.gateways[i].counters  # type: ignore[attr-defined]
    for j, e in after.ecus.items():  # type: ignore[attr-defined]
        assert e.bad_commands == before.ecus[j].bad_commands  # type: ignore[attr-defined]


class _Guard:
    """A listener that checks no node changed a frame after it was sent."""

    def __init__(self) -> None:
        self.seen: list[tuple[can.Message, tuple[object, ...]]] = []

    @staticmethod
    def _state(msg: can.Message) -> tuple[object, ...]:
        return (msg.arbitration_id, bytes(msg.data), msg.dlc, msg.timestamp, msg.is_rx)

    def on_message(self, msg: can.Message) -> list[can.Message]:
        self.seen.append((msg, self._state(msg)))
        return []


def test_no_node_changes_a_frame_it_received(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    guard = _Guard()
    build_and_run(
        system,
        designs,
        thresholds,
        SCENARIO,
        channel=f"embedded-guard-{next(_runs)}",
        listeners=[guard],
        ecu_faults={3: EcuFaults(corrupt={200: "crc", 400: "length", 600: "counter"})},
        jitter=BusJitter(delay_fraction=0.1, max_delay_cycles=2, seed=1),
    )
    assert len(guard.seen) > 1200 * 4
    changed = [m for m, state in guard.seen if _Guard._state(m) != state]
    assert not changed, f"{len(changed)} frames changed after they were received"


def test_each_node_receives_only_its_ids(system: SystemConfig) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    command = codec.frame_id("command")
    scenario = Scenario("ids", duration=0.05, seed=1)
    from gateway.runtime.rig import scenario_signals
    from sim_ecus.nodes import FccNode

    signals = scenario_signals(system, scenario)
    ecus = [ecu_for(codec, system.models[j], system.frame_period, signals) for j in (1, 2)]
    group = EcuGroup([ecu_for(codec, system.models[3], system.frame_period, signals)])
    assert receive_filters(ecus[0]) == [{"can_id": command, "can_mask": 0x1FFFFFFF}]
    assert receive_filters(group) == receive_filters(ecus[0])

    class Seen:
        def __init__(self, ids: frozenset[int] | None) -> None:
            self.frame_ids = ids
            self.ids: list[int] = []

        def on_message(self, msg: can.Message) -> list[can.Message]:
            self.ids.append(msg.arbitration_id)
            return []

    first, commands, everything = Seen(None), Seen(frozenset({command})), Seen(None)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    run_embedded(
        fcc,
        [first, *ecus, group, commands, everything],
        f"embedded-ids-{next(_runs)}",
        signals.cycles,
        start_time=START,
    )
    assert commands.ids == [command] * signals.cycles
    positions = {codec.frame_id("position", j) for j in system.agent_ids}
    assert set(everything.ids) == {command, *positions}
    assert len(everything.ids) == signals.cycles * 4
