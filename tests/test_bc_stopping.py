"""Behaviour cloning's held-out early stopping (jaxlc.harness.bc_fit.train_bc_seeds)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc.agent import bc
from jaxlc.config import load_config
from jaxlc.demos.generate import generate_demos
from jaxlc.errors import RunError
from jaxlc.harness.bc_fit import held_out_episodes, train_bc_seeds
from jaxlc.harness.trained import bc_agent


@pytest.fixture(scope="module")
def demos():
    cfg = load_config("smoke")
    return generate_demos(cfg.make_env(), cfg.env_params(), jax.random.key(3), 4)


def _cfg(*overrides):
    return load_config("smoke", ["bc.holdout=0.1", "bc.check_every=5", "bc.patience=2", "bc.max_steps=200", *overrides])


@pytest.mark.parametrize(("episodes", "fraction", "held"), [(500, 0.1, 50), (10, 0.1, 1), (3, 0.1, 1), (20, 0.5, 10)])
def test_the_held_out_episodes_are_the_fraction_spread_over_the_set(episodes, fraction, held):
    mask = held_out_episodes(episodes, fraction)
    assert mask.sum() == held
    assert mask[-1] and not mask[0]  # spread: the last one held out, the first trained on
    assert not held_out_episodes(episodes, 0.0).any()


def test_a_flat_held_out_loss_stops_after_patience_checks_with_the_first_network(demos):
    """With a zero step size nothing improves after the first check: training stops after
    1 + patience checks, and the kept network is the first check's (the initial one)."""
    params, info = train_bc_seeds(_cfg("bc.learning_rate=1e-30"), demos)
    assert info["steps"] == 5 * (1 + 2) and info["stopped_early"]
    assert info["held_out_transitions"] == int(np.sum(held_out_episodes(4, 0.1)[demos.episode_ids]))
    # The initial networks: one step of the same zero step size, nothing held out.
    init, _ = train_bc_seeds(_cfg("bc.learning_rate=1e-30", "bc.holdout=0", "bc.max_steps=1"), demos)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6), params, init)


def test_the_kept_network_is_the_one_of_the_lowest_held_out_loss(demos):
    cfg = _cfg("bc.learning_rate=3e-3")
    params, info = train_bc_seeds(cfg, demos)
    hold = held_out_episodes(demos.num_episodes, cfg.bc.holdout)[demos.episode_ids]
    obs, acts = jnp.asarray(demos.observations()[hold]), jnp.asarray(demos.actions[hold], jnp.int32)
    loss, acc = jax.vmap(lambda p: bc.held_out_loss(p, obs, acts, bc_agent(cfg), batch=7))(params)
    np.testing.assert_allclose(np.asarray(loss), info["held_out_loss"], rtol=1e-4)
    np.testing.assert_allclose(np.asarray(acc), info["held_out_accuracy"], rtol=1e-6)
    assert len(info["train_accuracy"]) == len(cfg.seeds)


def test_without_held_out_episodes_bc_runs_max_steps(demos):
    _, info = train_bc_seeds(_cfg("bc.holdout=0", "bc.max_steps=10"), demos)
    assert (info["steps"], info["stopped_early"], info["held_out_loss"]) == (10, False, None)


def test_one_episode_cannot_be_split_and_the_error_says_what_to_set(demos):
    one = demos.select_episodes(np.arange(demos.num_episodes) == 0)
    with pytest.raises(RunError, match="bc.holdout=0"):
        train_bc_seeds(_cfg(), one)
