"""Small statistics for reporting rates: Wilson score intervals."""

from __future__ import annotations

import math


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % (z = 1.96) Wilson score interval of a binomial proportion; (0, 1) for n = 0.

    Unlike the normal approximation it stays inside [0, 1] and is informative at 0 / n:
    0 collisions in 1000 episodes gives [0, 0.38 %]."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))
