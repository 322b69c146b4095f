"""Two-sample tests over seeds, in plain Python (the main job installs no scipy).

:func:`mann_whitney_p`: two-sided Mann-Whitney U, normal approximation with tie and continuity
corrections (adequate from about 8 values a side; exact tables would be sharper below that).
:func:`fisher_exact_p`: two-sided Fisher exact test on a 2 x 2 table (k1 of n1 against k2 of n2),
summing the hypergeometric probabilities no larger than the observed one's.
:func:`clopper_pearson`: the exact (Clopper-Pearson) interval for a binomial rate, each bound found
by bisection on the binomial tail (scipy's beta quantiles give the same, but the main job installs
no scipy).
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def mann_whitney_p(x: Sequence[float], y: Sequence[float]) -> float:
    """Two-sided p-value that ``x`` and ``y`` come from one distribution (1.0 when all values tie)."""
    pooled = sorted((v, i) for i, v in enumerate(list(x) + list(y)))
    ranks = [0.0] * len(pooled)
    ties = 0.0
    i = 0
    while i < len(pooled):
        j = i
        while j + 1 < len(pooled) and pooled[j + 1][0] == pooled[i][0]:
            j += 1
        for m in range(i, j + 1):
            ranks[pooled[m][1]] = (i + j) / 2 + 1
        ties += (j - i + 1) ** 3 - (j - i + 1)
        i = j + 1
    n1, n2 = len(x), len(y)
    if not n1 or not n2:
        raise ValueError("mann_whitney_p needs values on both sides")
    u = sum(ranks[:n1]) - n1 * (n1 + 1) / 2
    n = n1 + n2
    var = n1 * n2 / 12 * ((n + 1) - ties / (n * (n - 1)))
    if var <= 0:
        return 1.0
    z = (abs(u - n1 * n2 / 2) - 0.5) / math.sqrt(var)
    return min(1.0, math.erfc(max(z, 0.0) / math.sqrt(2)))


def fisher_exact_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value that successes ``k1`` of ``n1`` and ``k2`` of ``n2`` share one rate."""
    if not (0 <= k1 <= n1 and 0 <= k2 <= n2):
        raise ValueError(f"bad counts {k1}/{n1}, {k2}/{n2}")
    total, drawn = n1 + n2, k1 + k2

    def prob(a: int) -> float:
        return math.comb(n1, a) * math.comb(n2, drawn - a) / math.comb(total, drawn)

    observed = prob(k1)
    lo, hi = max(0, drawn - n2), min(n1, drawn)
    return min(1.0, sum(p for a in range(lo, hi + 1) if (p := prob(a)) <= observed * (1 + 1e-9)))


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact two-sided ``level`` interval for a rate seen ``k`` times in ``n``: the rates under
    which a count at least as far out as ``k`` (each side) has probability (1 - level) / 2."""
    if not (0 <= k <= n and n > 0 and 0 < level < 1):
        raise ValueError(f"bad counts or level: {k}/{n}, {level}")
    tail = (1 - level) / 2

    def at_least(j: int, p: float) -> float:  # P(X >= j) for X ~ Binomial(n, p): rises with p
        return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(j, n + 1))

    def crossing(j: int, target: float) -> float:  # the p where P(X >= j) reaches target
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if at_least(j, mid) < target else (lo, mid)
        return (lo + hi) / 2

    lower = 0.0 if k == 0 else crossing(k, tail)  # P(X >= k) = tail
    upper = 1.0 if k == n else crossing(k + 1, 1 - tail)  # P(X <= k) = 1 - P(X >= k + 1) = tail
    return lower, upper
