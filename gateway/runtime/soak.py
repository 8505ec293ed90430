"""The rig without a bus, and the soak of the gateway path that runs on it.

:class:`InProcessRig` wires the FCC, the ECUs and the gateways frame by frame in one thread, in
the order the embedded bus delivers them (:func:`gateway.runtime.node.run_embedded`), without
any bus object: every frame a node sends is handed to every other node before the
next one, the SYNC of cycle ``k`` is stamped ``start + k T`` and each later frame 1 µs after
the one before. An optional :class:`FaultInjector` is offered every frame with ``k`` and
``k T``, and its held and flood frames go out right after the SYNC, as on the embedded bus.
It saves the python-can bus objects (a send and a receive per node per frame), which is what a
soak of hours needs.

:func:`soak` runs the fault-free gateway path (commands, ECU plants, decoding, alignment,
filter, decision, status frames) for a number of simulated hours, in blocks of fresh nodes
with fresh seeds, and counts every FAULT any gateway put in a GW_Status frame.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import can
import cantools

from gateway.bus.codec import FrameCodec
from gateway.bus.generate import system_codec
from gateway.bus.protocol import AgentState
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.node import GatewayGroup, GatewayNode, message_of
from gateway.runtime.rig import make_gateway_node, scenario_signals
from gateway.sim.bus_faults import FaultInjector, RawFrame
from gateway.sim.scenario import Scenario, Signals
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuGroup, EcuNode, FccNode, ecu_for


class Node(Protocol):
    """Anything on the rig: frames in, frames out."""

    def on_message(self, msg: can.Message) -> list[can.Message]: ...


FrameLog = Callable[[can.Message], None]


class InProcessRig:
    """FCC, ECUs, gateways and any other node, frames handed over in bus order, no bus.

    Parameters
    ----------
    fcc
        The SYNC's sender.
    nodes
        Every other node; each gets every frame it did not send itself.
    period
        The frame period ``T`` (time stamps, and ``t`` for the injector).
    injector
        Bus faults, offered every frame as on the embedded bus; ``None``: none.
    log
        Given every frame on the bus, in the order the nodes see them.
    start
        Time stamp of the SYNC of cycle 0.
    """

    def __init__(
        self,
        fcc: FccNode,
        nodes: Sequence[Node],
        period: float,
        *,
        injector: FaultInjector[Node | None] | None = None,
        log: FrameLog | None = None,
        start: float = 0.0,
    ) -> None:
        self.fcc = fcc
        self.nodes = tuple(nodes)
        self.period = period
        self.injector = injector
        self.log = log
        self.start = start
        self.cycles = 0  # cycles run so far
        self._tick = start

    def run(self, cycles: int) -> None:
        """Run the next ``cycles`` cycles."""
        for _ in range(cycles):
            self.cycle()

    def cycle(self) -> None:
        """One cycle: the SYNC, then everything it sets off, until no frame is in flight."""
        k = self.cycles
        self._tick = max(self.start + k * self.period, self._tick + 1e-6) - 1e-6
        queue: list[tuple[can.Message, Node | None]] = []
        self._offer(self.fcc.command(k), None, k, queue)
        if self.injector is not None:
            self._put(self.injector.due(k, k * self.period), queue)
        while queue:
            msg, sender = queue.pop(0)
            for node in self.nodes:
                if node is not sender:
                    for out in node.on_message(msg):
                        self._offer(out, node, k, queue)
        self.cycles += 1

    def _offer(
        self,
        msg: can.Message,
        sender: Node | None,
        k: int,
        queue: list[tuple[can.Message, Node | None]],
    ) -> None:
        injector = self.injector
        if injector is None or not injector.watches(msg.arbitration_id):
            self._stamp(msg, sender, queue)
            return
        raw = RawFrame(msg.arbitration_id, bytes(msg.data))
        frames = injector.offer(raw, sender, k, k * self.period)
        for frame, tag in frames:
            self._stamp(message_of(frame, msg), tag, queue)

    def _put(
        self,
        frames: list[tuple[RawFrame, Node | None]],
        queue: list[tuple[can.Message, Node | None]],
    ) -> None:
        for frame, tag in frames:
            self._stamp(message_of(frame), tag, queue)

    def _stamp(
        self,
        msg: can.Message,
        sender: Node | None,
        queue: list[tuple[can.Message, Node | None]],
    ) -> None:
        self._tick += 1e-6
        msg.timestamp = self._tick
        if self.log is not None:
            self.log(msg)
        queue.append((msg, sender))


@dataclass
class Rig:
    """The nodes of one in-process run of a scenario."""

    signals: Signals
    rig: InProcessRig
    ecus: dict[int, EcuNode]
    gateways: dict[int, GatewayNode]


def build_rig(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    *,
    codec: FrameCodec | None = None,
    injector: FaultInjector[Node | None] | None = None,
    listeners: Sequence[Node] = (),
    log: FrameLog | None = None,
    grouped: bool = True,
) -> Rig:
    """The FCC, one ECU per actuator and one gateway per agent playing ``scenario`` (its own
    seed), on an :class:`InProcessRig`; ``listeners`` are further nodes (status taps).

    ``grouped``: the ECUs as one :class:`EcuGroup` and the gateways as one
    :class:`GatewayGroup` (each frame decoded once for all of them, the frames sent the same,
    byte for byte: ``tests/runtime/test_gateway_group.py``), about twice as fast; else each
    node on its own, decoding every frame itself."""
    codec = codec or system_codec(system)
    signals = scenario_signals(system, scenario)
    fcc = FccNode(codec, system.agent_ids, signals.u[:, 0, :])
    ecus = {
        j: ecu_for(codec, system.models[j], system.frame_period, signals) for j in fcc.agent_ids
    }
    gateways = {i: make_gateway_node(i, designs, thresholds, codec) for i in system.agent_ids}
    nodes: list[Node] = (
        [EcuGroup(list(ecus.values())), GatewayGroup(list(gateways.values()))]
        if grouped
        else [*ecus.values(), *gateways.values()]
    )
    rig = InProcessRig(
        fcc,
        [*nodes, *listeners],
        system.frame_period,
        injector=injector,
        log=log,
    )
    return Rig(signals, rig, ecus, gateways)


class FaultCounter:
    """A node that decodes every GW_Status frame with cantools, from the DBC (not with the
    codec the gateways encode with), and counts the FAULT verdicts in them."""

    def __init__(self, codec: FrameCodec) -> None:
        db = codec.database
        self._messages: dict[int, tuple[int, cantools.database.can.Message, list[Any]]] = {}
        for j in codec.agents:
            message = db.get_message_by_frame_id(codec.frame_id("status", j))
            states = [sig for sig in message.signals if sig.name.startswith("State_A")]
            self._messages[message.frame_id] = (j, message, states)
        self.status_frames = 0
        self.faults = 0  # (frame, agent) pairs reported FAULT
        self.undecodable = 0
        self.first: list[tuple[int, int, int]] = []  # (gateway, agent, cycle counter), up to 20

    def on_message(self, msg: can.Message) -> list[can.Message]:
        entry = self._messages.get(msg.arbitration_id)
        if entry is None:
            return []
        gateway, message, states = entry
        try:
            signals = message.decode(bytes(msg.data), decode_choices=True)
        except (cantools.database.DecodeError, ValueError, KeyError):
            self.undecodable += 1
            return []
        assert isinstance(signals, dict)
        self.status_frames += 1
        for signal in states:
            if str(signals[signal.name]) == AgentState.FAULT.name:
                self.faults += 1
                if len(self.first) < 20:
                    agent = int(signal.name.removeprefix("State_A"))
                    cycle = signals["Cycle"]
                    self.first.append((gateway, agent, cycle if isinstance(cycle, int) else -1))
        return []


@dataclass(frozen=True, slots=True)
class SoakBlock:
    """What one block of the soak did."""

    index: int
    seed: int
    cycles: int
    processed: int  # cycles decided, summed over the gateways
    status_frames: int
    faults: int  # FAULT verdicts in GW_Status frames
    bad_frames: int  # frames any gateway counted bad (none expected)
    cpu_seconds: float


@dataclass(frozen=True, slots=True)
class SoakSummary:
    """The soak's totals."""

    blocks: tuple[SoakBlock, ...]
    period: float

    @property
    def cycles(self) -> int:
        return sum(b.cycles for b in self.blocks)

    @property
    def simulated_hours(self) -> float:
        return self.cycles * self.period / 3600

    @property
    def faults(self) -> int:
        return sum(b.faults for b in self.blocks)

    @property
    def bad_frames(self) -> int:
        return sum(b.bad_frames for b in self.blocks)

    @property
    def cpu_seconds(self) -> float:
        return sum(b.cpu_seconds for b in self.blocks)

    @property
    def cycles_per_cpu_second(self) -> float:
        return self.cycles / self.cpu_seconds if self.cpu_seconds > 0 else float("nan")


