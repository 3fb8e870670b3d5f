"""The env through other toolkits' APIs: gymnasium (single and vector), gymnax 1.x as it is,
gymnax 0.x's call shape (jaxlc.interop.gymnax) and a third-party trainer (rejax) through it."""

import dataclasses
import pickle
import sys
import warnings

import chex
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import jit_long_running
from gymnasium.utils.env_checker import check_env

import jaxlc.interop.gymnasium as jg
from jaxlc import EnvConfig, EnvParams, LaneChangeEnv, spaces
from jaxlc.interop.gymnax import GymnaxV0Wrapper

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


def test_env_params_carry_gymnax_episode_limit_as_an_alias_of_max_steps():
    params = EnvParams.default(max_steps=37)
    chex.assert_type(params.max_steps_in_episode, jnp.int32)
    assert int(params.max_steps_in_episode) == 37
    assert int(params.replace(max_steps=jnp.int32(9)).max_steps_in_episode) == 9  # one value, not two
    assert "max_steps_in_episode" not in {f.name for f in dataclasses.fields(EnvParams)}
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), params).replace(max_steps=jnp.array([3, 5], jnp.int32))
    np.testing.assert_array_equal(jax.vmap(lambda p: p.max_steps_in_episode)(batch), [3, 5])


def test_spaces_are_gymnax_own_where_gymnax_is_installed():
    from gymnax.environments import spaces as gymnax_spaces

    for env in (LaneChangeEnv(), GymnaxV0Wrapper(LaneChangeEnv())):
        action, obs = env.action_space(env.default_params), env.observation_space(env.default_params)
        assert isinstance(action, gymnax_spaces.Discrete) and isinstance(action, spaces.Discrete)
        assert isinstance(obs, gymnax_spaces.Box) and isinstance(obs, spaces.Box)
        assert (action.n, action.shape, obs.low, obs.high, obs.shape) == (5, (), 0, 255, (45, 80, 4))
        assert obs.dtype == jnp.uint8 and jnp.issubdtype(action.dtype, jnp.integer)
        for space in (action, obs):  # a copy is the same kind of space
            copy = pickle.loads(pickle.dumps(space))
            assert type(copy) is type(space) and vars(copy) == vars(space)
        # jaxlc's own methods: contains checks the shape too, which gymnax's Box does not
        assert not bool(obs.contains(jnp.zeros((45, 80, 3), jnp.uint8))) and bool(action.contains(4))
        assert jg.to_gymnasium_space(action) == gym.spaces.Discrete(5)  # the gymnasium adapters convert them still
        assert jg.to_gymnasium_space(obs) == gym.spaces.Box(0, 255, (45, 80, 4), np.uint8)


def test_spaces_are_jaxlc_own_without_gymnax(monkeypatch):
    def made():
        spaces._gymnax_spaces.cache_clear()
        spaces._with_gymnax_base.cache_clear()
        return LaneChangeEnv().action_space(), LaneChangeEnv().observation_space()

    with monkeypatch.context() as m:
        m.setitem(sys.modules, "gymnax.environments", None)  # its import fails, as where gymnax is not installed
        action, obs = made()
    assert type(action) is spaces.Discrete and type(obs) is spaces.Box
    assert spaces.Discrete.__mro__ == (spaces.Discrete, spaces._Space, object)
    assert int(action.sample(jax.random.key(0))) in range(5) and obs.sample(jax.random.key(0)).shape == (45, 80, 4)
    action, _ = made()  # gymnax importable again
    assert type(action) is not spaces.Discrete and isinstance(action, spaces.Discrete)


