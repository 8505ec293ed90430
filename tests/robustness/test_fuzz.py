"""10^6 fuzzed frames into one gateway, interleaved with the real loop: no exception, bounded
memory, and the gateway still decides its real cycles afterwards.

The gateway (agent 2, which monitors every agent) sits on an in-process rig with the FCC and
the three ECUs (:class:`gateway.runtime.soak.InProcessRig`); after each real cycle it is given
:data:`PER_CYCLE` fuzzed frames directly, each one of: a random 11-bit or 29-bit id, or one of
ours (every id of the DBC); random DLC 0..8 with 0..8 data bytes (not always the DLC's), or a
CAN FD DLC up to 64 bytes; remote, error, FD and extended flags; random bytes; and CRC-valid
frames of ours made with the codec with random counters and values. Time stamps are mostly
the real loop's, else NaN, +inf, -inf, far ahead or backwards.

Figures (printed): frames fed, exceptions (0), the gateway's bad-frame counts, resident memory
growth over the second half (bounded: at most :data:`MAX_GROWTH_MB`), the event log's size
(bounded: 200 + 2000 kept), and the real cycles decided after the fuzz.
"""

from __future__ import annotations

import gc
import math
import resource
import time
from pathlib import Path

import can
import numpy as np

from gateway.bus.codec import FrameCodec
from gateway.bus.protocol import AgentState
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.runtime.soak import InProcessRig, fault_free
from gateway.store.config import load_scenario
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuGroup, FccNode, ecu_for

FUZZ_FRAMES = 1_000_000
PER_CYCLE = 20
FUZZ_CYCLES = FUZZ_FRAMES // PER_CYCLE  # 50,000 real cycles
CLEAN_CYCLES = 10_000  # after the fuzz
MAX_GROWTH_MB = 16.0
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _rss_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * resource.getpagesize() / 2**20


class Fuzzer:
    """Random frames, from one seeded numpy generator."""

    def __init__(self, codec: FrameCodec, seed: int) -> None:
        self.codec = codec
        self.rng = np.random.default_rng(seed)
        self.ours = sorted(codec.frame_ids)
        self.kinds: dict[str, int] = {}

    def frame(self, now: float) -> can.Message:
        rng = self.rng
        r = rng.random()
        if r < 0.25:
            msg = self._valid()
        else:
            extended = rng.random() < 0.1
            if r < 0.6:
                frame_id = self.ours[int(rng.integers(len(self.ours)))]
            else:
                frame_id = int(rng.integers(0x2000_0000 if extended else 0x800))
            fd = rng.random() < 0.1
            if fd:
                n = FD_LENGTHS[int(rng.integers(len(FD_LENGTHS)))]
                dlc = n
            else:
                dlc = int(rng.integers(0, 9))
                n = dlc if rng.random() < 0.8 else int(rng.integers(0, 9))
            msg = can.Message(
                arbitration_id=frame_id,
                is_extended_id=extended,
                is_remote_frame=rng.random() < 0.05,
                is_error_frame=rng.random() < 0.03,
                is_fd=fd,
                bitrate_switch=fd and rng.random() < 0.5,
                dlc=dlc,
                data=rng.bytes(n),
            )
        t = rng.random()
        if t < 0.02:
            msg.timestamp = math.nan
        elif t < 0.03:
            msg.timestamp = math.inf
        elif t < 0.04:
            msg.timestamp = -math.inf
        elif t < 0.05:
            msg.timestamp = now + float(rng.uniform(1.0, 1e6))
        elif t < 0.10:
            msg.timestamp = now - float(rng.uniform(0.0, 10.0))
        else:
            msg.timestamp = now + float(rng.uniform(0.0, 1e-3))
        return msg

    def _valid(self) -> can.Message:
        """A CRC-valid frame of ours with random counters and values."""
        rng, codec = self.rng, self.codec
        k, a = int(rng.integers(4096)), int(rng.integers(16))
        which = rng.random()
        agent = int(rng.integers(1, 4))
        if which < 0.35:
            kind = "command"
            msg = codec.encode_command(
                k, a, {j: float(rng.uniform(-1.5, 1.5)) for j in codec.agents}
            ).message
        elif which < 0.8:
            kind = "position"
            value = float(rng.normal(0, 1e-3)) if rng.random() < 0.9 else float(rng.normal(0, 10))
            msg = codec.encode_position(agent, k, a, int(rng.integers(0, 3)), value).message
        elif which < 0.9:
            kind = "status"
            states = {j: int(rng.integers(0, 5)) for j in codec.agents}
            msg = codec.encode_status(agent, k, a, states).message
        else:
            kind = "residual"
            msg = codec.encode_residual(agent, k, [float(rng.normal(0, 1e-3))]).message
        self.kinds[kind] = self.kinds.get(kind, 0) + 1
        return msg


def test_a_million_fuzzed_frames_raise_nothing_and_memory_stays_bounded(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    T = system.frame_period
    cycles = FUZZ_CYCLES + CLEAN_CYCLES
    signals = scenario_signals(system, fault_free(load_scenario(), cycles * T, 1717))
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = EcuGroup([ecu_for(codec, system.models[j], T, signals) for j in system.agent_ids])
    node = make_gateway_node(2, designs, thresholds, codec)
    rig = InProcessRig(fcc, [ecus, node], T, start=100.0)
    fuzzer = Fuzzer(codec, 2026)
    exceptions: list[str] = []
    fed = 0
    rss_half = 0.0
    cpu = time.process_time()
    for k in range(FUZZ_CYCLES):
        rig.cycle()
        now = 100.0 + k * T
        for _ in range(PER_CYCLE):
            msg = fuzzer.frame(now)
            try:
                node.on_message(msg)
            except Exception as exc:  # every exception is the finding
                if len(exceptions) < 10:
                    exceptions.append(f"{type(exc).__name__}: {exc} on {msg!r}")
                else:
                    exceptions.append("")
            fed += 1
        if k == FUZZ_CYCLES // 2:
            gc.collect()
            rss_half = _rss_mb()
    gc.collect()
    rss_end = _rss_mb()
    cpu = time.process_time() - cpu
    processed = node.monitor.processed
    not_ok = 0  # clean cycles after which some verdict was still not OK
    for k in range(CLEAN_CYCLES):
        rig.cycle()
        if any(s is not AgentState.OK for s in node.monitor.states):
            not_ok = k + 1
    decided = node.monitor.processed - processed
    print(
        f"\nfuzz: {fed:,} frames ({fuzzer.kinds} of them CRC-valid) into gateway 2 over"
        f" {FUZZ_CYCLES:,} real cycles in {cpu:.0f} s of CPU;"
        f" exceptions {len(exceptions)}; bad frames"
        f" {dict(sorted(node.counters.bad.items()))}, foreign {node.counters.foreign:,};"
        f" RSS {rss_half:.1f} -> {rss_end:.1f} MB over the second half;"
        f" events {node.events.total:,} ({len(node.events)} kept);"
        f" {decided:,} of {CLEAN_CYCLES:,} clean cycles decided after it, every verdict OK"
        f" from clean cycle {not_ok} on"
    )
    assert fed == FUZZ_FRAMES
    assert not exceptions, exceptions[:10]
    assert rss_end - rss_half <= MAX_GROWTH_MB
    assert len(node.events) <= 2200
    assert decided >= CLEAN_CYCLES - 10  # a forged SYNC may have moved it a few cycles
    assert all(s is AgentState.OK for s in node.monitor.states)
    node.close()