def fault_free(scenario: Scenario, duration: float, seed: int) -> Scenario:
    """``scenario`` (its commands and admissible set) without faults or bus faults, for
    ``duration`` s with ``seed``."""
    return dataclasses.replace(scenario, duration=duration, seed=seed, faults=(), bus_faults=())


def _block(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    index: int,
    cycles: int,
    seed: int,
    listeners: Sequence[Node] = (),
    on_cycles: Callable[[int], None] | None = None,
    chunk: int = 60_000,
) -> SoakBlock:
    """Block ``index`` of a soak: a fresh rig playing ``scenario`` fault-free for ``cycles``
    with ``seed``; ``on_cycles(n)`` after each ``chunk`` of cycles run (and the rest)."""
    codec = system_codec(system)
    counter = FaultCounter(codec)
    run = build_rig(
        system,
        designs,
        thresholds,
        fault_free(scenario, cycles * system.frame_period, seed),
        codec=codec,
        listeners=[counter, *listeners],
    )
    cpu = time.process_time()
    left = cycles
    while left:
        step = min(chunk, left)
        run.rig.run(step)
        left -= step
        if on_cycles is not None:
            on_cycles(step)
    block = SoakBlock(
        index,
        seed,
        cycles,
        sum(g.monitor.processed for g in run.gateways.values()),
        counter.status_frames,
        counter.faults,
        sum(sum(g.counters.bad.values()) for g in run.gateways.values()) + counter.undecodable,
        time.process_time() - cpu,
    )
    for g in run.gateways.values():
        g.close()
    return block