def test_the_gymnax_0x_wrapper_merges_done_and_keeps_the_reset_and_info():
    wrapped = GymnaxV0Wrapper(LaneChangeEnv())
    same = GymnaxV0Wrapper(LaneChangeEnv())
    assert hash(wrapped) == hash(same) and wrapped == same  # fit to be a static argument, like the env
    assert GymnaxV0Wrapper(LaneChangeEnv(EnvConfig(num_vehicles=8))) != wrapped
    n, steps = 8, 12
    # half of the envs are truncated after 4 decisions; the other half terminate, failing a 20 m goal
    # (reached after about 5 decisions at the initial 30 km/h, before any lane change can finish)
    base = wrapped.default_params
    truncating, failing = base.replace(max_steps=jnp.int32(4)), base.replace(goal_distance=jnp.float32(20.0))
    halves = [truncating] * (n // 2) + [failing] * (n // 2)
    params = jax.tree.map(lambda *x: jnp.stack(x), *halves)

    @jax.jit
    def rollout(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(wrapped.reset)(jax.random.split(k_reset, n), params)

        def step(state, key):
            k_act, k_step = jax.random.split(key)
            action = jax.vmap(wrapped.action_space().sample)(jax.random.split(k_act, n))
            out = jax.vmap(wrapped.step)(jax.random.split(k_step, n), state, action, params)
            return out[1], (state.step, *out)

        return obs, jax.lax.scan(step, state, jax.random.split(k_run, steps))[1]

    obs0, (prev_step, obs, state, reward, done, info) = rollout(jax.random.key(0))
    chex.assert_shape(obs0, (n, 45, 80, 4))
    chex.assert_shape([obs, info["final_observation"]], (steps, n, 45, 80, 4))
    chex.assert_shape([reward, done, info["terminated"], info["truncated"], state.step], (steps, n))
    flags = [done, info["terminated"], info["truncated"]]
    chex.assert_type([obs, reward, *flags], [jnp.uint8, jnp.float32, bool, bool, bool])
    plain, key = LaneChangeEnv(), jax.random.key(0)
    env_info = jax.eval_shape(lambda k: plain.step(k, plain.reset(k, base)[1], jnp.int32(0), base)[-1], key)
    assert set(info) == set(env_info) | {"terminated", "truncated"}  # the env's info, and the two flags
    done, term, trunc = (np.asarray(x) for x in flags)
    np.testing.assert_array_equal(done, term | trunc)
    assert (trunc & ~term).any() and (term & ~trunc).any()  # both kinds of ending happened
    ended = np.asarray(info["collision"] | info["success"] | info["failure"])
    np.testing.assert_array_equal(term, ended)
    np.testing.assert_array_equal(trunc, ~ended & (np.asarray(info["episode_length"]) >= np.asarray(params.max_steps)))
    assert (term[:, n // 2 :].sum(axis=0) >= 1).all() and (trunc[:, : n // 2].sum(axis=0) >= 2).all()
    # the automatic reset is kept: a finished episode restarts within the same step
    np.testing.assert_array_equal(state.step, np.where(done, 0, np.asarray(prev_step) + 1))
    for t, e in zip(*np.nonzero(done)):
        for k in range(1, 4):  # the new episode's stack is its first frame repeated
            np.testing.assert_array_equal(obs[t, e, ..., k], obs[t, e, ..., 0])
        assert not np.array_equal(info["final_observation"][t, e], obs[t, e])  # the stack the episode ended on


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:jax.core.pytype_aval_mappings is deprecated")  # tfp-nightly's, via distrax
def test_rejax_ppo_trains_on_the_env_through_the_0x_wrapper():
    """An unmodified third-party trainer: rejax's PPO (PureJaxRL's loop), 4,096 steps in 8 envs."""
    import rejax

    env = GymnaxV0Wrapper(LaneChangeEnv())
    total, num_envs, num_steps, minibatches, epochs = 4096, 8, 64, 4, 2
    algo = rejax.PPO.create(
        env=env,
        env_params=env.default_params,
        total_timesteps=total,
        num_envs=num_envs,
        num_steps=num_steps,
        num_minibatches=minibatches,
        num_epochs=epochs,
        eval_freq=total,  # one evaluation, rejax's own: 128 episodes of at most max_steps_in_episode decisions
        skip_initial_evaluation=True,
    )
    assert algo.discrete and algo.action_dim == 5  # rejax's isinstance check took gymnax's Discrete
    key = jax.random.key(0)
    ts, (lengths, returns) = jit_long_running(algo.train)(key)
    chex.assert_shape([lengths, returns], (1, 128))
    chex.assert_tree_all_finite((returns, ts.actor_ts.params, ts.critic_ts.params))
    assert int(ts.global_step) == total
    assert int(ts.actor_ts.step) == total // (num_envs * num_steps) * epochs * minibatches  # every update ran
    assert ((np.asarray(lengths) >= 1) & (np.asarray(lengths) <= 120)).all()
    initial = algo.init_state(key).actor_ts.params
    moved = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), initial, ts.actor_ts.params)
    assert all(jax.tree.leaves(moved))  # PPO updated every layer of the policy
