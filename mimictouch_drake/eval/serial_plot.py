"""The paper's action-serial-number plot: which demonstration step the kNN policy imitates at each of
its own steps, as the mean and spread over successful rollouts (the paper compares human and
teleoperated demonstrations with it, beside its rollout figure).

A policy that follows its demonstrations in order climbs steadily (the paper's human-demo policy:
a linear trend with little variance); one that jumps between phases does not.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from mimictouch_drake.files import WriteAtomically


def SerialStatistics(sequences: Iterable[Sequence[float]]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean, std, count) over the rollouts' serial-number sequences, step by step: at step
    i only the sequences that are longer than i count. Raises ValueError when there is none."""
    sequences = [np.asarray(s, dtype=float) for s in sequences if len(s)]
    if not sequences:
        raise ValueError("SerialStatistics: no serial numbers (no kNN rollout to plot)")
    length = max(len(s) for s in sequences)
    table = np.full((len(sequences), length), np.nan)
    for row, s in zip(table, sequences):
        row[:len(s)] = s
    count = np.sum(~np.isnan(table), axis=0)
    return (np.arange(length), np.nanmean(table, axis=0), np.nanstd(table, axis=0), count)


def TrendCorrelation(serials: Sequence[float]) -> float:
    """Spearman's rank correlation of one rollout's serial numbers with its step index (1: always
    later in the demonstrations; nan for fewer than two steps or constant serials)."""
    from scipy.stats import spearmanr

    serials = np.asarray(serials, dtype=float)
    if len(serials) < 2 or np.all(serials == serials[0]):
        return float("nan")
    return float(spearmanr(np.arange(len(serials)), serials).statistic)


def WriteSerialPlot(sequences: Iterable[Sequence[float]], path: Path | str, *,
                    title: str = "kNN policy") -> Path:
    """A PNG of the mean and +-1 standard deviation of the serial numbers over `sequences` (one per
    successful rollout) against the rollout's step, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    steps, mean, std, count = SerialStatistics(sequences)
    figure = Figure(figsize=(6, 4), dpi=100)
    axes = figure.add_subplot()
    n = int(count[0])
    axes.plot(steps, mean, color="C0",
              label=f"mean over {n} successful rollout{'' if n == 1 else 's'}")
    axes.fill_between(steps, mean - std, mean + std, color="C0", alpha=0.25, label="+-1 std")
    axes.set_xlabel("rollout step (15 Hz)")
    axes.set_ylabel("action serial number in its demonstration")
    axes.set_title(f"Action serial numbers: {title}")
    axes.legend(loc="upper left")
    axes.grid(alpha=0.3)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight")
    path = Path(path)
    WriteAtomically(path, buffer.getvalue())
    return path
