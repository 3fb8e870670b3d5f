"""API, shapes, dtypes, determinism, auto-reset, jit/vmap behaviour."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc import LaneChangeEnv, actions

INFO_KEYS = {
    "collision",
    "success",
    "failure",
    "lateral_position",
    "distance",
    "ego_speed",
    "ego_lateral_speed",
    "target_speed",
    "lane",
    "traffic_speed",
    "ttc_front",
    "ttc_rear",
    "traffic_collision",
    "episode_length",
    "final_observation",
}


def test_shapes_and_dtypes(env, params, reset, step):
    obs, state = reset(jax.random.key(0), params)
    chex.assert_shape(obs, (45, 80, 4))
    chex.assert_type(obs, jnp.uint8)
    state.validate(15, (45, 80, 4))
    chex.assert_shape(state.vehicles.x, (16,))
    _, state2, reward, terminated, truncated, info = step(jax.random.key(1), state, actions.MAINTAIN, params)
    chex.assert_trees_all_equal_shapes_and_dtypes(state, state2)
    chex.assert_shape([reward, terminated, truncated], ())
    chex.assert_type(reward, jnp.float32)
    chex.assert_type([terminated, truncated], bool)
    assert set(info) == INFO_KEYS
    chex.assert_shape(info["final_observation"], (45, 80, 4))
    for key in INFO_KEYS - {"final_observation"}:
        chex.assert_shape(info[key], ())
    assert env.observation_shape == (45, 80, 4) and env.num_actions == 5


def test_reset_stacks_the_first_frame_and_step_rolls_oldest_first(params, reset, step):
    obs, state = reset(jax.random.key(3), params)
    for k in range(1, 4):
        np.testing.assert_array_equal(obs[..., k], obs[..., 0])
    obs1, state, *_ = step(jax.random.key(4), state, actions.ACCELERATE, params)
    obs2, state, *_ = step(jax.random.key(5), state, actions.ACCELERATE, params)
    np.testing.assert_array_equal(obs2[..., :3], obs1[..., 1:])
    assert not np.array_equal(obs2[..., 3], obs2[..., 2])  # the scene moved


def rollout(env, params, key, num_steps, policy="random"):
    def body(carry, k):
        obs, state = carry
        ka, ks = jax.random.split(k)
        a = jax.random.randint(ka, (), 0, 5) if policy == "random" else jnp.int32(actions.LANE_RIGHT)
        obs, state, r, te, tr, info = env.step(ks, state, a, params)
        return (obs, state), (r, te | tr, info["distance"], info["collision"], info["success"])

    k0, k1 = jax.random.split(key)
    obs, state = env.reset(k0, params)
    return jax.lax.scan(body, (obs, state), jax.random.split(k1, num_steps))[1]


@pytest.fixture(scope="module")
def rollout_fn(env):
    return jax.jit(lambda key, params: rollout(env, params, key, 150))


def test_same_key_same_episode_different_keys_differ(params, rollout_fn):
    a = rollout_fn(jax.random.key(7), params)
    b = rollout_fn(jax.random.key(7), params)
    c = rollout_fn(jax.random.key(8), params)
    chex.assert_trees_all_equal(a, b)
    assert not np.allclose(a[2], c[2])


def test_auto_reset_and_final_observation(env, params, reset, step):
    # A goal 1 m away makes the first decision fail the episode.
    short = params.replace(goal_distance=jnp.float32(1.0))
    _, state = reset(jax.random.key(0), short)
    obs2, state2, _, terminated, truncated, info = step(jax.random.key(11), state, actions.MAINTAIN, short)
    assert bool(terminated) and bool(info["failure"]) and not bool(truncated)
    assert int(state2.step) == 0 and float(state2.vehicles.x[0]) == 0.0
    _, fresh = reset(jax.random.key(11), short)
    # Two compiled programs may round a float differently: allow 1e-6 and one grey level.
    chex.assert_trees_all_close(state2.vehicles, fresh.vehicles, rtol=1e-6)
    assert np.abs(obs2.astype(int) - fresh.frames.astype(int)).max() <= 1
    np.testing.assert_array_equal(obs2, state2.frames)
    assert not np.array_equal(info["final_observation"], obs2)
    assert float(info["distance"]) > 1.0  # info describes the step taken, before the reset


def test_truncation_at_max_steps(params, reset, step):
    p = params.replace(max_steps=jnp.int32(3))
    _, state = reset(jax.random.key(2), p)
    flags = []
    for i in range(3):
        _, state, _, te, tr, _ = step(jax.random.key(100 + i), state, actions.BRAKE, p)
        flags.append((bool(te), bool(tr)))
    assert flags == [(False, False), (False, False), (False, True)]
    assert int(state.step) == 0


def test_no_retracing_across_steps(env, params):
    @jax.jit
    @chex.assert_max_traces(n=1)
    def traced_step(key, state, action, params):
        return env.step(key, state, action, params)

    _, state = env.reset(jax.random.key(0), params)
    for i in range(5):
        _, state, *_ = traced_step(jax.random.key(i), state, jnp.int32(i % 5), params)
    # New parameter values are data, not a new program.
    _, state, *_ = traced_step(jax.random.key(9), state, jnp.int32(0), params.replace(reward_ttc=jnp.float32(0.5)))


def test_vmap_over_1024_envs_and_over_params(env, params):
    n = 1024
    keys = jax.random.split(jax.random.key(0), n)
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    chex.assert_shape(obs, (n, 45, 80, 4))
    a = jax.random.randint(jax.random.key(1), (n,), 0, 5)
    obs, state, reward, te, tr, info = batched(keys, state, a, params)
    chex.assert_shape([reward, te, tr, info["distance"]], (n,))
    chex.assert_tree_all_finite(state.vehicles)
    assert len(np.unique(np.asarray(state.vehicles.x[:, 1]))) > n // 2  # the scenes differ

    # One parameter set per environment: IDM time headway and goal distance vary.
    many = jax.tree.map(lambda x: jnp.broadcast_to(x, (4,) + jnp.shape(x)), params)
    many = many.replace(goal_distance=jnp.array([1.0, 1.0, 240.0, 240.0], jnp.float32))
    obs, state = jax.vmap(env.reset)(keys[:4], many)
    out = jax.jit(jax.vmap(env.step))(keys[:4], state, jnp.zeros(4, jnp.int32), many)
    np.testing.assert_array_equal(np.asarray(out[3]), [True, True, False, False])


def test_params_accepts_per_vehicle_idm(env, params):
    per_vehicle = params.traffic_idm.replace(time_headway=jnp.linspace(1.0, 2.0, 15, dtype=jnp.float32))
    p = params.replace(traffic_idm=per_vehicle)
    p.validate(env.config)
    _, state = env.reset(jax.random.key(0), p)
    out = env.step(jax.random.key(1), state, jnp.int32(0), p)
    chex.assert_tree_all_finite(out[1].vehicles)


def test_reward_lane_term_cannot_be_farmed(env, params, rollout_fn):
    # With TTC and collision weights at zero, an episode's return is its net lane gain.
    p = params.replace(reward_ttc=jnp.float32(0.0), reward_collision=jnp.float32(0.0))

    def episode_return(key):
        def body(carry, k):
            state, total, done = carry
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, 5)
            _, state2, r, te, tr, _ = env.step_env(ks, state, a, p)
            keep = lambda new, old: jax.tree.map(lambda n_, o_: jnp.where(done, o_, n_), new, old)
            return (keep(state2, state), total + jnp.where(done, 0.0, r), done | te | tr), None

        _, state = env.reset(key, p)
        (state, total, _), _ = jax.lax.scan(body, (state, 0.0, False), jax.random.split(key, 130))
        return total, state.ego_lane_index

    total, lane = jax.jit(jax.vmap(episode_return))(jax.random.split(jax.random.key(5), 64))
    np.testing.assert_allclose(np.asarray(total), np.asarray(lane, np.float32), atol=1e-5)
    assert np.any(np.asarray(lane) > 0)


def test_final_observation_matches_the_observation_while_the_episode_goes_on(params, reset, step):
    # Under jit, XLA may fuse the render into both stacks and round a few pixels
    # differently (one grey level); eager execution is exact. See jaxlc/env.py.
    obs, state = reset(jax.random.key(4), params)
    for i in range(6):
        obs, state, _, te, tr, info = step(jax.random.key(50 + i), state, jnp.int32(i % 5), params)
        assert not (bool(te) or bool(tr))
        diff = np.abs(np.asarray(info["final_observation"], int) - np.asarray(obs, int))
        assert diff.max() <= 1 and np.mean(diff > 0) < 0.01


@pytest.mark.slow
def test_final_observation_is_exact_without_jit(params):
    eager = env_step_eager(params)  # op by op: tens of seconds of one-op compiles
    np.testing.assert_array_equal(eager[0], eager[1])


def env_step_eager(params):

    env = LaneChangeEnv()
    with jax.disable_jit():
        obs, state = env.reset(jax.random.key(4), params)
        obs, state, _, _, _, info = env.step(jax.random.key(50), state, jnp.int32(0), params)
    return np.asarray(obs), np.asarray(info["final_observation"])
