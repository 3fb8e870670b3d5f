"""The env through other toolkits' APIs: gymnasium (single and vector) and gymnax."""

import warnings

import chex
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jaxlc.interop.gymnasium as jg
from jaxlc import LaneChangeEnv

STEPS = 300


def test_gymnasium_env_checker_passes_without_warnings():
    env = gym.make(jg.ENV_ID, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert not caught, [str(w.message) for w in caught]
    frame = env.unwrapped.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3


def test_single_env_plays_episodes_and_matches_the_jax_env():
    env = gym.make(jg.ENV_ID)
    obs, _ = env.reset(seed=3)
    jax_obs, _ = jax.jit(LaneChangeEnv().reset_env)(jax.random.key(3), LaneChangeEnv().default_params)
    np.testing.assert_array_equal(obs, np.asarray(jax_obs))  # same seed, same scenario
    rng = np.random.default_rng(0)
    episodes, ret = 0, 0.0
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(5)))
        assert env.observation_space.contains(obs) and isinstance(reward, float)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        ret += reward
        if terminated or truncated:
            assert bool(info["collision"]) or bool(info["success"]) or bool(info["failure"]) or truncated
            episodes += 1
            obs, _ = env.reset()
            ret = 0.0
    assert episodes >= 3  # random driving ends episodes well within 300 decisions
    with pytest.raises(ValueError, match="action must be in Discrete"):
        env.step(7)


def test_vector_env_autoresets_in_the_same_step():
    envs = gym.make_vec(jg.ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 45, 80, 4) and obs.dtype == np.uint8
    rng = np.random.default_rng(1)
    finished = 0
    for _ in range(STEPS):
        prev = obs
        obs, reward, terminated, truncated, infos = envs.step(rng.integers(0, 5, 4))
        assert envs.observation_space.contains(obs)
        chex.assert_shape([reward, terminated, truncated], (4,))
        done = terminated | truncated
        assert infos["_collision"].all() and infos["collision"].shape == (4,)
        if not done.any():
            assert "final_obs" not in infos
            # a running episode's stack moves on by one frame
            np.testing.assert_array_equal(obs[..., :3], prev[..., 1:])
            continue
        finished += int(done.sum())
        np.testing.assert_array_equal(infos["_final_obs"], done)
        for i in range(4):
            if done[i]:
                final = infos["final_obs"][i]
                np.testing.assert_array_equal(final[..., :3], prev[i][..., 1:])  # the episode's last stack
                for k in range(1, 4):  # the new episode starts with its first frame repeated
                    np.testing.assert_array_equal(obs[i][..., k], obs[i][..., 0])
                assert infos["final_info"]["_collision"][i]
            else:
                assert infos["final_obs"][i] is None
    assert finished >= 8
    with pytest.raises(ValueError, match="actions must be 4 integers"):
        envs.step(np.array([0, 1, 9, 2]))


def test_a_gymnax_training_loop_drives_the_env():
    """PureJaxRL-style: gymnax's own LogWrapper, vmapped reset/step, lax.scan."""
    from gymnax.wrappers.purerl import LogWrapper

    env = LogWrapper(LaneChangeEnv())
    params = env.default_params
    num_envs = 8

    @jax.jit
    def rollout(key):
        key, k_reset = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, num_envs), params)

        def step(carry, _):
            obs, state, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.vmap(env.action_space(params).sample)(jax.random.split(k_act, num_envs))
            obs, state, reward, terminated, truncated, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_step, num_envs), state, action, params
            )
            return (obs, state, key), (reward, terminated | truncated, info)

        (obs, _, _), (reward, done, info) = jax.lax.scan(step, (obs, state, key), None, length=STEPS // 2)
        return obs, reward, done, info

    obs, reward, done, info = rollout(jax.random.key(0))
    assert bool(jax.vmap(LaneChangeEnv().observation_space(params).contains)(obs).all())
    reward, done = np.asarray(reward), np.asarray(done)
    logged = np.asarray(info["returned_episode_returns"])
    assert done.sum() >= 8
    for e in range(num_envs):  # the wrapper's episode returns are the sums of our rewards
        start = 0
        for t in np.flatnonzero(done[:, e]):
            np.testing.assert_allclose(logged[t, e], reward[start : t + 1, e].sum(), rtol=1e-5, atol=1e-5)
            start = t + 1
    assert jnp.issubdtype(LaneChangeEnv().action_space().dtype, jnp.integer)
