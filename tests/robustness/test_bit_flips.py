"""Bit-flip corruption of the frames the gateways and ECUs consume, at 0.1 %, 1 % and 5 %.

The model: a single flipped bit anywhere in a frame (a data byte or the CRC byte) is caught
by the E2E CRC-8, which detects every single-bit error; what the gateway does with the frame
then depends only on that (the codec raises ``BadFrameError`` with ``kind="crc"`` and the
gateway blames the frame's source), not on which bit flipped.
:func:`test_every_single_bit_flip_fails_the_crc` checks this for all 64 bits of many frames of
every E2E id. So the bus fault core's ``corrupt_crc`` rule with a ``probability`` (one rule
per id, its own seed, ``xor`` a single bit) is an honest model of random bit flips, and no
``flip_bits`` rule kind was added. Corrupted: ``FCC_Command`` and ``ECU_Position_1..3`` (4,000
of the 4,600 frames/s); the ``GW_Status`` frames are not, being the measurement here (decoded
with cantools by the status tap, which does not check their CRC).

Figures (printed, ``pytest -s``, and in the README's "Reliability"): per rate, the false FAULT
count (a FAULT on an agent before its fault's onset) and the detection delays (fault onset to
the first FAULT about that agent in a GW_Status frame of each gateway that monitors it) over
the paper demo's 44 s with its three faults (``scenario_demo.yaml``), p50/p95/max. Required: 0
false FAULT at every rate; at 1 %, over three seeds, every fault detected by every gateway that
monitors it, the steps' delay p95 <= 100 ms, and the ramp's p95 at most 100 ms more than
at 0.1 % (the delays are in simulated cycles: the same on any machine). The steps: 11 ms
(475 ms before 2026-12-22). The ramp: 222 ms (582 ms before the waits after bad frames were
judged on widened thresholds, 2026-12-22), against 173-198 ms on a clean bus, where it crosses
its threshold late: an absolute p95 <= 100 ms over all faults is not reachable on any bus
with this detector (the README's Reliability section says so).
"""

from __future__ import annotations

import dataclasses
import itertools

import can
import numpy as np
import pytest
from runtime.status_tap import StatusTap

from gateway.bus.codec import FrameCodec
from gateway.bus.frames import BadFrameError
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.soak import build_rig
from gateway.sim.bus_faults import BusFaultRule, FaultInjector
from gateway.store.config import load_scenario, preset_path
from gateway.synthesis.design import FilterDesign
from gateway.workflows import DEMO_SCENARIO

CODEC = FrameCodec()
CONSUMED = ("FCC_Command", "ECU_Position_1", "ECU_Position_2", "ECU_Position_3")


