"""Statistics of the held-out evaluation: the seed-aware stratified bootstrap and its summaries."""

import itertools
import os
import time

import jax
import numpy as np
import pytest

from jaxlc.cli import main as jaxlc
from jaxlc.cli.common import SPLIT_NAMES
from jaxlc.config import ConfigError, apply_overrides, load_config
from jaxlc.evaluation.heldout import SPLITS, eval_key, summarize
from jaxlc.evaluation.rollout import EpisodeOutcomes
from jaxlc.evaluation.stats import (
    EPISODE_CI,
    SEED_CI,
    bootstrap_rates,
    ci_seeds_method,
    fisher_one_sided,
    seed_interval,
)
from jaxlc.harness.sweep import member_key

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")


def test_seeds_all_zero_or_all_one_span_the_seed_spread():
    # Two seeds that never / always succeed: the pooled rate 0.5 with a Wilson interval of a
    # few points, but the seeds disagree completely, and the interval says so.
    flags = np.array([[0] * 100, [1] * 100])
    assert seed_interval(flags) == (0.0, 1.0)  # draws 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    lo, hi = seed_interval(np.array([[0] * 100, [1] * 100, [1] * 100]))  # P(all three drawn seeds = 0) = 1/27
    assert (lo, hi) == (0.0, 1.0)


@pytest.mark.parametrize("value", [0, 1])
def test_all_equal_outcomes_give_a_zero_width_interval(value):
    assert seed_interval(np.full((3, 50), value)) == (float(value), float(value))


def _exact_distribution(flags):
    """Brute force: every draw of seeds, then of episode indices within them, equally likely."""
    num_seeds, episodes = flags.shape
    masses = {}
    for seeds in itertools.product(range(num_seeds), repeat=num_seeds):
        for picks in itertools.product(range(episodes), repeat=num_seeds * episodes):
            rate = sum(flags[s, p] for s, p in zip(np.repeat(seeds, episodes), picks)) / (num_seeds * episodes)
            masses[rate] = masses.get(rate, 0) + 1
    total = sum(masses.values())
    return {k: v / total for k, v in masses.items()}


def test_bootstrap_matches_brute_force_resampling_of_episode_indices():
    flags = np.array([[1, 0, 0], [1, 1, 0]])  # 2 seeds x 3 episodes: 9 x 3**6 equally likely draws
    exact = _exact_distribution(flags)
    draws = bootstrap_rates(flags, resamples=200_000)
    values, counts = np.unique(np.round(draws, 9), return_counts=True)
    assert set(values) <= {round(k, 9) for k in exact}
    for v, c in zip(values, counts):
        assert abs(c / draws.size - exact[min(exact, key=lambda k: abs(k - v))]) < 0.005, v
    # the percentile interval of the exact distribution
    support = np.array(sorted(exact))
    cdf = np.cumsum([exact[k] for k in support])
    lo, hi = support[np.searchsorted(cdf, 0.025)], support[np.searchsorted(cdf, 0.975)]
    assert seed_interval(flags, resamples=200_000) == pytest.approx((lo, hi), abs=1e-9)


def test_one_seed_is_the_episode_bootstrap_and_is_deterministic():
    rng = np.random.default_rng(1)
    flags = rng.random((1, 400)) < 0.3
    assert seed_interval(flags) == seed_interval(flags)  # fixed RNG seed
    lo, hi = seed_interval(flags)
    p = flags.mean()
    half = 1.96 * np.sqrt(p * (1 - p) / 400)  # the normal approximation of the episode bootstrap
    assert lo == pytest.approx(p - half, abs=0.01) and hi == pytest.approx(p + half, abs=0.01)
    assert ci_seeds_method(1) == EPISODE_CI and ci_seeds_method(3) == SEED_CI


def test_bootstrap_is_fast_for_three_seeds_of_a_thousand_episodes():
    flags = np.random.default_rng(0).random((3, 1000)) < 0.9
    t0 = time.perf_counter()
    seed_interval(flags)
    assert time.perf_counter() - t0 < 0.5


def test_bootstrap_rejects_a_shape_without_seeds():
    with pytest.raises(ValueError, match="seeds, episodes"):
        bootstrap_rates(np.zeros(5))


def _outcomes(success, collision):
    success, collision = np.asarray(success, bool), np.asarray(collision, bool)
    zeros = np.zeros(success.shape)
    return EpisodeOutcomes(
        success=success,
        collision=collision,
        failure=~(success | collision),
        truncated=zeros > 0,
        episode_return=zeros,
        length=zeros.astype(int) + 5,
        lateral_position=zeros,
        traffic_speed=zeros + 20.0,
        traffic_collision=zeros > 0,
        ego_speed=zeros + 8.0,
        ego_slow=zeros.astype(int) + 1,
        ego_speed_hist=np.zeros(success.shape + (128,), int),
    )


