"""95 % intervals of rates, means and their differences, and the verdict they allow.

A rate k of n (trials, predictions, attempts) gets the Wilson score interval (scipy's
`binomtest(k, n).proportion_ci(method="wilson")`); a difference of two independent rates gets
Newcombe's hybrid score interval (Newcombe 1998, method 10), built from the two Wilson intervals:

    d = p1 - p2,  lo = d - sqrt((p1 - l1)^2 + (u2 - p2)^2),  hi = d + sqrt((u1 - p1)^2 + (p2 - l2)^2)

(written here: scipy has no interval for a difference of proportions). A mean of n values with
sample standard deviation s gets the Student t interval mean +- t(0.975, n-1) s / sqrt(n), and a
difference of two such means Welch's interval.

No t interval rests on fewer than `MIN_T_N` (5) values: below that the sample standard deviation
is too unstable for t(0.975, n-1) to mean anything (at n = 2 the half-width is 12.7 s / sqrt(2)), so
`mean_interval` and `mean_difference` return nan there and the book prints "n too small".

An interval never leaves its quantity's range. A mean of positive values (an FW-MAE in pixels, an
FW-MRE, a relative error) gets `positive_mean_interval`: the t interval of log(mean) by the delta
method, SE(log m) = s / (m sqrt(n)), mapped back with exp, so it is above zero and skewed the way
such errors are; a mean of rates over seeds gets `rate_mean_interval`, the same on the logit scale,
inside [0, 100]. A rate of counts keeps its Wilson interval, which is inside [0, 100] by construction.

`verdict(lo, hi)`: a claim "A beats B" stated as "difference > 0" is `supported` when the whole
interval of the difference is above zero, `contradicted` when it is below, and `inconclusive`
when it holds zero: then the two differ by less than the sampling noise. All rates in percent.
"""
from __future__ import annotations

import math

SUPPORTED, CONTRADICTED, INCONCLUSIVE = "supported", "contradicted", "inconclusive"
CONFIDENCE = 0.95
MIN_T_N = 5   # the fewest values a t interval rests on


def wilson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson interval of the rate k / n, in percent; (nan, nan) for n = 0."""
    from scipy.stats import binomtest

    k, n = int(k), int(n)
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"a rate needs 0 <= k <= n, got k={k}, n={n}")
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return 100.0 * ci.low, 100.0 * ci.high


def rate(k: int, n: int, confidence: float = CONFIDENCE) -> dict:
    """{"k", "n", "value", "lo", "hi"}: the rate k / n in percent with its Wilson interval."""
    lo, hi = wilson(k, n, confidence)
    return {"k": int(k), "n": int(n), "value": 100.0 * k / n if n else math.nan, "lo": lo, "hi": hi}


def rate_difference(k1: int, n1: int, k2: int, n2: int, confidence: float = CONFIDENCE) -> dict:
    """{"value", "lo", "hi"}: p1 - p2 in percentage points with Newcombe's hybrid score interval."""
    if n1 <= 0 or n2 <= 0:
        return {"value": math.nan, "lo": math.nan, "hi": math.nan}
    p1, p2 = 100.0 * k1 / n1, 100.0 * k2 / n2
    l1, u1 = wilson(k1, n1, confidence)
    l2, u2 = wilson(k2, n2, confidence)
    d = p1 - p2
    return {"value": d, "lo": d - math.hypot(p1 - l1, u2 - p2), "hi": d + math.hypot(u1 - p1, p2 - l2)}


