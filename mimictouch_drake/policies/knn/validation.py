"""The choice of the demonstration library's k by leave-one-trajectory-out validation MSE.

Each trajectory's samples are queried against the other trajectories' keys (the normalization is
the whole library's), their actions predicted from the k nearest of those keys, and scored with the
paper's MSE (`mimictouch_drake.learning.action_mse`); the k with the lowest MSE is chosen (the
smaller k on a tie).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from mimictouch_drake.learning.action_mse import action_range, normalized_action_mse


def leave_one_trajectory_out_mse(keys: dict, weights: dict, trajectory_ids: np.ndarray,
                                 actions: np.ndarray, k_choices: Sequence[int],
                                 predict: Callable[[np.ndarray, np.ndarray], np.ndarray],
                                 block: int = 256) -> dict:
    """{k: the paper's MSE when every key's action is predicted from the other trajectories' keys}.

    `keys` are the normalized (N, D) keys of the inputs with a weight in `weights` ({input: w > 0});
    `predict(indices, distances)` is the library's prediction from sorted neighbours. Exact pairwise
    distances are computed in float64, in blocks of `block` rows."""
    ids = np.asarray(trajectory_ids)
    if len(np.unique(ids)) < 2:
        raise ValueError("choosing k by leave-one-trajectory-out validation needs at least 2 "
                         "trajectories; give a single k instead")
    k_choices = sorted(set(int(c) for c in k_choices))
    others = int(min(np.sum(ids != t) for t in np.unique(ids)))
    if k_choices[-1] > others:
        raise ValueError(f"k: {k_choices[-1]} is more than the {others} keys left when a "
                         "trajectory is held out")
    k_max = k_choices[-1]
    keys = {m: np.asarray(keys[m], dtype=np.float64) for m in weights}
    sq = {m: np.einsum("ij,ij->i", x, x) for m, x in keys.items()}
    predictions = {c: np.empty_like(actions, dtype=np.float64) for c in k_choices}
    N = len(ids)
    for start in range(0, N, block):
        rows = slice(start, min(N, start + block))
        d = np.zeros((rows.stop - start, N))
        for m, w in weights.items():
            g = sq[m][rows, None] + sq[m][None, :] - 2.0 * keys[m][rows] @ keys[m].T
            d += w * np.sqrt(np.maximum(g, 0.0))
        d[ids[rows, None] == ids[None, :]] = np.inf
        nearest = np.argpartition(d, k_max - 1, axis=1)[:, :k_max]
        for r in range(len(d)):
            cand = nearest[r]
            order = cand[np.lexsort((cand, d[r, cand]))]
            for c in k_choices:
                predictions[c][start + r] = predict(order[:c], d[r, order[:c]])
    low, high = action_range(actions)
    return {c: normalized_action_mse(predictions[c], actions, low, high) for c in k_choices}


def choose_k(validation_mse: dict) -> int:
    """The k of the lowest validation MSE (the smaller k on a tie)."""
    return min(validation_mse, key=lambda c: (validation_mse[c], c))
