"""Threshold evaluation with persistence: the same logic live (per cycle) and offline (arrays),
and the confirmation of a fault that the gateway reports (:class:`FaultConfirmation`).

A component *exceeds* when ``r > upper`` or ``r < lower`` (the thresholds of equation (41)).
An alarm is *raised* when at least ``k`` of the last ``n`` cycles exceeded and *cleared* when
none of the last ``n`` did (hysteresis: between the two it keeps its state).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.model.agents import FloatArray


@dataclass(frozen=True, slots=True)
class Persistence:
    """``k`` of ``n`` cycles."""

    k: int = 3
    n: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.k, int) and isinstance(self.n, int) and 1 <= self.k <= self.n):
            raise ConfigError(
                f"persistence: expected integers 1 <= k <= n, got k={self.k!r}, n={self.n!r}"
            )


def exceedances(r: FloatArray, upper: FloatArray, lower: FloatArray) -> NDArray[np.bool_]:
    """Where ``r`` leaves ``[lower, upper]`` (broadcast on the last axis)."""
    return np.asarray((r > upper) | (r < lower))


def alarms(exceed: NDArray[np.bool_], persistence: Persistence) -> NDArray[np.bool_]:
    """Alarm state for each cycle (axis 0), vectorised over the other axes."""
    counts = np.cumsum(exceed, axis=0, dtype=np.int64)
    window = counts.copy()
    window[persistence.n :] -= counts[: -persistence.n]
    # +1 raise, 0 clear, -1 keep; forward-fill the "keep" entries with the last decision.
    decision = np.where(window >= persistence.k, 1, np.where(window == 0, 0, -1))
    index = np.where(
        decision >= 0, np.arange(decision.shape[0]).reshape(-1, *[1] * (decision.ndim - 1)), 0
    )
    np.maximum.accumulate(index, axis=0, out=index)
    filled = np.take_along_axis(decision, index, axis=0)
    filled = np.where(filled < 0, 0, filled)  # before any decision: no alarm
    return np.asarray(filled == 1)


class AlarmLatch:
    """Per-cycle version of :func:`alarms` for ``m`` components (what the gateway runs).

    The last ``n`` cycles' exceedances are a ring of rows with a running count per component,
    so a step costs O(m), not a sum over the window.
    """

    def __init__(self, components: int, persistence: Persistence) -> None:
        self.persistence = persistence
        self._ring = np.zeros((persistence.n, components), dtype=np.int64)
        self._next = 0
        self._window = np.zeros(components, dtype=np.int64)
        self.state = np.zeros(components, dtype=bool)
        self.raised = False  # some component's alarm is raised
        self._none = np.zeros(components, dtype=bool)
        self._none.flags.writeable = False
        self._passed = 0  # cycles in a row that :meth:`step_passed` took

    def reset(self, component: int) -> None:
        """Forget a component's history (after its source came back)."""
        self._ring[:, component] = 0
        self._window[component] = 0
        self.state[component] = False
        self.raised = bool(self.state.any())

    def step(self, exceed: NDArray[np.bool_]) -> NDArray[np.bool_]:
        self._passed = 0
        row = self._ring[self._next]
        self._window -= row
        row[:] = exceed
        self._window += row
        self._next = (self._next + 1) % self.persistence.n
        window = self._window
        self.state = (window >= self.persistence.k) | ((window != 0) & self.state)
        self.raised = bool(self.state.any())
        return np.array(self.state, dtype=bool)

    def step_passed(self) -> NDArray[np.bool_]:
        """:meth:`step` of a cycle on which no component exceeded. After ``n`` such cycles in a
        row the window holds none and every alarm is clear: then nothing but the ring's
        position moves (the array returned is read-only)."""
        if self._passed < self.persistence.n:
            passed = self._passed
            alarm = self.step(self._none)
            self._passed = passed + 1
            return alarm
        self._next = (self._next + 1) % self.persistence.n
        return self._none


