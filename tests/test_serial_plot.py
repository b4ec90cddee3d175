"""The action-serial-number statistics and plot (eval/serial_plot.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mimictouch_drake.eval.serial_plot import SerialStatistics, TrendCorrelation, WriteSerialPlot


def test_statistics_count_only_the_rollouts_that_reached_each_step():
    steps, mean, std, count = SerialStatistics([[0, 2, 4], [2, 4], []])
    np.testing.assert_array_equal(steps, [0, 1, 2])
    np.testing.assert_array_equal(count, [2, 2, 1])
    np.testing.assert_allclose(mean, [1.0, 3.0, 4.0])
    np.testing.assert_allclose(std, [1.0, 1.0, 0.0])


def test_statistics_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="no serial numbers"):
        SerialStatistics([[], []])


def test_trend_is_the_rank_correlation_with_the_step():
    assert TrendCorrelation([0, 1, 1, 3, 7]) > 0.95
    assert TrendCorrelation([9, 5, 4, 1]) == pytest.approx(-1.0)
    # A policy stuck on one action, or a single step, has no trend.
    assert math.isnan(TrendCorrelation([4, 4, 4]))
    assert math.isnan(TrendCorrelation([4]))
    # Jumping back and forth between the demos' start and end ranks low.
    assert abs(TrendCorrelation([0, 60, 1, 59, 2, 58, 3, 57])) < 0.3


def test_plot_is_a_png_written_atomically(tmp_path):
    path = WriteSerialPlot([[0, 1, 3, 4], [0, 2, 2, 5, 6]], tmp_path / "serials.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["serials.png"]
