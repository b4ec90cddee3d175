"""Sight: what a simulated operator sees of a point, with the errors of looking."""

from __future__ import annotations

import numpy as np


class Sight:
    """The true point plus Gaussian error (`noise`, m per axis); the operator looks again every
    `look_period` s, and look k's error is drawn from `np.random.default_rng([seed, k])`, so the
    same seed sees the same everywhere and no generator lives between calls."""

    def __init__(self, point: np.ndarray, *, noise: float, look_period: float, seed: int):
        if noise < 0 or not look_period > 0 or seed < 0:
            raise ValueError(f"Sight: noise must be >= 0, look_period > 0 and seed >= 0; got "
                             f"{noise}, {look_period}, {seed}")
        self._point = np.asarray(point, dtype=float)
        self._noise, self._look_period, self._seed = noise, look_period, int(seed)

    def At(self, time: float) -> np.ndarray:
        look = int(time / self._look_period + 1e-9)
        error = np.random.default_rng([self._seed, look]).normal(0.0, self._noise, 3)
        return self._point + error
