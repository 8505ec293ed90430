"""Threshold decisions: hand-made cases and live/offline equivalence."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.fdi.decision import (
    AlarmLatch,
    FaultConfirmation,
    Persistence,
    alarms,
    exceedances,
)


def test_k_of_n_raise_and_clear_by_hand() -> None:
    p = Persistence(k=2, n=3)
    ex = np.array([0, 1, 0, 1, 1, 0, 0, 0, 1, 0, 0, 0], dtype=bool)[:, None]
    # window sums:   0 1 1 2 2 2 1 0 1 1 1 0
    expected = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)[:, None]
    np.testing.assert_array_equal(alarms(ex, p), expected)


def test_single_spike_never_alarms_with_persistence() -> None:
    ex = np.zeros((50, 1), dtype=bool)
    ex[10] = True
    assert not alarms(ex, Persistence(2, 5)).any()
    assert alarms(ex, Persistence(1, 5)).sum() == 5  # raised at 10, cleared after 5 clean cycles


def test_live_latch_equals_the_vectorised_decision() -> None:
    rng = np.random.default_rng(3)
    ex = rng.random((3000, 3)) < 0.25
    p = Persistence(3, 5)
    latch = AlarmLatch(3, p)
    live = np.array([latch.step(ex[k]) for k in range(ex.shape[0])])
    np.testing.assert_array_equal(live, alarms(ex, p))


def test_exceedances_two_sided() -> None:
    r = np.array([[0.0, 2.0, -3.0]])
    np.testing.assert_array_equal(
        exceedances(r, np.array([1.0, 1.0, 1.0]), np.array([-1.0, -1.0, -2.0])),
        [[False, True, True]],
    )


def test_bad_persistence() -> None:
    with pytest.raises(ConfigError, match="1 <= k <= n"):
        Persistence(4, 3)


def _confirm(
    heal: int, failed: str, evaluated: str | None = None
) -> tuple[str, list[int], FaultConfirmation]:
    """One component through ``FaultConfirmation``: ``failed`` and ``evaluated`` as strings of
    0/1 per cycle (evaluated: every cycle by default); the confirmed states as such a string,
    and the status byte of each cycle."""
    c = FaultConfirmation(1, heal)
    out, status = "", []
    for k, f in enumerate(failed):
        e = evaluated[k] if evaluated is not None else "1"
        out += "1" if c.step(np.array([f == "1"]), np.array([e == "1"]))[0] else "0"
        status.append(int(c.status()[0]))
    return out, status, c


def test_a_confirmed_fault_holds_until_it_has_passed_for_the_heal_time() -> None:
    # Dips of 1 and 2 passing cycles inside the fault; kept for 3 passing cycles, then healed.
    assert _confirm(3, "0011010011000000")[0] == "0011111111111000"
    # heal 0: the per-cycle decision itself.
    assert _confirm(0, "0011010011000000")[0] == "0011010011000000"


def test_a_cycle_not_evaluated_neither_fails_nor_heals() -> None:
    # Failed at cycles 1 and 6; cycles 2-5 not evaluated (the source lost) do not heal; the
    # evaluated passing cycles 7, 8 and 9 keep it; healed at 10. A failure reported on a cycle
    # that was not evaluated does not count.
    confirmed, _, c = _confirm(3, "01000010000", "11000011111")
    assert confirmed == "01111111110"
    assert int(c.passed[0]) == 4
    assert _confirm(3, "0010", "1100")[0] == "0000"


def test_a_cycle_judged_on_widened_thresholds_fails_but_does_not_heal() -> None:
    # Widened (a recovery's wait): cycles 3-6. The failure at 3 confirms; the passing widened
    # cycles 4-6 do not heal; the evaluated passing cycles 7, 8 and 9 keep it; healed at 10.
    c = FaultConfirmation(1, 3)
    evaluated, widened, failed = "11100001111", "00011110000", "00010000000"
    out = ""
    for f, e, w in zip(failed, evaluated, widened, strict=True):
        step = c.step(np.array([f == "1"]), np.array([e == "1"]), np.array([w == "1"]))
        out += "1" if step[0] else "0"
    assert out == "00011111110"


def test_the_status_byte_has_the_iso_14229_bits() -> None:
    _, status, _ = _confirm(2, "010000")
    failed, this_cycle, confirmed = (
        FaultConfirmation.TEST_FAILED,
        FaultConfirmation.TEST_FAILED_THIS_OPERATION_CYCLE,
        FaultConfirmation.CONFIRMED,
    )
    assert (failed, this_cycle, confirmed) == (0x01, 0x02, 0x08)
    assert status == [
        0,
        failed | this_cycle | confirmed,
        this_cycle | confirmed,
        this_cycle | confirmed,
        this_cycle,  # healed after 2 passing cycles; failed this operation cycle stays
        this_cycle,
    ]


def test_a_negative_heal_time_is_refused() -> None:
    with pytest.raises(ConfigError, match="heal_cycles: expected an integer >= 0, got -1"):
        FaultConfirmation(1, -1)
