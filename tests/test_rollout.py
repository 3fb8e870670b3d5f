import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxlc import actions
from jaxlc.evaluation import rollout
from jaxlc.evaluation.heldout import driving
from jaxlc.evaluation.policies import POLICIES, always_right_policy, maintain_policy, random_policy
from jaxlc.evaluation.rollout import SPEED_BIN, SPEED_BINS, episode_outcomes


def test_episode_outcomes_count_each_episode_once(env, params):
    run = jax.jit(lambda key, policy: episode_outcomes(env, policy, key, params, 64), static_argnums=1)
    right = jax.tree.map(np.asarray, run(jax.random.key(0), always_right_policy))
    ends = right.success.astype(int) + right.collision + right.failure + right.truncated
    np.testing.assert_array_equal(ends, 1)  # exactly one outcome per episode
    assert right.success.mean() > 0.4 and right.collision.any()  # careless but often lucky
    assert np.all(right.length >= 1) and not right.traffic_collision.any()
    maintain = jax.tree.map(np.asarray, run(jax.random.key(0), maintain_policy))
    assert maintain.failure.all()  # never leaves lane 0
    np.testing.assert_allclose(maintain.lateral_position, 0.0, atol=1e-3)
    # The ego's speed, counted once per decision inside the compiled rollout.
    for o in (right, maintain):
        assert o.ego_speed_hist.shape == (64, SPEED_BINS)
        np.testing.assert_array_equal(o.ego_speed_hist.sum(axis=1), o.length)
        assert np.all(o.ego_slow <= o.length)
        centres = (np.arange(SPEED_BINS) + 0.5) * SPEED_BIN
        np.testing.assert_allclose(
            (o.ego_speed_hist * centres).sum(axis=1) / o.length, o.ego_speed, atol=SPEED_BIN / 2 + 1e-4
        )
    d = driving(maintain)  # maintain holds its initial target, 30 km/h, unless a slower leader holds it up
    assert d["ego_speed_p5"] <= d["ego_speed_mean"] <= float(params.ego_initial_speed) + 0.1
    assert d["decisions_per_episode"] == maintain.length.mean()


def test_a_braking_ego_is_counted_slow(env, rule_params):
    brake = lambda key, obs, state, params: jnp.full(state.step.shape, actions.BRAKE, jnp.int32)
    run = jax.jit(lambda k: episode_outcomes(env, brake, k, rule_params, 8))
    o = jax.tree.map(np.asarray, run(jax.random.key(1)))
    d = driving(o)
    # the target drops 2 km/h per decision from 30 km/h (to 0 on this task): under the traffic's
    # 20 km/h within a few decisions
    assert d["ego_slow_share"] > 0.5 and d["ego_speed_p5"] < float(rule_params.traffic_speed_min)
    assert np.all(o.ego_slow >= 1)


def test_references_and_ensembles_play_in_one_program_as_each_would_alone(env, params):
    """evaluate_policies switches between the policies inside one compiled rollout: every
    episode of each plays out as in that policy's own program (random draws from its keys;
    each seed ensemble decides with its own networks)."""
    from conftest import prefer_lane_right

    from jaxlc.agent import d3qn
    from jaxlc.config import load_config
    from jaxlc.evaluation.heldout import ensemble_policy, evaluate_policies

    agent = load_config("smoke").agent_config()
    obs_shape = env.observation_space(params).shape
    nets = jax.vmap(lambda k: d3qn.init(k, agent, obs_shape).params)(jax.random.split(jax.random.key(5), 2))
    ensembles = jax.tree.map(lambda a, b: jnp.stack([a, b]), nets, prefer_lane_right(nets, 30.0))  # (2, 2, ...)
    keys = jax.random.split(jax.random.key(3), 2)
    names = ("random",)  # a stochastic reference (its draws from its keys) and two ensembles
    together = evaluate_policies(env, params, keys, 12, names, ensembles=ensembles, agent_config=agent, rules=("mean",))
    together = jax.tree.map(np.asarray, together)
    chex.assert_shape(together.success, (3, 2, 12))
    run = jax.jit(
        jax.vmap(lambda k, policy: episode_outcomes(env, policy, k, params, 12), in_axes=(0, None)), static_argnums=1
    )
    play_ensemble = jax.jit(
        lambda nets, keys: jax.vmap(
            lambda k: episode_outcomes(env, ensemble_policy(nets, agent, 0.0, "mean"), k, params, 12)
        )(keys)
    )
    alone = [run(keys, random_policy)]
    alone += [play_ensemble(jax.tree.map(lambda x, e=e: x[e], ensembles), keys) for e in range(2)]
    for i, outcomes in enumerate(alone):  # the same episodes; float sums up to their rounding
        for field in dataclasses.fields(outcomes):
            value, mixed = np.asarray(getattr(outcomes, field.name)), getattr(together, field.name)[i]
            if np.issubdtype(value.dtype, np.floating):
                np.testing.assert_allclose(mixed, value, rtol=1e-5, atol=1e-5, err_msg=f"{i} {field.name}")
            else:
                np.testing.assert_array_equal(mixed, value, err_msg=f"{i} {field.name}")
    assert not np.array_equal(together.lateral_position[1], together.lateral_position[2])  # each its own networks


