"""Small statistics for reporting rates: Wilson score intervals, and the seed-aware
stratified bootstrap (Agarwal et al. 2021's advice: with few seeds the spread between
seeds, not the episode count, limits what a rate says)."""

from __future__ import annotations

import math

import numpy as np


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


SEED_CI = "stratified bootstrap over seeds, then episodes within each seed; 95 % percentile"
EPISODE_CI = "one seed: bootstrap over its episodes; 95 % percentile"


def ci_seeds_method(num_seeds: int) -> str:
    """eval.json's ``ci_seeds``: how the ``*_ci_seeds`` intervals were computed."""
    return SEED_CI if num_seeds > 1 else EPISODE_CI


def bootstrap_rates(flags, resamples: int = 10_000, seed: int = 0) -> np.ndarray:
    """(S, E) 0/1 outcomes of S seeds -> (resamples,) pooled rates of a two-level bootstrap:
    draw S seeds with replacement, then E episodes with replacement within each drawn seed.
    For 0/1 outcomes the second level's count is exactly Binomial(E, that seed's rate), so it
    is drawn as one: the same distribution as resampling episode indices, in O(resamples x S)."""
    flags = np.asarray(flags, dtype=np.float64)
    if flags.ndim != 2 or flags.shape[0] < 1 or flags.shape[1] < 1:
        raise ValueError(f"bootstrap_rates: expected (seeds, episodes) outcomes, got shape {flags.shape}")
    num_seeds, episodes = flags.shape
    rates = flags.mean(axis=1)  # (S,)
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, num_seeds, size=(resamples, num_seeds))  # (B, S) seeds
    counts = rng.binomial(episodes, rates[drawn])  # (B, S) successes among E episodes of each
    return counts.sum(axis=1) / (num_seeds * episodes)


def seed_interval(flags, resamples: int = 10_000, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """95 % percentile interval of a rate from ``bootstrap_rates``; with one seed, the plain
    episode bootstrap. Deterministic (fixed RNG seed)."""
    lo, hi = np.quantile(bootstrap_rates(flags, resamples, seed), [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def fisher_one_sided(events_a: int, n_a: int, events_b: int, n_b: int) -> float:
    """One-sided Fisher exact test that A's event rate exceeds B's: the probability, given the
    events of both together, that A holds ``events_a`` or more of them (hypergeometric tail, exact
    in integers). Counts as independent samples; for two policies on the same scenarios that is
    conservative in the usual case (paired outcomes are positively correlated)."""
    if not (0 <= events_a <= n_a and 0 <= events_b <= n_b) or n_a + n_b == 0:
        raise ValueError(f"fisher_one_sided: expected 0 <= events <= episodes, got {events_a}/{n_a}, {events_b}/{n_b}")
    total, events = n_a + n_b, events_a + events_b
    tail = sum(math.comb(events, x) * math.comb(total - events, n_a - x) for x in range(events_a, min(events, n_a) + 1))
    return tail / math.comb(total, n_a)
