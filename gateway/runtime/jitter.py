"""Seeded jitter on the embedded bus: ECU position frames delivered late or not at all.

The embedded bus (:func:`gateway.runtime.node.run_embedded`) delivers every frame of cycle
``k`` before the SYNC of ``k + 1``, so on it no frame is ever late. A real bus is not like
that: a loaded ECU answers a SYNC a few periods late, or a frame is lost. :class:`BusJitter`
says how often; the bus-fault injector (:class:`gateway.sim.bus_faults.FaultInjector`) decides
it frame by frame from a seeded numpy ``Generator``, without a clock, a bus or real time: the
same seed and the same frames give the same delays and drops, so a jittered run is as
reproducible as a clean one. The jitter is one rule of that injector, after the scenario's
``bus_faults``: one mechanism for both.

``run_embedded`` offers the jitter the ``ECU_Position`` frames only, never the SYNC or the
gateways' frames. :class:`JitterInjector` is the jitter alone on opaque items, for a runner
(or a test) that has no frames.
"""

from __future__ import annotations

from typing import Generic, TypeVar

from gateway.sim.bus_faults import BusJitter, FaultInjector, JitterCounts, RawFrame

T = TypeVar("T")

_ANY = RawFrame(0, b"")


class JitterInjector(Generic[T]):
    """Decides, item by item, whether an item goes now, later or never (:class:`BusJitter`).

    ``offer(item, k)`` for an item of cycle ``k``: ``True`` means send it now; ``False`` means
    the injector dropped it or holds it until ``due(k + d)`` returns it. The items are opaque
    (the runner's frames and whatever it needs to send them).
    """

    def __init__(self, jitter: BusJitter) -> None:
        self.jitter = jitter
        self._injector: FaultInjector[T] = FaultInjector(jitter=jitter)

    def offer(self, item: T, cycle: int) -> bool:
        """Whether to send ``item``, a frame of ``cycle``, now."""
        return bool(self._injector.offer(_ANY, item, cycle, 0.0))

    def due(self, cycle: int) -> list[T]:
        """The held items to send right after the SYNC of ``cycle``, in the order held."""
        return [item for _, item in self._injector.due(cycle, 0.0) if item is not None]

    @property
    def counts(self) -> JitterCounts:
        counts = self._injector.jitter_counts
        assert counts is not None
        return counts


__all__ = ["BusJitter", "JitterCounts", "JitterInjector"]