def test_reference_policies_are_registered():
    assert {"maintain", "random", "right", "expert", "human_like"} <= set(POLICIES)


def test_every_episode_plays_out_the_same_whatever_the_slots_chunk_length_and_batch(env, params, monkeypatch):
    """Fewer environments than episodes (each playing episodes in turn), another CHUNK, and
    batches of the same program (``first``, ``count``) give every episode the same scenario
    and, for a stochastic policy, the same draws."""

    def run(key, slots, batches=((0, 6),)):  # a fresh jit each time: CHUNK is read when it traces
        go = jax.jit(lambda k, f, c: episode_outcomes(env, random_policy, k, params, 6, slots, f, c))
        parts = [jax.tree.map(lambda x, c=c: np.asarray(x)[:c], go(key, f, c)) for f, c in batches]
        return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)

    key = jax.random.key(3)
    one_each = run(key, 6)
    assert one_each.length.max() > rollout.KEYS_PER_SPLIT  # keys from a second split were drawn
    in_batches = run(key, 6, ((0, 4), (4, 2)))  # episodes 0-3, then 4-5, in the same program
    monkeypatch.setattr(rollout, "CHUNK", rollout.KEYS_PER_SPLIT)
    in_turn = run(key, 4)  # two environments play a second episode, in longer chunks
    monkeypatch.undo()
    raw = run(jax.random.PRNGKey(3), 6)  # a raw key of the same bits plays the same episodes
    for other in (in_batches, in_turn, raw):
        chex.assert_trees_all_equal_shapes_and_dtypes(one_each, other)
        for name in ("success", "collision", "failure", "truncated", "length", "ego_slow", "ego_speed_hist"):
            np.testing.assert_array_equal(getattr(one_each, name), getattr(other, name), err_msg=name)
        chex.assert_trees_all_close(one_each, other, atol=1e-5)


def test_in_batches_joins_the_batches_of_one_program_and_reports_each(monkeypatch):
    """Ten episodes per seed, at most four per call: calls (4, 0, 4), (4, 4, 4), (4, 8, 2), the
    last one's unplayed rows dropped, joined in order on the episode axis, progress per call."""
    from jaxlc.evaluation import heldout

    monkeypatch.setattr(heldout, "EPISODES_PER_CALL", 4)
    calls, done = [], []

    def play(capacity, first, count):  # 2 seeds x capacity episodes: row value = episode index
        calls.append((capacity, int(first), int(count)))
        index = np.where(np.arange(capacity) < count, first + np.arange(capacity), -1)
        return rollout.EpisodeOutcomes(*([np.tile(index, (2, 1))] * 12))

    out = heldout.in_batches(play, 10, axis=1, progress=done.append)
    assert calls == [(4, 0, 4), (4, 4, 4), (4, 8, 2)]
    assert done == [8, 8, 4]
    np.testing.assert_array_equal(out.length, np.tile(np.arange(10), (2, 1)))
    assert heldout.in_batches(play, 3, axis=1).length.shape == (2, 3)  # fewer than a batch: one call of 3


def test_default_slots_are_between_one_and_one_per_episode():
    for n in (1, 5, 334, 1000):
        assert 1 <= rollout.default_slots(n) <= n
