"""The consensus arbiter on a bus: GW_Status frames in, ``FDI_Consensus`` frames out.

:class:`ArbiterNode` decodes the SYNC (its clock) and every gateway's ``GW_Status``, feeds them
to the :class:`gateway.fdi.consensus.Consensus` core and sends the consolidated verdicts as the
gateways send theirs: every ``status_every`` SYNCs (10: the DBC's 10 ms at 1 ms) and on the
next SYNC when a verdict, the disagreeing gateways or the silent ones change (one decision a
cycle, from every status frame of the cycle before). Its clock is the SYNC, accepted only in
sequence (:class:`gateway.bus.e2e.SequenceReceiver`, as the gateways and the ECUs check it),
and a status frame counts only for a cycle that clock has reached: one forged or junk frame
moves nothing. It only listens otherwise: it never
sends before the first status frame, and it does not act on the loop.
"""

from __future__ import annotations

import time

import can

from gateway.bus.codec import CONSENSUS, FrameCodec
from gateway.bus.e2e import E2EStatus, SequenceReceiver
from gateway.bus.frames import CommandFrame, StatusFrame
from gateway.errors import ConfigError
from gateway.fdi.consensus import Consensus, ConsensusReport
from gateway.runtime.node import Clock, EventLog, decoded

STATUS_EVERY = 10  # SYNCs between two cyclic FDI_Consensus frames (GenMsgCycleTime 10 ms)


class ArbiterNode:
    """The arbiter over ``consensus`` on the frames of ``codec``."""

    def __init__(
        self,
        codec: FrameCodec,
        consensus: Consensus,
        *,
        status_every: int = STATUS_EVERY,
        clock: Clock = time.monotonic,
    ) -> None:
        if not codec.has("consensus"):
            raise ConfigError(
                f"{codec.path}: the arbiter sends {CONSENSUS!r}; expected it in the bus"
                " definition, found none"
            )
        self.codec = codec
        self.consensus = consensus
        self.status_every = status_every
        self.clock = clock
        self._command = codec.frame_id("command")
        self._statuses = {codec.frame_id("status", g) for g in consensus.gateways}
        self.events = EventLog()
        self.bad = 0  # frames of interest that failed their checks
        self.sync_check = SequenceReceiver(
            codec.counters
        )  # the SYNC's E2E sequence, as a gateway's
        self.refused = 0  # status frames outside the SYNC clock
        self.sent = 0
        self.last_activity: float | None = None
        self.report: ConsensusReport | None = None  # the newest one sent
        self._alive = 0
        self._since = 0  # SYNCs since the last frame sent

    def on_message(self, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id != self._command and msg.arbitration_id not in self._statuses:
            return []
        frame, error = decoded(self.codec, msg)
        if error is not None or frame is None:
            self.bad += error is not None
            return []
        self.last_activity = self.clock()
        if isinstance(frame, StatusFrame):
            if not self.consensus.on_status(frame.agent, frame.cycle, frame.states):
                self.refused += 1
                if self.refused == 1:
                    self.events.append(
                        f"gateway {frame.agent}: status frame of counter {frame.cycle} refused,"
                        " outside the SYNC clock (first of its kind)"
                    )
        elif isinstance(frame, CommandFrame):
            cycle = self.codec.counters.cycle.unwrap(frame.cycle, self.sync_check.cycle)
            status = self.sync_check.check(cycle, frame.alive)
            if status is E2EStatus.WRONG_SEQUENCE and self.sync_check.refused == 1:
                self.events.append(
                    f"SYNC refused: counter {frame.cycle}, alive {frame.alive} out of sequence"
                    " (first of its kind)"
                )
            if status in (E2EStatus.OK, E2EStatus.OK_SOME_LOST, E2EStatus.RESYNC):
                self.consensus.on_cycle(frame.cycle)
                return self._on_sync()
        return []

    def _on_sync(self) -> list[can.Message]:
        """Decide on each SYNC, from the status frames of the cycles before (a gateway sends
        its verdicts about cycle k after the SYNC of k): send when the consensus differs from
        the one last sent, or ``status_every`` SYNCs after it."""
        self._since += 1
        if not self.consensus.heard:
            return []
        report = self.consensus.decide()
        last = self.report
        if (
            last is not None
            and self._since < self.status_every
            and (report.states, report.disagreeing, report.silent)
            == (last.states, last.disagreeing, last.silent)
        ):
            return []
        return self._send(report)

    def _send(self, report: ConsensusReport) -> list[can.Message]:
        self._events(report)
        encoded = self.codec.encode_consensus(
            report.cycle,
            self._alive,
            report.states,
            sorted(report.disagreeing),
            sorted(report.silent),
        )
        self._alive = self.codec.counters.alive.advance(self._alive)
        self._since = 0
        self.sent += 1
        self.report = report
        return [encoded.message]

    def _events(self, report: ConsensusReport) -> None:
        last = self.report
        k = report.cycle
        for j, state in report.states.items():
            before = None if last is None else last.states[j]
            if state is not before:
                was = "-" if before is None else before.name
                ok, fault = report.votes[j]
                self.events.append(
                    f"agent {j}: {was} -> {state.name} ({ok} OK, {fault} FAULT votes) (cycle {k})"
                )
        for name, now, then in (
            ("disagrees", report.disagreeing, frozenset() if last is None else last.disagreeing),
            ("silent", report.silent, frozenset() if last is None else last.silent),
        ):
            for g in sorted(now - then):
                self.events.append(f"gateway {g}: {name} (cycle {k})")
            for g in sorted(then - now):
                self.events.append(f"gateway {g}: no longer {name} (cycle {k})")
