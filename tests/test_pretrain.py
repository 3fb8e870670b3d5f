"""DQfD's pre-training: the demo-sampling members learn from the demonstrations alone first."""

import os

import chex
import jax
import numpy as np
import pytest

from jaxlc import replay
from jaxlc.agent import d3qn
from jaxlc.config import load_config
from jaxlc.demos.generate import generate_demos
from jaxlc.errors import NonFiniteError
from jaxlc.harness.sweep import build_sweep, member_hyper
from jaxlc.harness.sweep_loop import _pretrain

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")
UPDATES = 6


@pytest.fixture(scope="module")
def demo_set():
    cfg = load_config(SMOKE)
    return generate_demos(cfg.make_env(), cfg.env_params(), jax.random.PRNGKey(1), 2)


def smoke(*extra: str):
    return load_config(SMOKE, ['run.methods=["d3qn_demo", "d3qn"]', "run.seeds=1", "hyper.margin_weight=1", *extra])


def test_only_demo_members_pretrain_and_only_on_demos(demo_set):
    sweep = build_sweep(smoke(f"train.pretrain_updates={UPDATES}"), demo_set)
    assert [sweep.members[i][0] for i in sweep.pretrained_members] == ["d3qn_demo"]
    before = sweep.init()
    kept = jax.tree.map(np.asarray, before)  # the input is donated
    after, losses = sweep.pretrain(before, UPDATES)
    chex.assert_shape(losses, (1, UPDATES))
    assert np.isfinite(np.asarray(losses)).all()
    demo, vanilla = 0, 1
    assert int(after.agent.step[demo]) == UPDATES and int(after.agent.step[vanilla]) == 0
    moved = jax.tree.leaves(
        jax.tree.map(lambda a, b: bool(np.any(a[demo] != b[demo])), kept.agent.params, after.agent.params)
    )
    assert all(moved)
    # The vanilla member, its environments and every buffer are untouched: no env step was taken.
    chex.assert_trees_all_equal(
        jax.tree.map(lambda x: x[vanilla], kept.agent), jax.tree.map(lambda x: x[vanilla], after.agent)
    )
    chex.assert_trees_all_equal(kept.buffer, after.buffer)
    chex.assert_trees_all_equal(kept.env_state, after.env_state)
    assert (np.asarray(after.env_steps) == 0).all()


def test_an_empty_buffer_gives_demo_only_batches(demo_set):
    sweep = build_sweep(smoke(), demo_set)
    state = jax.tree.map(lambda x: x[0], sweep.init())
    batch = replay.sample(
        jax.random.PRNGKey(0), state.buffer, sweep.demos, 16, "ratio", 0.25, 0.9, 1, demo_limit=demo_set.num_transitions
    )
    assert bool(np.all(np.asarray(batch.is_demo)))


def test_the_step_size_decays_over_pretraining_and_data_collection_together(demo_set):
    cfg = smoke("train.pretrain_updates=40", "hyper.lr_final_fraction=0.5")
    demo = member_hyper(cfg, "d3qn_demo", demo_set).d3qn.lr_decay_steps
    vanilla = member_hyper(cfg, "d3qn", demo_set).d3qn.lr_decay_steps
    assert float(demo) == cfg.num_updates + 40 and float(vanilla) == cfg.num_updates


def test_no_pretraining_with_zero_updates_and_bad_counts_are_refused(demo_set):
    sweep = build_sweep(smoke("train.pretrain_updates=0"), demo_set)
    assert sweep.pretrained_members == ()
    with pytest.raises(ValueError, match="no member pre-trains"):
        sweep.pretrain(sweep.init(), 1)
    with pytest.raises(ValueError, match="train.pretrain_updates"):
        smoke("train.pretrain_updates=-1")


def test_pretraining_pulls_the_greedy_policy_toward_the_demonstrations(demo_set):
    cfg = smoke("train.pretrain_updates=200", "hyper.learning_rate=3e-3", "hyper.lr_final_fraction=1")
    sweep = build_sweep(cfg, demo_set)
    before = sweep.init()
    obs, actions = demo_set.observations(), demo_set.actions
    margin = lambda params: float(
        np.mean(d3qn.large_margin(d3qn.q_values(params, obs, sweep.program.agent), actions, cfg.hyper.margin))
    )
    start = margin(jax.tree.map(lambda x: x[0], before.agent.params))
    after, _ = sweep.pretrain(before, 200)
    end = margin(jax.tree.map(lambda x: x[0], after.agent.params))
    assert end < 0.5 * start


def test_a_non_finite_pretraining_loss_names_the_member_and_the_update(demo_set):
    # Adam steps of size 1e30 overflow the network at once.
    sweep = build_sweep(smoke("train.pretrain_updates=8", "hyper.learning_rate=1e30"), demo_set)
    with pytest.raises(NonFiniteError, match=r"d3qn_demo seed 0 at pre-training update \d+ of 8"):
        _pretrain(sweep, sweep.init())