class FaultConfirmation:
    """Diagnostic status per component in the sense of a DTC, modelled on the status bits of
    ISO 14229-1: what the gateway reports as ``FAULT`` is the *confirmed* state, not the
    per-cycle decision, so a persistent fault whose residual dips inside its band now and then
    (a jam, whenever the command passes the jammed position) is reported without a break.

    Per component, each cycle, given the per-cycle decision (the :class:`AlarmLatch`'s alarm)
    and whether the component was evaluated:

    * ``test_failed``: the decision failed this cycle (ISO bit 0, *testFailed*);
    * ``failed_this_operation_cycle``: it failed on some cycle since the gateway started
      (bit 1; a gateway's run is one operation cycle, so bit 2, *pendingDTC*, would be the
      same and is not kept apart);
    * ``confirmed``: set when the decision fails (its k-of-n persistence is the maturation),
      and kept for ``heal_cycles`` evaluated cycles without a failure after the last one
      (bit 3, *confirmedDTC*, with the healing counter ``passed``): healed on the next. A
      cycle that is not evaluated (the source lost, or not ready) neither fails nor heals;
      one judged against widened thresholds while a recovery bound holds may fail, not heal.

    ``heal_cycles = 0`` reports the per-cycle decision itself.
    """

    TEST_FAILED = 0x01
    TEST_FAILED_THIS_OPERATION_CYCLE = 0x02
    CONFIRMED = 0x08

    def __init__(self, components: int, heal_cycles: int) -> None:
        if not (isinstance(heal_cycles, int) and heal_cycles >= 0):
            raise ConfigError(f"heal_cycles: expected an integer >= 0, got {heal_cycles!r}")
        self.heal_cycles = heal_cycles
        self.test_failed = np.zeros(components, dtype=bool)
        self.failed_this_operation_cycle = np.zeros(components, dtype=bool)
        self.confirmed = np.zeros(components, dtype=bool)
        self.passed = np.zeros(components, dtype=np.int64)  # evaluated cycles since a failure
        self._any_confirmed = False
        self._none = np.zeros(components, dtype=bool)
        self._none.flags.writeable = False
        self._all = np.ones(components, dtype=bool)
        self._all.flags.writeable = False

    def step(
        self,
        failed: NDArray[np.bool_],
        evaluated: NDArray[np.bool_],
        widened: NDArray[np.bool_] | None = None,
    ) -> NDArray[np.bool_]:
        """One cycle: ``failed`` (the decision, for evaluated components) and ``evaluated``;
        returns the confirmed state. ``widened``: components judged against thresholds widened
        by a recovery bound (:meth:`gateway.fdi.recovery.Recovery.widening`) instead: a failure
        there counts, a pass does not heal (it is weaker evidence than a pass in the band)."""
        fail = failed & (evaluated if widened is None else evaluated | widened)
        self.test_failed = fail
        if not self._any_confirmed and not fail.any():  # the common cycle: nothing to keep
            self.passed += evaluated
            return self.confirmed
        self.failed_this_operation_cycle |= fail
        self.passed = np.where(fail, 0, self.passed + evaluated)
        self.confirmed = fail | (self.confirmed & (self.passed <= self.heal_cycles))
        self._any_confirmed = bool(self.confirmed.any())
        return self.confirmed

    def step_passed(self) -> NDArray[np.bool_]:
        """:meth:`step` of a cycle on which every component was evaluated and none failed."""
        if self._any_confirmed:
            return self.step(self._none, self._all)
        self.test_failed = self._none
        self.passed += 1
        return self.confirmed

    @property
    def any_confirmed(self) -> bool:
        return self._any_confirmed

    def status(self) -> NDArray[np.uint8]:
        """The status byte per component (the bits above)."""
        return np.asarray(
            self.test_failed * self.TEST_FAILED
            + self.failed_this_operation_cycle * self.TEST_FAILED_THIS_OPERATION_CYCLE
            + self.confirmed * self.CONFIRMED,
            dtype=np.uint8,
        )