def soak(
    system: SystemConfig,
    designs: Mapping[int, FilterDesign],
    thresholds: Thresholds,
    scenario: Scenario,
    cycles: int,
    *,
    block_cycles: int = 600_000,
    seed: int = 0,
    on_block: Callable[[SoakBlock], None] | None = None,
    chunk: int = 60_000,
    on_chunk: Callable[[int, int], None] | None = None,
    listeners: Sequence[Node] = (),
    jobs: int = 1,
) -> SoakSummary:
    """The fault-free gateway path for ``cycles`` cycles: blocks of ``block_cycles`` (the last
    one shorter), each a fresh run of FCC, ECUs and gateways playing ``scenario`` without
    faults with its own seed (``seed + block index``), so each block also soaks a start-up.

    ``on_block`` is given each finished block, in block order; ``on_chunk(done, cycles)`` is
    called every ``chunk`` cycles of the whole soak (progress); ``listeners`` are on the bus
    of every block (status taps). ``jobs > 1`` runs that many blocks at once, each in its own
    process (the blocks are independent: the same blocks, the same figures but CPU time);
    then there is no ``on_chunk`` and no ``listeners`` (they would be in another process).
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs!r}")
    if jobs > 1 and (listeners or on_chunk is not None):
        raise ValueError("jobs > 1: listeners and on_chunk run in this process only; use jobs=1")
    sizes = [min(block_cycles, cycles - start) for start in range(0, cycles, block_cycles)]
    blocks: list[SoakBlock] = []
    if jobs == 1:
        done = 0

        def progress(n: int) -> None:
            nonlocal done
            before, done = done, done + n
            if on_chunk is not None and done // chunk > before // chunk:
                on_chunk(done, cycles)

        for index, n in enumerate(sizes):
            block = _block(
                system, designs, thresholds, scenario, index, n, seed + index,
                listeners, progress, chunk,
            )  # fmt: skip
            blocks.append(block)
            if on_block is not None:
                on_block(block)
        return SoakSummary(tuple(blocks), system.frame_period)
    # Forked workers start at once with the design already loaded, and leave no helper process
    # behind (spawn's resource tracker outlives the pool); spawn where there is no fork.
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=context) as pool:
        futures = [
            pool.submit(_block, system, designs, thresholds, scenario, index, n, seed + index)
            for index, n in enumerate(sizes)
        ]
        for future in futures:  # in block order, each as soon as it and those before are done
            block = future.result()
            blocks.append(block)
            if on_block is not None:
                on_block(block)
    return SoakSummary(tuple(blocks), system.frame_period)
