"""95 % intervals (`core.intervals`) against published worked examples and by hand."""
import math

import pytest

from adapgrasp_lite.core import intervals as ci


def test_wilson_interval_of_published_examples():
    # Newcombe (1998), Table I: 81/263 -> (0.2553, 0.3662); 15/148 -> (0.0624, 0.1605)
    assert ci.wilson(81, 263) == pytest.approx((25.53, 36.62), abs=0.01)
    assert ci.wilson(15, 148) == pytest.approx((6.24, 16.05), abs=0.01)
    assert ci.wilson(0, 10)[0] == 0.0 and ci.wilson(10, 10)[1] == pytest.approx(100.0)
    assert all(math.isnan(v) for v in ci.wilson(0, 0))
    with pytest.raises(ValueError, match="0 <= k <= n"):
        ci.wilson(11, 10)


def test_newcombe_difference_of_published_example():
    # Newcombe (1998), method 10, example (a): 56/70 - 48/80 = 0.2, interval (0.0524, 0.3339)
    d = ci.rate_difference(56, 70, 48, 80)
    assert d["value"] == pytest.approx(20.0)
    assert (d["lo"], d["hi"]) == pytest.approx((5.24, 33.39), abs=0.01)
    # antisymmetric
    e = ci.rate_difference(48, 80, 56, 70)
    assert (e["lo"], e["hi"]) == pytest.approx((-d["hi"], -d["lo"]))


def test_mean_intervals_by_hand():
    from scipy.stats import t

    lo, hi = ci.mean_interval(10.0, 2.0, 5)
    h = t.ppf(0.975, 4) * 2.0 / math.sqrt(5)
    assert (lo, hi) == pytest.approx((10.0 - h, 10.0 + h))
    assert all(math.isnan(v) for v in ci.mean_interval(1.0, None, 1))
    # Welch with equal variances and sizes: dof = 2 (n - 1)
    d = ci.mean_difference(5.0, 1.0, 10, 4.0, 1.0, 10)
    h = t.ppf(0.975, 18) * math.sqrt(0.2)
    assert (d["lo"], d["hi"]) == pytest.approx((1.0 - h, 1.0 + h))


def test_verdicts_need_the_interval_to_exclude_zero():
    assert ci.verdict(0.1, 5.0) == ci.SUPPORTED
    assert ci.verdict(-5.0, -0.1) == ci.CONTRADICTED
    assert ci.verdict(-1.0, 5.0) == ci.INCONCLUSIVE
    assert ci.verdict(float("nan"), 1.0) == ci.INCONCLUSIVE
    # two runs that differ by float noise moved a rate by 5 points of 100 trials: inside the noise
    d = ci.rate_difference(53, 100, 58, 100)
    assert ci.verdict(d["lo"], d["hi"]) == ci.INCONCLUSIVE
    assert ci.combine([ci.SUPPORTED, ci.SUPPORTED]) == ci.SUPPORTED
    assert ci.combine([ci.SUPPORTED, ci.INCONCLUSIVE]) == ci.INCONCLUSIVE
    assert ci.combine([ci.SUPPORTED, ci.CONTRADICTED]) == ci.CONTRADICTED
    assert ci.combine([]) == ci.INCONCLUSIVE