def test_every_single_bit_flip_fails_the_crc() -> None:
    """All 64 single-bit flips of 200 random CRC-valid frames of each E2E id: kind "crc"."""
    rng = np.random.default_rng(17)
    ids = sorted(CODEC.frame_ids)
    checked = 0
    for frame_id in ids:
        name = CODEC.name(frame_id)
        if not name.startswith(("FCC_Command", "ECU_Position", "GW_Status")):
            continue
        for _ in range(200):
            k = int(rng.integers(0, 4096))
            a = int(rng.integers(0, 16))
            if name == "FCC_Command":
                msg = CODEC.encode_command(k, a, {j: float(rng.uniform(-1, 1)) for j in (1, 2, 3)})
            elif name.startswith("ECU_Position"):
                agent = int(name[-1])
                msg = CODEC.encode_position(agent, k, a, 0, float(rng.uniform(-1e-3, 1e-3)))
            else:
                agent = int(name[-1])
                msg = CODEC.encode_status(agent, k, a, {1: 0, 2: 1, 3: 0})
            good = msg.message
            CODEC.decode(good)
            for bit in range(64):
                bad = bytearray(good.data)
                bad[bit // 8] ^= 1 << (bit % 8)
                copy = can.Message(
                    arbitration_id=good.arbitration_id, is_extended_id=False, dlc=8, data=bad
                )
                with pytest.raises(BadFrameError) as caught:
                    CODEC.decode(copy)
                assert caught.value.kind == "crc", (name, bit)
                checked += 1
    assert checked == 7 * 200 * 64


def _rules(rate: float, seed: int) -> list[BusFaultRule]:
    """One probabilistic single-bit CRC corruption per consumed id, each with its own seed."""
    return [
        BusFaultRule(
            kind="corrupt_crc",
            frame=name,
            probability=rate,
            seed=seed * 10 + i,
            xor=1 << (seed + i) % 8,
        )
        for i, name in enumerate(CONSUMED)
    ]


def _run(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    rate: float,
    seed: int,
) -> tuple[dict[str, list[float]], int, list[str], int]:
    """The demo scenario with seed ``seed`` and bit flips at ``rate``: detection delays (ms)
    of every fault x gateway monitoring it by fault kind, false FAULTs, what was not detected,
    frames corrupted."""
    scenario = dataclasses.replace(load_scenario(preset_path(DEMO_SCENARIO)), seed=seed)
    injector: FaultInjector[object] = FaultInjector(_rules(rate, seed), editor=CODEC)
    tap = StatusTap()
    run = build_rig(
        system,
        designs,
        thresholds,
        scenario,
        injector=injector,
        listeners=[tap],  # type: ignore[arg-type]
    )
    cycles = run.signals.cycles
    run.rig.run(cycles)
    T = system.frame_period
    onset = {f.agent: round(f.onset / T) for f in scenario.faults}
    kind = {f.agent: f.kind for f in scenario.faults}
    delays: dict[str, list[float]] = {"step": [], "ramp": []}
    missed: list[str] = []
    false_faults = 0
    for gateway, design in designs.items():
        assert run.gateways[gateway].monitor.processed == cycles
        for agent in design.members:
            start = onset.get(agent, cycles)
            history = tap.states(gateway, agent)
            false_faults += sum(1 for k, s in history if s == "FAULT" and k < start)
            if agent not in onset:
                continue
            raised = [k for k, s in history if s == "FAULT" and k >= start]
            if raised:
                delays[kind[agent]].append((raised[0] - start) * T * 1e3)
            else:
                missed.append(f"gateway {gateway} agent {agent}")
    hit = sum(c.applied for c in injector.counts)
    for g in run.gateways.values():
        g.close()
    return delays, false_faults, missed, hit


def _figures(label: str, delays: list[float]) -> str:
    if not delays:
        return f"{label}: no fault detected"
    d = np.array(delays)
    return (
        f"{label}: {len(d)} detections, delay p50 {np.percentile(d, 50):.0f} ms,"
        f" p95 {np.percentile(d, 95):.0f} ms, max {d.max():.0f} ms"
    )


RATES = {0.001: (2022,), 0.01: (2022, 1, 2), 0.05: (2022,)}


@dataclasses.dataclass
class Outcome:
    """One rate over its seeds."""

    rate: float
    seeds: tuple[int, ...]
    delays: dict[str, list[float]]
    false_faults: int
    missed: list[str]
    corrupted: int

    def line(self) -> str:
        d = self.delays
        return (
            f"bit flips {self.rate:.1%}, seeds {list(self.seeds)}: {self.corrupted} frames"
            f" corrupted, false FAULT {self.false_faults}, not detected {self.missed or 'none'}; "
            + "; ".join(
                [
                    _figures("all faults", d["step"] + d["ramp"]),
                    _figures("steps (agents 1, 2)", d["step"]),
                    _figures("ramp (agent 3)", d["ramp"]),
                ]
            )
        )


@pytest.fixture(scope="module")
def outcomes(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> dict[float, Outcome]:
    """Every rate's runs, once for the tests of this module; the figures are printed."""
    out = {}
    for rate, seeds in RATES.items():
        outcome = Outcome(rate, seeds, {"step": [], "ramp": []}, 0, [], 0)
        for seed in seeds:
            d, f, m, h = _run(system, designs, thresholds, rate, seed)
            for k, v in d.items():
                outcome.delays[k] += v
            outcome.false_faults += f
            outcome.missed += [f"seed {seed} {x}" for x in m]
            outcome.corrupted += h
        print("\n" + outcome.line())
        out[rate] = outcome
    return out


@pytest.mark.parametrize("rate", list(RATES))
def test_bit_flips_are_never_a_fault(outcomes: dict[float, Outcome], rate: float) -> None:
    """0 false FAULT at 0.1 %, 1 % and 5 % (no FAULT about an agent before its onset)."""
    assert outcomes[rate].false_faults == 0, outcomes[rate].line()


def test_at_1_percent_every_paper_fault_is_detected_by_every_gateway_monitoring_it(
    outcomes: dict[float, Outcome],
) -> None:
    assert not outcomes[0.01].missed, outcomes[0.01].line()


def test_at_1_percent_the_steps_are_detected_within_100_ms_p95(
    outcomes: dict[float, Outcome],
) -> None:
    steps = outcomes[0.01].delays["step"]
    assert len(steps) == 18 and np.percentile(steps, 95) <= 100.0, outcomes[0.01].line()


def test_at_1_percent_the_ramp_is_detected_within_100_ms_of_a_clean_bus_p95(
    outcomes: dict[float, Outcome],
) -> None:
    """The ramp crosses its threshold 173-198 ms after its onset on a clean bus (173 ms at
    0.1 %, seed 2022): that is the detector, not the bus. What the corruption adds is the
    measure here: p95 at most 100 ms more (222 ms since 2026-12-22, when the waits after bad
    frames began to be judged on widened thresholds; 582 ms before)."""
    ramp = outcomes[0.01].delays["ramp"]
    clean = max(outcomes[0.001].delays["ramp"])
    assert len(ramp) == 9 and np.percentile(ramp, 95) <= clean + 100.0, outcomes[0.01].line()


def _cycles_in(history: list[tuple[int, str]], state: str, start: int, end: int) -> int:
    """Cycles of ``start <= k < end`` in ``state``: status frames come on every change (and
    every 10th cycle), so a state holds from its frame to the next."""
    total = 0
    for (k, s), (k_next, _) in itertools.pairwise(history):
        if s == state:
            total += max(0, min(k_next, end) - max(k, start))
    return total


def test_a_sync_lost_for_every_node_costs_its_cycle_only(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    """A corrupted SYNC is lost for every node: no ECU steps on it or answers it (their alive
    counters say so), and no gateway steps its filter, so nothing is behind. Each such cycle is
    DATA_INVALID and the next one evaluated again. The bound used to assume the plants had
    stepped without the filter: after each lost SYNC it kept the EHA block NOT_READY for tens
    of cycles, which at 1 % bit flips was most of the time and delayed detections by up to
    0.5 s for a step, 4 s for a ramp."""
    T = system.frame_period
    scenario = load_scenario(preset_path(DEMO_SCENARIO))
    scenario = dataclasses.replace(scenario, faults=(), duration=8.0)
    first, last, every = 3_000, 7_000, 97
    rule = BusFaultRule(
        kind="corrupt_crc", frame="FCC_Command", from_cycle=first, until_cycle=last, every=every
    )
    injector: FaultInjector[object] = FaultInjector([rule], editor=CODEC)
    tap = StatusTap()
    run = build_rig(system, designs, thresholds, scenario, injector=injector, listeners=[tap])  # type: ignore[arg-type]
    run.rig.run(round(scenario.duration / T))
    lost = len(range(first, last, every))
    assert injector.counts[0].applied == lost
    for gateway, design in designs.items():
        health = run.gateways[gateway].monitor.health
        assert health[0].invalid == lost, gateway
        for agent in design.members:
            history = tap.states(gateway, agent)
            assert _cycles_in(history, "DATA_INVALID", first, last) == lost, (gateway, agent)
            assert _cycles_in(history, "NOT_READY", first, last + 1_000) == 0, (gateway, agent)
            assert _cycles_in(history, "FAULT", 0, last + 1_000) == 0, (gateway, agent)
            assert health[agent].counter_jumps == 0, (gateway, agent)
    for g in run.gateways.values():
        g.close()
