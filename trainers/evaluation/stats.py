"""Confidence intervals and tests of the evaluation report, on `scipy.stats`.

- `wilson_interval`: Wilson score interval of a binomial proportion (stays inside [0, 1] and
  behaves at 0 % and 100 %), for the rates (collision, success).
- `mean_interval`: mean and its Student-t interval over episodes, optionally clipped to bounds a
  quantity cannot leave (DS, RC and shares live in [0, 1]); none for fewer than two values.
- `sign_test`: exact two-sided sign test on paired differences, ties dropped (binomial test, p = 1/2).
- `percentile`: linear-interpolated percentile (latencies).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from scipy import stats

__all__ = ["CONFIDENCE", "wilson_interval", "mean_interval", "sign_test", "percentile"]

CONFIDENCE = 0.95


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Wilson score interval for a binomial proportion; None for n = 0."""
    if n <= 0:
        return None
    ci = stats.binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (max(0.0, float(ci.low)), min(1.0, float(ci.high)))


def mean_interval(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    bounds: tuple[float, float] | None = None,
) -> tuple[float, tuple[float, float] | None]:
    """Mean and its Student-t interval (None when fewer than two values), clipped to `bounds`."""
    n = len(values)
    if n == 0:
        return math.nan, None
    mean = sum(values) / n
    if n < 2:
        return mean, None
    var = sum((x - mean) ** 2 for x in values) / (n - 1)
    # t.ppf * standard error rather than stats.t.interval: the latter is NaN for a zero spread.
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * math.sqrt(var / n)
    lo, hi = mean - half, mean + half
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return mean, (lo, hi)


def sign_test(differences: Sequence[float]) -> dict[str, Any]:
    """Exact two-sided sign test on paired differences; zero differences (ties) are dropped."""
    wins = sum(1 for d in differences if d > 0)
    losses = sum(1 for d in differences if d < 0)
    n = wins + losses
    p_value = float(stats.binomtest(wins, n, 0.5).pvalue) if n else 1.0
    return {"wins": wins, "losses": losses, "ties": len(differences) - n, "p_value": p_value}


def percentile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated percentile, q in [0, 100]."""
    if not values:
        return math.nan
    ordered = sorted(values)
    pos = (len(ordered) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)
