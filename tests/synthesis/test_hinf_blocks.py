"""Norms and spectra block by block: exact structure only, the same values as the whole system.

The block structure is read off the matrices (:mod:`gateway.synthesis.hinf_blocks`); these tests
check that it is found where it is exact, refused where any coupling is left, and that the
verified norms of the deployed designs (3 agents, and 6 agents all-to-all) are those of the
whole closed loop computed as one block, as :func:`hinf_norm` did before the decomposition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.model.system import SystemConfig
from gateway.store.config import replicated_system
from gateway.synthesis import hinf
from gateway.synthesis.design import FilterDesign
from gateway.synthesis.hinf import BlockCache, hinf_norm, spectral_radius
from gateway.synthesis.hinf_blocks import diagonal_blocks
from gateway.synthesis.methods import DiscreteSynthesis
from gateway.synthesis.verify import ClosedLoop, SharedWork, closed_loop, verify

FloatArray = NDArray[np.float64]
System = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


def resonance(zeta: float, omega_n: float) -> System:
    """``ω_n² / (s² + 2 ζ ω_n s + ω_n²)``; its peak is ``1 / (2 ζ sqrt(1 - ζ²))``."""
    a = np.array([[0.0, 1.0], [-(omega_n**2), -2.0 * zeta * omega_n]])
    return a, np.array([[0.0], [omega_n**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))


def peak(zeta: float) -> float:
    return 1.0 / (2.0 * zeta * math.sqrt(1.0 - zeta**2))


def interleaved(first: System, second: System) -> tuple[System, FloatArray]:
    """Both systems side by side, with their states interleaved (``order``: the permutation)."""
    a = np.zeros((4, 4))
    a[:2, :2], a[2:, 2:] = first[0], second[0]
    b = np.zeros((4, 2))
    b[:2, :1], b[2:, 1:] = first[1], second[1]
    c = np.zeros((2, 4))
    c[:1, :2], c[1:, 2:] = first[2], second[2]
    order = np.array([0, 2, 1, 3])  # new state k is old state order[k]
    return (a[np.ix_(order, order)], b[order], c[:, order], np.zeros((2, 2))), order


def test_blocks_are_found_in_any_state_order() -> None:
    (a, b, c, d), _ = interleaved(resonance(0.05, 2.0), resonance(0.01, 30.0))
    blocks = diagonal_blocks(a, b, c, d)
    assert [(x.states.tolist(), x.inputs.tolist(), x.outputs.tolist()) for x in blocks] == [
        ([0, 2], [0], [0]),
        ([1, 3], [1], [1]),
    ]


@pytest.mark.parametrize("where", ["A", "B", "C", "D"])
def test_a_coupling_of_any_size_joins_the_blocks(where: str) -> None:
    # The tolerance is zero: a rounding residue between two blocks makes them one.
    (a, b, c, d), _ = interleaved(resonance(0.05, 2.0), resonance(0.01, 30.0))
    {"A": a, "B": b, "C": c, "D": d}[where][0, 1] = 1e-300
    assert len(diagonal_blocks(a, b, c, d)) == 1


def test_norm_of_a_block_diagonal_system_is_its_largest_blocks() -> None:
    (a, b, c, d), _ = interleaved(resonance(0.05, 2.0), resonance(0.01, 30.0))
    result = hinf_norm(a, b, c, d)
    expected = peak(0.01)  # closed form; the other block peaks at 1/(2·0.05·...) ≈ 10
    assert result.lower <= expected * (1 + 1e-12)
    assert result.upper >= expected * (1 - 1e-12)
    assert result.upper / result.lower - 1 <= 1e-6
    assert result.peak_frequency == pytest.approx(30.0 * math.sqrt(1 - 2 * 0.01**2), rel=1e-6)


def test_coupled_blocks_are_computed_whole() -> None:
    # Block 1's output drives block 2 (a series connection): G = [[G1, 0], [G2 G1, G2]] is not
    # block-diagonal and its norm is not the largest block's. Reference: G's largest singular
    # value from the closed forms on a dense grid.
    a1, b1, c1, _ = resonance(0.3, 2.0)
    a = np.zeros((4, 4))
    a[:2, :2] = a[2:, 2:] = a1
    a[2:, :2] = b1 @ c1  # y_1 into block 2's input
    b = np.zeros((4, 2))
    b[:2, :1] = b[2:, 1:] = b1
    c = np.zeros((2, 4))
    c[:1, :2] = c[1:, 2:] = c1
    d = np.zeros((2, 2))
    assert len(diagonal_blocks(a, b, c, d)) == 1
    w = np.linspace(0.0, 10.0, 100_001)
    g1 = 4.0 / ((1j * w) ** 2 + 1.2j * w + 4.0)
    g = np.zeros((w.size, 2, 2), dtype=complex)
    g[:, 0, 0], g[:, 1, 0], g[:, 1, 1] = g1, g1 * g1, g1
    expected = float(np.max(np.linalg.norm(g, ord=2, axis=(1, 2))))
    result = hinf_norm(a, b, c, d)
    assert result.value == pytest.approx(expected, rel=1e-6)
    assert result.value > 1.1 * peak(0.3)  # the largest block's norm would be wrong


def test_an_unstable_block_without_inputs_makes_the_norm_infinite() -> None:
    a = np.diag([-1.0, 0.5])
    b = np.array([[1.0], [0.0]])
    c = np.array([[1.0, 0.0]])
    assert len(diagonal_blocks(a, b, c, np.zeros((1, 1)))) == 2
    result = hinf_norm(a, b, c, [[0.0]])
    assert not result.stable
    assert result.value == math.inf
    assert spectral_radius(a) == pytest.approx(1.0, rel=1e-12)


def test_spectral_radius_block_by_block() -> None:
    (a, _, _, _), _ = interleaved(resonance(0.05, 2.0), resonance(0.01, 30.0))
    assert len(diagonal_blocks(a, np.zeros((4, 0)), np.zeros((0, 4)), np.zeros((0, 0)))) == 2
    assert spectral_radius(a) == pytest.approx(30.0, rel=1e-12)  # |p| = ω_n for ζ < 1


def test_a_cache_serves_identical_blocks_only() -> None:
    first, second = resonance(0.05, 2.0), resonance(0.01, 30.0)
    (a, b, c, d), _ = interleaved(first, second)
    cache = BlockCache()
    together = hinf_norm(a, b, c, d, cache=cache)
    assert len(cache) == 2
    alone = hinf_norm(*second, cache=cache)
    assert len(cache) == 2  # the same block, bit for bit: served
    assert alone.value == pytest.approx(peak(0.01), rel=1e-6)
    assert together.value == alone.value
    nudged = hinf_norm(*resonance(0.01 * (1 + 1e-15), 30.0), cache=cache)
    assert len(cache) == 3  # one bit different: computed
    assert nudged.value == pytest.approx(peak(0.01), rel=1e-6)
    tighter = hinf_norm(*second, rtol=1e-9, cache=cache)
    assert len(cache) == 4  # other options: computed
    assert tighter.upper / tighter.lower - 1 <= 1e-9


# --- the deployed designs: block by block equals the whole closed loop ----------------------


CHANNELS = {
    "fault": (("f",), True),
    "disturbance": (("d", "n"), False),
    "command": (("u",), False),
    "joint": (("f", "d", "n"), True),
}


def dense_norm(loop: ClosedLoop, inputs: tuple[str, ...], *, matched: bool) -> float:
    """The whole closed loop as one block: the computation before the decomposition."""
    b = np.hstack([loop.B[g] for g in inputs])
    c = loop.C_e if matched else loop.C_r
    d = np.hstack([(loop.D_e if matched else loop.D_r)[g] for g in inputs])
    return hinf._block_norm(loop.A, b, c, d, discrete=True, rtol=1e-6).upper


def dense_radius(a: FloatArray) -> float:
    balanced = sla.matrix_balance(a, permute=False)[0]
    return float(np.max(np.abs(np.linalg.eigvals(balanced))))


def check_against_dense(
    designs: list[FilterDesign], system: SystemConfig, dense: tuple[int, ...]
) -> None:
    """Verify every design block by block (sharing the work); compare gateways ``dense``."""
    shared = SharedWork.of(system.models, system.frame_period)
    for design in designs:
        checked = verify(design, system.models, system.paper.lambdas, shared)
        assert checked.accepted, checked.verification.reasons
        if design.agent_id not in dense:
            continue
        loop = closed_loop(design, system.models)
        members = len(design.members)
        f = loop.B["f"]
        # The structure the block path used is there: one block per monitored agent.
        assert len(diagonal_blocks(loop.A, f, loop.C_e, loop.D_e["f"])) == members
        norms = checked.verification.norms
        for name, (inputs, matched) in CHANNELS.items():
            got, whole = getattr(norms, name), dense_norm(loop, inputs, matched=matched)
            if name == "command":
                # T_ru = 0 by construction: both are rounding (1e-12), not comparable values.
                assert got < 1e-9
                assert whole < 1e-9
            else:
                assert got == pytest.approx(whole, rel=1e-6), (design.agent_id, name)
        radius = checked.verification.spectral_radius
        assert radius == pytest.approx(dense_radius(loop.A), rel=1e-12)


def test_three_agents_verified_norms_equal_the_whole_closed_loops(
    designs: dict[int, FilterDesign], system: SystemConfig
) -> None:
    check_against_dense(list(designs.values()), system, dense=system.agent_ids)


@pytest.mark.slow
def test_six_agents_all_to_all_verified_norms_equal_the_whole_closed_loops() -> None:
    system = replicated_system(6, "complete")
    outcomes = DiscreteSynthesis().design(system)
    found = [o.design for o in outcomes if o.design is not None]
    assert len(found) == 6
    assert all(len(d.members) == 6 for d in found)
    # Every gateway monitors all six agents (its closed loop is gateway 1's, the blocks in
    # another order); the whole closed loop of two of them is enough to compute densely.
    check_against_dense(found, system, dense=(1, 6))


def test_shared_work_for_another_period_is_refused(
    designs: dict[int, FilterDesign], system: SystemConfig
) -> None:
    shared = SharedWork.of(system.models, 2 * system.frame_period)
    with pytest.raises(ConfigError, match=r"shared\.dt: expected the design's period 0\.001"):
        verify(designs[1], system.models, system.paper.lambdas, shared)
