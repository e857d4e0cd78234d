"""The Wilson score interval of a binomial proportion: the one interval of every rate ttjax reports (sweep
summaries, the published figures beside them, the terminal table)."""

from __future__ import annotations

import math

__all__ = ["wilson"]


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (``scipy.stats.binomtest``'s); (NaN, NaN) for
    n = 0, where there is no proportion. The interval always holds k/n."""
    from scipy.stats import binomtest

    if n == 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    p = k / n
    return (min(p, max(0.0, float(ci.low))), max(p, min(1.0, float(ci.high))))
