"""The paper's action MSE (appendix "MSE Loss"), in one place.

Translations (m) and rotations (rad) have different scales, so each of the six action components is
min-max normalized with the minimum and maximum vectors of the training set, `(a - low) / (high -
low)`, and the MSE over n action steps is

    MSE = 1/n * sum_i ||y_i - y_hat_i||^2

with y_i the normalized ground-truth action and y_hat_i the normalized predicted one (the squared
norm sums the six normalized components; n counts action steps, as the paper states). A component
that does not vary in the training set (high == low) is divided by 1 instead, so it still counts in
its own units rather than dividing by zero.
"""

from __future__ import annotations

import numpy as np

ACTION_SIZE = 6


def action_range(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The training set's per-component minimum and maximum action, (6,) each."""
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != ACTION_SIZE or len(a) == 0:
        raise ValueError(f"actions: expected shape (n >= 1, {ACTION_SIZE}), got {a.shape}")
    return a.min(axis=0), a.max(axis=0)


def normalized_action_mse(predicted: np.ndarray, truth: np.ndarray, low: np.ndarray,
                          high: np.ndarray) -> float:
    """The paper's MSE between (n, 6) predicted and ground-truth actions, normalized with the
    training set's range [low, high] (see the module docstring)."""
    p = np.asarray(predicted, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    if p.shape != t.shape or p.ndim != 2 or p.shape[1] != ACTION_SIZE or len(p) == 0:
        raise ValueError(f"predicted {p.shape} and truth {t.shape}: expected the same shape "
                         f"(n >= 1, {ACTION_SIZE})")
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    if low.shape != (ACTION_SIZE,) or high.shape != (ACTION_SIZE,) or np.any(high < low):
        raise ValueError(f"low {low} and high {high}: expected two 6-vectors with low <= high")
    span = np.where(high > low, high - low, 1.0)
    # (p - low) / span - (t - low) / span: the offset cancels.
    return float(np.mean(np.sum(((p - t) / span) ** 2, axis=1)))
