"""Seeded jitter on the embedded bus: ECU position frames delivered late or not at all.

The embedded bus (:func:`gateway.runtime.node.run_embedded`) delivers every frame of cycle
``k`` before the SYNC of ``k + 1``, so on it no frame is ever late. A real bus is not like
that: a loaded ECU answers a SYNC a few periods late, or a frame is lost. :class:`BusJitter`
says how often, :class:`JitterInjector` decides it frame by frame from a seeded numpy
``Generator``, without a clock, a bus or real time: the same seed and the same frames give the
same delays and drops, so a jittered run is as reproducible as a clean one.

The injector only decides; the runner sends. Which frames are offered to it is the runner's
choice (``run_embedded`` offers the ``ECU_Position`` frames only, never the SYNC or the
gateways' frames).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from gateway.errors import ConfigError

T = TypeVar("T")

_BLOCK = 4096
"""Uniforms drawn from the generator at a time (two per frame); the stream, and so every
decision, is the same whatever the block size."""


def _fraction(name: str, value: object) -> None:
    if not (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and 0.0 <= value <= 1.0
    ):
        raise ConfigError(f"jitter.{name}: expected a fraction in [0, 1], got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class BusJitter:
    """How often position frames are delayed or dropped on the embedded bus.

    Every position frame, independently: dropped (never sent) with probability
    ``drop_fraction``, else delayed with probability ``delay_fraction``, else sent at once.
    A frame of cycle ``k`` delayed by ``d`` cycles (``d`` uniform in
    ``1..max_delay_cycles``) is sent right after the SYNC of cycle ``k + d``, before any node
    has answered that SYNC; frames due in the same cycle go out in the order they were held.

    Attributes
    ----------
    delay_fraction
        Fraction of the position frames that are delayed, in [0, 1].
    max_delay_cycles
        Longest delay, in cycles (>= 1).
    drop_fraction
        Fraction of the position frames that are never sent, in [0, 1]; with
        ``delay_fraction`` at most 1.
    seed
        Seed of the numpy ``Generator`` that decides (>= 0).
    """

    delay_fraction: float = 0.05
    max_delay_cycles: int = 5
    drop_fraction: float = 0.001
    seed: int

    def __post_init__(self) -> None:
        _fraction("delay_fraction", self.delay_fraction)
        _fraction("drop_fraction", self.drop_fraction)
        if self.delay_fraction + self.drop_fraction > 1.0:
            raise ConfigError(
                "jitter: expected delay_fraction + drop_fraction <= 1 (a frame is delayed,"
                f" dropped or on time), got {self.delay_fraction!r} + {self.drop_fraction!r}"
            )
        if not (
            isinstance(self.max_delay_cycles, int)
            and not isinstance(self.max_delay_cycles, bool)
            and self.max_delay_cycles >= 1
        ):
            raise ConfigError(
                f"jitter.max_delay_cycles: expected an integer >= 1, got {self.max_delay_cycles!r}"
            )
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ConfigError(f"jitter.seed: expected an integer >= 0, got {self.seed!r}")


@dataclass(frozen=True, slots=True)
class JitterCounts:
    """What an injector did.

    Attributes
    ----------
    offered
        Frames it decided about.
    delayed
        Frames it held back (each sent later, unless the run ended first).
    dropped
        Frames never sent.
    undelivered
        Delayed frames still held when the counts were taken (at the end of a run: due
        after its last cycle, so never sent).
    """

    offered: int
    delayed: int
    dropped: int
    undelivered: int


class JitterInjector(Generic[T]):
    """Decides, frame by frame, whether a frame goes now, later or never (:class:`BusJitter`).

    ``offer(item, k)`` for a frame of cycle ``k``: ``True`` means send it now; ``False`` means
    the injector dropped it or holds it until ``due(k + d)`` returns it. The items are opaque
    (the runner's frames and whatever it needs to send them).
    """

    def __init__(self, jitter: BusJitter) -> None:
        self.jitter = jitter
        self._rng = np.random.default_rng(jitter.seed)
        self._draws = np.empty((0, 2))
        self._next = 0
        self._held: dict[int, deque[T]] = {}
        self._offered = self._delayed = self._dropped = 0

    def _draw(self) -> tuple[float, float]:
        if self._next == len(self._draws):
            self._draws = self._rng.random((_BLOCK // 2, 2))
            self._next = 0
        fate, delay = self._draws[self._next]
        self._next += 1
        return float(fate), float(delay)

    def offer(self, item: T, cycle: int) -> bool:
        """Whether to send ``item``, a frame of ``cycle``, now."""
        self._offered += 1
        fate, delay = self._draw()
        if fate < self.jitter.drop_fraction:
            self._dropped += 1
            return False
        if fate < self.jitter.drop_fraction + self.jitter.delay_fraction:
            self._delayed += 1
            d = 1 + min(int(delay * self.jitter.max_delay_cycles), self.jitter.max_delay_cycles - 1)
            self._held.setdefault(cycle + d, deque()).append(item)
            return False
        return True

    def due(self, cycle: int) -> list[T]:
        """The held frames to send right after the SYNC of ``cycle``, in the order held."""
        held = self._held.pop(cycle, None)
        return [] if held is None else list(held)

    @property
    def counts(self) -> JitterCounts:
        undelivered = sum(len(q) for q in self._held.values())
        return JitterCounts(self._offered, self._delayed, self._dropped, undelivered)


__all__ = ["BusJitter", "JitterCounts", "JitterInjector"]