def test_summarize_reports_seed_intervals_and_ranges():
    success = [[1, 1, 1, 1], [0, 0, 1, 1]]
    collision = [[0, 0, 0, 0], [1, 1, 0, 0]]
    r = summarize(_outcomes(success, collision), [3, 4])
    assert r["success_rate"] == 0.75 and r["success_rate_seed_range"] == [0.5, 1.0]
    assert r["collision_rate_seed_range"] == [0.0, 0.5]
    lo, hi = r["success_ci_seeds"]
    assert lo <= 0.5 and hi == 1.0  # seed 4 drawn twice gives 0.5 or less; seed 3 twice gives 1
    assert r["per_seed"]["4"]["collision_rate"] == 0.5
    assert "success_ci_seeds" not in summarize(_outcomes(success, collision), [3, 4], seed_ci=False)


def _reset_keys(key, n):
    """The per-environment reset keys of ``episode_outcomes`` and of the demo generator's chunks."""
    k_reset, k_run = jax.random.split(key)
    return [*jax.random.split(k_reset, n), k_run]


def test_scenario_streams_training_and_demo_keys_never_coincide():
    """The three splits' episode keys, the smoke run's training members' environment keys and
    its demo generator's episode keys (and the keys they come from) are all distinct."""
    cfg = load_config(SMOKE)
    assert set(SPLITS) == set(SPLIT_NAMES) and len(set(SPLITS.values())) == 3
    streams = {}
    for split, scenario_seed in SPLITS.items():
        for s in cfg.seeds:
            key = eval_key(scenario_seed, s)
            streams[f"{split}/{s}"] = [
                key,
                jax.random.fold_in(key, 10**6),
                *_reset_keys(key, cfg.eval_episodes_per_seed),
            ]
    for s in cfg.seeds:  # member_key(s) -> networks, environments, running key; BC's key
        k_net, k_env, k_run = jax.random.split(member_key(s), 3)
        streams[f"train/{s}"] = [
            member_key(s),
            k_net,
            k_run,
            *jax.random.split(k_env, cfg.train.num_envs),
            jax.random.fold_in(jax.random.PRNGKey(s), 1),
        ]
    chunk = min(256, cfg.demos.episodes)
    chunks = jax.random.split(jax.random.PRNGKey(cfg.demos.seed), -(-cfg.demos.episodes // chunk))
    streams["demos"] = [k for c in chunks for k in (c, *_reset_keys(c, chunk))]
    seen = {}
    for name, keys in streams.items():
        for k in keys:
            k = tuple(np.asarray(k).tolist())
            assert k not in seen, f"{name} reuses a key of {seen.get(k)}"
            seen[k] = name
    assert len(seen) == sum(len(v) for v in streams.values())


def test_the_split_names_the_scenario_seed():
    cfg = load_config(SMOKE)
    assert cfg.eval.split == "test" and cfg.eval.scenario_seed == SPLITS["test"]
    tuning = apply_overrides(cfg, ['eval.split="tuning"'])
    assert tuning.eval.scenario_seed == 9_000_000
    custom = apply_overrides(cfg, ['eval.split="custom"', "eval.seed=123"])
    assert custom.eval.scenario_seed == 123
    with pytest.raises(ConfigError, match="eval.seed"):
        apply_overrides(cfg, ["eval.seed=123"])  # ignored by a fixed split: refused
    with pytest.raises(ConfigError, match="eval.split"):
        apply_overrides(cfg, ['eval.split="holdout"'])
    for bad in ('["mean", "mean"]', '["vote"]'):
        with pytest.raises(ConfigError, match="eval.ensembles"):
            apply_overrides(cfg, [f"eval.ensembles={bad}"])


@pytest.mark.parametrize(
    ("a", "b", "p"),
    [
        ((9, 2004), (0, 4008), 5.019931011890214e-05),  # scipy.stats.fisher_exact(..., alternative="greater")
        ((9, 2004), (2, 2004), 0.03253397664135898),
        ((12, 4008), (0, 4008), 0.00024213587280305583),
        ((0, 10), (5, 10), 1.0),
    ],
)
def test_fisher_one_sided_matches_scipy(a, b, p):
    assert fisher_one_sided(*a, *b) == pytest.approx(p, rel=1e-9)


def test_fisher_command_prints_the_p_value(capsys):
    assert jaxlc(["analyse", "fisher", "12/2004", "4/2004"]) == 0
    assert "one-sided Fisher p = 0.038" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:  # a usage error
        jaxlc(["analyse", "fisher", "5/4", "1/10"])
    assert stop.value.code == 2 and "EVENTS <= EPISODES" in capsys.readouterr().err
