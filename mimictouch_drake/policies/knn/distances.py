"""The demonstration library's exact distance, and the numpy search that takes it to every key.

The distance of a query to a key is the weighted sum of the per-input Euclidean distances,
``w_T d_T + w_A d_A + w_pose d_pose``. Each per-input distance is computed the same way whichever
search asks for it: float32 differences, their squares summed over the key's own row by einsum (so
a key's distance depends on that key alone: the same bits whichever rows are asked for, and in
whatever order), its square root and the weighted sum in float64. That is what makes the numpy and
faiss searches agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_BLOCK_BYTES = 1 << 19  # float32 differences of a block of rows, small enough to stay in the cache


def weighted_distances(keys: dict, active: Sequence[tuple[str, float]],
                       queries: Sequence[np.ndarray], rows: np.ndarray | None = None) -> np.ndarray:
    """(n,) float64 distances of the keys `rows` (default all N) to one query.

    `keys` maps each input to its (N, D) float32 normalized keys, `active` lists the (input,
    weight > 0) pairs and `queries` the active inputs' (D,) float32 normalized query, in the same
    order."""
    n = len(keys[active[0][0]]) if rows is None else len(rows)
    total = np.zeros(n)
    squares = np.empty(n, np.float32)
    for (m, w), q in zip(active, queries):
        x = keys[m]
        if rows is None:  # block by block, so that no (N, D) difference is made
            step = max(1, _BLOCK_BYTES // (4 * x.shape[1]))
            difference = np.empty((min(step, n), x.shape[1]), np.float32)
            for s in range(0, n, step):
                block = difference[:min(step, n - s)]
                np.subtract(x[s:s + step], q, out=block)
                np.einsum("ij,ij->i", block, block, out=squares[s:s + step])
        else:
            difference = x[rows]
            difference -= q
            np.einsum("ij,ij->i", difference, difference, out=squares)
        total += w * np.sqrt(squares.astype(np.float64))
    return total


def k_smallest(distances: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(indices (k,), distances (k,)) of the k smallest `distances`, sorted by (distance, index)."""
    # The k smallest and every key tied with the k-th, then ordered.
    kth = distances[np.argpartition(distances, k - 1)[k - 1]]
    candidates = np.flatnonzero(distances <= kth)
    order = candidates[np.argsort(distances[candidates], kind="stable")[:k]]
    return order, distances[order]
