"""Wilson intervals and Fisher's exact test against textbook and hand-computed values."""

from __future__ import annotations

import pytest

from mimictouch_drake.statistics import FisherExactP, WilsonInterval


def test_wilson_interval_matches_the_textbook_values():
    assert WilsonInterval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert WilsonInterval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert WilsonInterval(0, 6)[0] == 0.0 and WilsonInterval(6, 6)[1] == 1.0  # exactly
    low, high = WilsonInterval(25, 25)
    assert high == pytest.approx(1.0) and low == pytest.approx(0.8668, abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        WilsonInterval(3, 2)


def test_fisher_exact_p_is_the_hypergeometric_tail():
    # 9/10 against 2/10: 11 successes among 20, P(X >= 9) for the first row of 10
    # = (C(11,9) C(9,1) + C(11,10) C(9,0)) / C(20,10) = (495 + 11) / 184756.
    assert FisherExactP(9, 10, 2, 10) == pytest.approx(506 / 184756, rel=1e-9)
    # the other way round: P(X >= 2), where X = 1 (one way: C(11,1) C(9,9) = 11) is the only
    # smaller value, since the first row of 10 can hold at most 9 failures
    assert FisherExactP(2, 10, 9, 10) == pytest.approx(1 - 11 / 184756, rel=1e-9)
    assert FisherExactP(5, 10, 5, 10, alternative="two-sided") == pytest.approx(1.0)
    # the paper's 24/25 against 10/25 is far below 0.01
    assert FisherExactP(24, 25, 10, 25) < 1e-4


def test_fisher_exact_p_refuses_impossible_counts_and_alternatives():
    with pytest.raises(ValueError, match="for b, got 11/10"):
        FisherExactP(3, 10, 11, 10)
    with pytest.raises(ValueError, match="alternative"):
        FisherExactP(3, 10, 1, 10, alternative="bigger")
