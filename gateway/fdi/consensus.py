"""k-of-n consensus of the gateways' verdicts, sans I/O: status frames in, a verdict per agent out.

Every agent is watched by several gateways (its own and those whose neighbourhood holds it:
:meth:`gateway.model.topology.Topology.monitored`). One gateway can be wrong: a fault of its
own (its filter, its clock, its inputs), or one that lies. :class:`Consensus` combines the
latest ``GW_Status`` verdicts of the gateways that watch each agent:

* a *vote* is an ``OK`` or ``FAULT`` verdict from a gateway that is not silent; ``COMM_LOST``,
  ``NOT_READY`` and ``DATA_INVALID`` abstain (that gateway cannot judge the agent now);
* the consolidated verdict is ``FAULT`` when at least ``k`` votes are ``FAULT``, ``OK`` when at
  least ``k`` are ``OK``, and ``NOT_READY`` when neither reaches ``k`` (no quorum). ``k``
  defaults to a majority of the ``n`` gateways that watch the agent (2 of 3); with
  ``k <= n/2`` both could reach it, and ``FAULT`` wins (a diagnosis reports a fault it cannot
  rule out);
* a gateway *disagrees* when its vote about some agent contradicts a consolidated ``OK`` or
  ``FAULT``; it is *silent* when its newest status frame (or, before its first, the first
  cycle the arbiter saw) is more than ``silence_cycles`` cycles older than the newest cycle
  seen (gateways send one at least every 10 cycles). A silent gateway does not vote.

So one gateway that always says ``OK``, or always ``FAULT``, changes no consolidated verdict
while the others agree (``tests/fdi/test_consensus.py``), and is named as disagreeing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from gateway.bus.protocol import AgentState, Counter
from gateway.errors import ConfigError

VOTES = (AgentState.OK, AgentState.FAULT)


@dataclass(frozen=True, slots=True)
class ConsensusConfig:
    """``quorum``: votes needed (``None``: a majority of the gateways watching each agent);
    ``silence_cycles``: a gateway whose newest status is older than this is silent."""

    quorum: int | None = None
    silence_cycles: int = 50

    def __post_init__(self) -> None:
        q = self.quorum
        if q is not None and not (isinstance(q, int) and q >= 1):
            raise ConfigError(f"quorum: expected an integer >= 1 or None, got {q!r}")
        s = self.silence_cycles
        if not (isinstance(s, int) and s >= 1):
            raise ConfigError(f"silence_cycles: expected an integer >= 1, got {s!r}")


@dataclass(frozen=True, slots=True)
class ConsensusReport:
    """The consolidated verdicts at ``cycle`` (unwrapped), and who dissents or is silent."""

    cycle: int
    states: dict[int, AgentState]  # per agent
    votes: dict[int, tuple[int, int]]  # per agent: (OK votes, FAULT votes)
    disagreeing: frozenset[int]  # gateways
    silent: frozenset[int]  # gateways

    @property
    def fault_mask(self) -> int:
        return sum(1 << (j - 1) for j, s in self.states.items() if s is AgentState.FAULT)


class Consensus:
    """The consensus over ``watchers`` (per agent: the gateways that watch it)."""

    def __init__(
        self,
        watchers: Mapping[int, tuple[int, ...]],
        cycle_counter: Counter,
        config: ConsensusConfig | None = None,
    ) -> None:
        self.config = config or ConsensusConfig()
        self.watchers = {j: tuple(g) for j, g in sorted(watchers.items())}
        self.quorum: dict[int, int] = {}
        for j, gateways in self.watchers.items():
            if not gateways:
                raise ConfigError(f"agent {j}: no gateway watches it")
            k = self.config.quorum or len(gateways) // 2 + 1
            if k > len(gateways):
                raise ConfigError(
                    f"quorum: agent {j} is watched by {len(gateways)} gateways"
                    f" {list(gateways)}, a quorum of {k} can never be reached"
                )
            self.quorum[j] = k
        self.gateways = tuple(sorted({g for gs in self.watchers.values() for g in gs}))
        self._counter = cycle_counter
        self._latest: int | None = None  # newest cycle seen (unwrapped)
        self._first: int | None = None  # the first: a gateway not heard since is silent later
        # per gateway: cycle of its newest status frame and its verdicts
        self._status: dict[int, tuple[int, Mapping[int, AgentState]]] = {}
        # The last decision, and the cycle from which some gateway's silence changes it: until
        # a status frame is taken or that cycle comes, deciding again gives the same verdicts.
        self._report: ConsensusReport | None = None
        self._silence_due = math.inf

    @classmethod
    def of_topology(
        cls,
        monitored: Mapping[int, tuple[int, ...]],
        cycle_counter: Counter,
        config: ConsensusConfig | None = None,
    ) -> Consensus:
        """From each gateway's monitored agents (:meth:`Topology.monitored`)."""
        watchers: dict[int, list[int]] = {}
        for gateway, agents in monitored.items():
            for j in agents:
                watchers.setdefault(j, []).append(gateway)
        return cls({j: tuple(sorted(g)) for j, g in watchers.items()}, cycle_counter, config)

    def on_cycle(self, counter: int) -> None:
        """A SYNC of cycle ``counter`` (one the caller's sequence check accepted): the clock
        that status frames and silence are judged against."""
        cycle = self._counter.unwrap(counter, self._latest)
        if self._first is None:
            self._first = cycle
        if self._latest is None or cycle > self._latest:
            self._latest = cycle

    @property
    def heard(self) -> bool:
        """Has any gateway's status frame come?"""
        return bool(self._status)

    def on_status(self, gateway: int, counter: int, states: Mapping[int, AgentState]) -> bool:
        """A status frame of ``gateway`` for cycle ``counter``: taken (True) when its cycle is
        one the SYNCs have reached (a gateway reports the cycles it has seen; one cycle ahead
        is allowed for frames overtaken on the way) and not older than the silence time, nor
        than the gateway's newest. Refused (False): before the first SYNC, or a cycle outside
        that window (junk that passed the CRC, or a forged frame, must not stick as the
        gateway's vote). Frames of gateways that watch nothing here are ignored (True)."""
        if gateway not in self.gateways:
            return True
        if self._latest is None:
            return False
        cycle = self._counter.unwrap(counter, self._latest)
        if not self._latest - self.config.silence_cycles <= cycle <= self._latest + 1:
            return False
        newest = self._status.get(gateway)
        if newest is None or cycle >= newest[0]:
            self._status[gateway] = (cycle, dict(states))
            self._report = None
        return True

    def decide(self) -> ConsensusReport:
        """The consolidated verdicts now (the last decision, at the newest cycle, while no
        status frame has been taken and no gateway's silence has begun since)."""
        latest = self._latest if self._latest is not None else 0
        last = self._report
        if last is not None and latest < self._silence_due:
            if last.cycle != latest:
                last = self._report = dataclasses.replace(last, cycle=latest)
            return last
        first = self._first if self._first is not None else 0
        heard = {g: self._status[g][0] if g in self._status else first for g in self.gateways}
        silent = frozenset(
            g for g, cycle in heard.items() if latest - cycle > self.config.silence_cycles
        )
        # The first cycle at which a gateway that still votes falls silent.
        voting = [cycle for g, cycle in heard.items() if g not in silent]
        self._silence_due = min(voting, default=math.inf) + self.config.silence_cycles + 1
        states: dict[int, AgentState] = {}
        votes: dict[int, tuple[int, int]] = {}
        disagreeing: set[int] = set()
        for j, gateways in self.watchers.items():
            cast = {
                g: self._status[g][1].get(j, AgentState.NOT_MONITORED)
                for g in gateways
                if g in self._status and g not in silent
            }
            ok = sum(1 for s in cast.values() if s is AgentState.OK)
            fault = sum(1 for s in cast.values() if s is AgentState.FAULT)
            k = self.quorum[j]
            state = (
                AgentState.FAULT
                if fault >= k
                else AgentState.OK
                if ok >= k
                else AgentState.NOT_READY
            )
            states[j], votes[j] = state, (ok, fault)
            if state in VOTES:
                disagreeing |= {g for g, s in cast.items() if s in VOTES and s is not state}
        self._report = ConsensusReport(latest, states, votes, frozenset(disagreeing), silent)
        return self._report
