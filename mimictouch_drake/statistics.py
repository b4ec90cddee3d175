"""The statistics of success counts: Wilson score intervals and Fisher's exact test."""

from __future__ import annotations

import math

Z_95 = 1.959963984540054  # the standard normal's 97.5% quantile


def WilsonInterval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% for the default z)."""
    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"WilsonInterval: need 0 <= successes <= n and n > 0, got {successes}/{n}")
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # At k = 0 (k = n) the bound is exactly 0 (1); the formula gives it only up to rounding.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def FisherExactP(successes_a: int, n_a: int, successes_b: int, n_b: int, *,
                 alternative: str = "greater") -> float:
    """Fisher's exact test of a's success rate against b's: the p-value that a's rate is greater
    than b's (`alternative` "greater"), smaller ("less") or different ("two-sided")."""
    from scipy.stats import fisher_exact

    for name, k, n in (("a", successes_a, n_a), ("b", successes_b, n_b)):
        if n <= 0 or not 0 <= k <= n:
            raise ValueError(f"FisherExactP: need 0 <= successes <= n and n > 0 for {name}, "
                             f"got {k}/{n}")
    if alternative not in ("greater", "less", "two-sided"):
        raise ValueError(f"FisherExactP: alternative must be greater, less or two-sided, got "
                         f"'{alternative}'")
    table = [[successes_a, n_a - successes_a], [successes_b, n_b - successes_b]]
    return float(fisher_exact(table, alternative=alternative).pvalue)
