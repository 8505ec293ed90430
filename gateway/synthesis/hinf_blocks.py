"""The exact block-diagonal structure of a state-space system, found from its zero pattern.

A gateway's closed loop (:func:`gateway.synthesis.verify.closed_loop`) stacks one subsystem per
monitored agent: that agent's plant, its block of the filter and its reference, driven by that
agent's own inputs and producing that agent's residual component. Nothing is assumed about it:
:func:`diagonal_blocks` reads the blocks off the matrices as the connected components of the
graph whose nodes are the states, inputs and outputs and whose edges are the nonzero entries of
``A``, ``B``, ``C`` and ``D``. An entry couples two blocks unless it is exactly zero (the
tolerance is zero), so the decomposition is exact: after permuting states, inputs and outputs,
``A``, ``B``, ``C`` and ``D`` are block-diagonal with these blocks, ``G`` is block-diagonal
too, ``‖G‖∞`` is the largest of the blocks' norms and the spectrum of ``A`` is the union of
theirs. A coupling of any size, even a rounding residue, merges the blocks it touches; a system
without this structure is one block, computed whole (the dense computation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

IndexArray = NDArray[np.intp]

__all__ = ["Block", "diagonal_blocks"]


@dataclass(frozen=True, slots=True)
class Block:
    """Indices (ascending) of the states, inputs and outputs of one diagonal block."""

    states: IndexArray
    inputs: IndexArray
    outputs: IndexArray


def diagonal_blocks(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], d: NDArray[np.float64]
) -> tuple[Block, ...]:
    """The finest partition of the states, inputs and outputs that block-diagonalises the system.

    Parameters
    ----------
    a, b, c, d:
        Checked matrices of shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.

    Returns
    -------
    tuple of Block
        Every state, input and output is in exactly one block, and every entry between two
        different blocks is exactly zero. A block may have no states (a part of ``D`` only), no
        inputs or no outputs (its transfer function is zero; its states still count for the
        spectrum). Blocks come in the order of their first state (then input, then output), and
        a system without exact zeros between its parts is one block.
    """
    n, m, p = a.shape[0], b.shape[1], c.shape[0]
    rows, cols = [], []
    for matrix, row_offset, col_offset in ((a, 0, 0), (b, 0, n), (c, n + m, 0), (d, n + m, n)):
        r, k = np.nonzero(matrix)
        rows.append(r + row_offset)
        cols.append(k + col_offset)
    row = np.concatenate(rows)
    col = np.concatenate(cols)
    size = n + m + p
    graph = sp.coo_array((np.ones(row.size), (row, col)), shape=(size, size)).tocsr()
    count, labels = connected_components(graph, directed=False)
    state_labels, input_labels, output_labels = labels[:n], labels[n : n + m], labels[n + m :]
    return tuple(
        Block(
            states=np.flatnonzero(state_labels == k),
            inputs=np.flatnonzero(input_labels == k),
            outputs=np.flatnonzero(output_labels == k),
        )
        for k in range(count)
    )
