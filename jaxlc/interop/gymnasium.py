"""Gymnasium adapters: one environment, or a vector of them run as one jitted vmap.

    import gymnasium as gym
    import jaxlc.interop.gymnasium  # registers the ids below

    env = gym.make("jaxlc/LaneChange-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)                      # (45, 80, 4) uint8
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gym.make_vec("jaxlc/LaneChange-v0", num_envs=256, vectorization_mode="vector_entry_point")
    obs, info = envs.reset(seed=0)                     # (256, 45, 80, 4) uint8
    obs, rewards, terminations, truncations, infos = envs.step(envs.action_space.sample())

Needs the optional ``gym`` extra (``pip install "jaxlc[gym]"``). Numpy in, numpy out:
every call is one jitted program and one device-to-host copy. These are entry points
for code outside JAX, so they jit here; training inside JAX should use
``jaxlc.LaneChangeEnv`` directly (gymnax conventions), as ``jaxlc.harness`` does.

Autoreset: the vector env resets finished sub-environments in the same step
(``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``): the returned observation
starts the next episode, ``infos["final_obs"]`` holds the observation the episode ended
on and ``infos["final_info"]`` the step's info, each with its ``_final_obs`` /
``_final_info`` mask, as gymnasium's own SyncVectorEnv does in that mode. The single env
never resets by itself (call ``reset``), as gymnasium expects.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces as gym_spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from jaxlc import spaces
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvConfig, EnvParams

ENV_ID = "jaxlc/LaneChange-v0"


def to_gymnasium_space(space) -> gymnasium.Space:
    """A jaxlc space as the gymnasium space of the same values."""
    if isinstance(space, spaces.Discrete):
        return gym_spaces.Discrete(space.n)
    if isinstance(space, spaces.Box):
        return gym_spaces.Box(space.low, space.high, space.shape, np.dtype(space.dtype))
    raise TypeError(f"no gymnasium equivalent for {space!r}")


def _host_info(info: dict) -> dict[str, np.ndarray]:
    """The env's info without the final observation, as numpy (scalars stay 0-d arrays)."""
    return {k: np.asarray(v) for k, v in info.items() if k != "final_observation"}


def _seed_key(seed: int | None, rng: np.random.Generator) -> jax.Array:
    """A JAX key from an explicit seed, else from gymnasium's np_random (itself seeded)."""
    return jax.random.key(int(rng.integers(2**31)) if seed is None else int(seed))


class LaneChangeGymEnv(gymnasium.Env):
    """One lane-change environment as a ``gymnasium.Env`` (numpy observations)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self, config: EnvConfig | None = None, params: EnvParams | None = None, render_mode: str | None = None
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = LaneChangeEnv(config or EnvConfig())
        self.params = self.env.default_params if params is None else params
        self.render_mode = render_mode
        self.observation_space = to_gymnasium_space(self.env.observation_space(self.params))
        self.action_space = to_gymnasium_space(self.env.action_space(self.params))
        self._reset = jax.jit(self.env.reset_env)
        self._step = jax.jit(self.env.step_env)
        self._render = jax.jit(self.env.render_rgb)
        self._state = None
        self._collided = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # seeds self.np_random, from which unseeded resets draw
        obs, self._state = self._reset(_seed_key(seed, self.np_random), self.params)
        self._collided = False
        return np.asarray(obs), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in {self.action_space}, got {action!r}")
        obs, self._state, reward, terminated, truncated, info = self._step(
            jax.random.key(0),
            self._state,
            jnp.int32(action),
            self.params,  # the decision is deterministic
        )
        info = _host_info(info)
        self._collided = bool(info["collision"])
        return np.asarray(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        return np.asarray(self._render(self._state, self.params, self._collided))


class LaneChangeVectorEnv(VectorEnv):
    """``num_envs`` lane-change environments stepped as one jitted, vmapped program."""

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, config: EnvConfig | None = None, params: EnvParams | None = None):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.env = LaneChangeEnv(config or EnvConfig())
        self.params = self.env.default_params if params is None else params
        self.num_envs = int(num_envs)
        self.single_observation_space = to_gymnasium_space(self.env.observation_space(self.params))
        self.single_action_space = to_gymnasium_space(self.env.action_space(self.params))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        env, n = self.env, self.num_envs

        def reset(key, params):
            return jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(key, n), params)

        def step(key, state, action, params):
            key, k_step = jax.random.split(key)
            out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, n), state, action, params)
            return key, out

        self._reset, self._step = jax.jit(reset), jax.jit(step)
        self._state = self._key = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        key = _seed_key(seed, self.np_random)
        self._key, k_reset = jax.random.split(key)
        obs, self._state = self._reset(k_reset, self.params)
        return np.asarray(obs), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not self.action_space.contains(actions.astype(np.int64)):
            raise ValueError(
                f"actions must be {self.num_envs} integers in [0, {self.single_action_space.n}), got {actions!r}"
            )
        self._key, (obs, self._state, reward, terminated, truncated, info) = self._step(
            self._key, self._state, jnp.asarray(actions, jnp.int32), self.params
        )
        final_obs = np.asarray(info["final_observation"])
        infos = _host_info(info)
        for k in list(infos):
            infos["_" + k] = np.ones(self.num_envs, bool)
        terminated, truncated = np.asarray(terminated), np.asarray(truncated)
        done = terminated | truncated
        if done.any():
            infos["final_obs"] = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                infos["final_obs"][i] = final_obs[i]
            infos["_final_obs"] = done
            infos["final_info"] = {k: v for k, v in infos.items() if not k.startswith("_") and k != "final_obs"}
            infos["final_info"] |= {"_" + k: done for k in list(infos["final_info"])}
            infos["_final_info"] = done
        return np.asarray(obs), np.asarray(reward, np.float64), terminated, truncated, infos


def register() -> None:
    """Register ``jaxlc/LaneChange-v0`` with gymnasium (done on import; idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="jaxlc.interop.gymnasium:LaneChangeGymEnv",
            vector_entry_point="jaxlc.interop.gymnasium:LaneChangeVectorEnv",
            disable_env_checker=False,
        )


register()