def mean_interval(mean: float, std: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Student t interval of a mean of n values with sample std `std`; (nan, nan) for n < MIN_T_N."""
    from scipy.stats import t

    if n is None or n < MIN_T_N or mean is None or std is None or not math.isfinite(std):
        return math.nan, math.nan
    h = t.ppf(0.5 + confidence / 2, n - 1) * std / math.sqrt(n)
    return mean - h, mean + h


def too_few(n) -> bool:
    """True where a t interval over n values is not given (n < MIN_T_N); the book says "n too small"."""
    return n is not None and 0 < int(n) < MIN_T_N


def positive_mean_interval(mean: float, std: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The 95 % interval of a mean of n positive values (an error in px, a relative error), on the log
    scale: exp(log(mean) +- t(0.975, n-1) std / (mean sqrt(n))) (delta method), so both bounds are
    > 0 and the interval is skewed upward. [0, 0] for a mean of 0 with std 0 (every value 0);
    (nan, nan) for n < MIN_T_N, a missing std or a negative mean."""
    from scipy.stats import t

    if n is None or n < MIN_T_N or mean is None or std is None or not math.isfinite(std) or mean < 0:
        return math.nan, math.nan
    if std == 0:
        return float(mean), float(mean)
    if mean == 0:
        return math.nan, math.nan
    f = math.exp(t.ppf(0.5 + confidence / 2, n - 1) * std / (mean * math.sqrt(n)))
    return mean / f, mean * f


def rate_mean_interval(mean: float, std: float, n: int, confidence: float = CONFIDENCE,
                       scale: float = 100.0) -> tuple[float, float]:
    """The 95 % interval of a mean of n rates in [0, `scale`] (a GP over seeds), on the logit scale
    (delta method: SE(logit m) = std / (m (1 - m) sqrt(n)) with m = mean / scale), so it stays inside
    (0, scale); [m, m] for std 0; (nan, nan) for n < MIN_T_N, a missing std or a mean at 0 or
    `scale` with a spread (impossible for values inside the range)."""
    from scipy.stats import t

    if n is None or n < MIN_T_N or mean is None or std is None or not math.isfinite(std):
        return math.nan, math.nan
    if std == 0:
        return float(mean), float(mean)
    m = mean / scale
    if not 0 < m < 1:
        return math.nan, math.nan
    h = t.ppf(0.5 + confidence / 2, n - 1) * (std / scale) / (m * (1 - m) * math.sqrt(n))
    c = math.log(m / (1 - m))
    expit = lambda x: 1.0 / (1.0 + math.exp(-x))
    return scale * expit(c - h), scale * expit(c + h)


def mean_difference(m1, s1, n1, m2, s2, n2, confidence: float = CONFIDENCE) -> dict:
    """{"value", "lo", "hi"}: m1 - m2 with Welch's interval (unequal variances); lo, hi nan where
    either mean rests on fewer than MIN_T_N values."""
    from scipy.stats import t

    if (None in (m1, s1, n1, m2, s2, n2) or n1 < MIN_T_N or n2 < MIN_T_N
            or not (math.isfinite(s1) and math.isfinite(s2))):
        return {"value": math.nan if None in (m1, m2) else m1 - m2, "lo": math.nan, "hi": math.nan}
    a, b = s1 * s1 / n1, s2 * s2 / n2
    se = math.sqrt(a + b)
    if se == 0:
        return {"value": m1 - m2, "lo": m1 - m2, "hi": m1 - m2}
    dof = (a + b) ** 2 / (a * a / (n1 - 1) + b * b / (n2 - 1))
    h = t.ppf(0.5 + confidence / 2, dof) * se
    return {"value": m1 - m2, "lo": m1 - m2 - h, "hi": m1 - m2 + h}


def positive_mean_ratio(m1, s1, n1, m2, s2, n2, confidence: float = CONFIDENCE) -> dict:
    """{"value", "lo", "hi", "ratio": True}: m1 / m2 of two means of positive values (errors), with
    the interval of log(m1 / m2) by the delta method, SE^2 = (s1/m1)^2/n1 + (s2/m2)^2/n2, and
    Welch's degrees of freedom, mapped back with exp: both bounds > 0, so neither mean is implied
    below zero (a Welch interval of m1 - m2 can be). "m1 below m2" is then "the ratio's interval
    below 1". lo, hi nan where either rests on fewer than MIN_T_N values or a mean is not > 0."""
    from scipy.stats import t

    out = {"value": math.nan, "lo": math.nan, "hi": math.nan, "ratio": True}
    if None in (m1, m2) or m2 == 0:
        return out
    out["value"] = m1 / m2
    if (None in (s1, n1, s2, n2) or n1 < MIN_T_N or n2 < MIN_T_N or m1 <= 0 or m2 <= 0
            or not (math.isfinite(s1) and math.isfinite(s2))):
        return out
    a, b = (s1 / m1) ** 2 / n1, (s2 / m2) ** 2 / n2
    if a + b == 0:
        return {**out, "lo": m1 / m2, "hi": m1 / m2}
    dof = (a + b) ** 2 / (a * a / (n1 - 1) + b * b / (n2 - 1))
    f = math.exp(t.ppf(0.5 + confidence / 2, dof) * math.sqrt(a + b))
    return {**out, "lo": m1 / m2 / f, "hi": m1 / m2 * f}


def verdict(lo: float, hi: float) -> str:
    """SUPPORTED when the interval [lo, hi] of "A minus B" (oriented so that the claim says > 0)
    lies above 0, CONTRADICTED below 0, INCONCLUSIVE when it holds 0 or is undefined."""
    if lo is None or hi is None or math.isnan(lo) or math.isnan(hi):
        return INCONCLUSIVE
    if lo > 0:
        return SUPPORTED
    if hi < 0:
        return CONTRADICTED
    return INCONCLUSIVE


def combine(verdicts) -> str:
    """A claim made of several comparisons ("for every detector"): contradicted if one is,
    supported if all are, inconclusive otherwise."""
    v = list(verdicts)
    if CONTRADICTED in v:
        return CONTRADICTED
    return SUPPORTED if v and all(x == SUPPORTED for x in v) else INCONCLUSIVE
