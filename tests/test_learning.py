"""Training learns (slow tier; brax's train_test.py is the model).

A small network trains d3qn_demo and vanilla d3qn on the paper's scenario
(tests/configs/learn.toml). The thresholds sit well inside what a correct program
reaches and well outside what it reaches with the TD target's reward dropped, the epsilon
schedule stuck at its start, or the demonstrations never sampled.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import TESTS_XLA_FLAGS

from jaxlc.harness.metrics import read_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEARN = os.path.join(ROOT, "tests", "configs", "learn.toml")


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """The run, as a user starts it: `python -m jaxlc train` with XLA's default optimisation
    (conftest.py turns it off for the rest of the tests, which compile far more than they run)."""
    run_dir = str(tmp_path_factory.mktemp("learn") / "run")
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if f not in TESTS_XLA_FLAGS)
    env = dict(os.environ, XLA_FLAGS=flags, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "jaxlc", "train", "--config", LEARN, "--out", run_dir]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    with open(os.path.join(run_dir, "eval.json")) as f:
        evaluation = json.load(f)
    return evaluation, read_csv(os.path.join(run_dir, "train_metrics.csv"))


def _mean(rows, key, method, seed, lo, hi):
    values = [r[key] for r in rows if r["method"] == method and r["seed"] == seed and lo < r["env_steps"] <= hi]
    assert len(values) >= 20, (method, seed, lo, hi)  # enough episodes for the mean to mean something
    return float(np.mean(values))


@pytest.mark.slow
def test_greedy_policies_succeed_far_more_often_than_the_baselines(learned):
    evaluation, _ = learned
    baselines = evaluation["baselines"]
    assert baselines["maintain"]["success_rate"] == 0.0 and baselines["random"]["success_rate"] < 0.35
    for method in ("d3qn_demo", "d3qn"):
        r = evaluation["methods"][method]
        assert r["success_rate"] >= 0.6, (method, r["success_rate"])
        assert all(s["success_rate"] >= 0.45 for s in r["per_seed"].values()), (method, r["per_seed"])
        assert r["collision_rate"] <= 0.15, (method, r["collision_rate"])


@pytest.mark.slow
def test_exploration_ends_and_training_episodes_succeed(learned):
    # Epsilon reaches 0.05 after 3,000 of 24,000 env steps: the last third of training acts
    # almost greedily, and succeeds far more often than the random policy's 24 %.
    _, rows = learned
    for method in ("d3qn_demo", "d3qn"):
        for seed in (0, 1):
            assert _mean(rows, "success", method, seed, 16_000, 24_000) >= 0.55, (method, seed)


@pytest.mark.slow
def test_demonstrations_help_early(learned):
    # Paired seeds (the same initial networks and scenarios): over the first quarter of training
    # (100+ episodes each), where they matter most, the demonstrations' safe, rewarding
    # transitions earn d3qn_demo a higher return per episode. Later the two may cross.
    _, rows = learned
    for seed in (0, 1):
        demo = _mean(rows, "return", "d3qn_demo", seed, 0, 6_000)
        vanilla = _mean(rows, "return", "d3qn", seed, 0, 6_000)
        assert demo >= vanilla + 0.2, (seed, demo, vanilla)
