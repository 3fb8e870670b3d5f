"""gymnax 0.x's call shape, for PureJaxRL-family code (rejax, PureJaxRL's own loops).

    from jaxlc.interop.gymnax import GymnaxV0Wrapper

    env = GymnaxV0Wrapper(LaneChangeEnv())
    params = env.default_params                     # params.max_steps_in_episode: the episode limit
    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, action, params)

``LaneChangeEnv`` itself follows gymnax 1.x: ``step`` returns ``(obs, state, reward,
terminated, truncated, info)``. Code written for gymnax 0.x unpacks five values, with one
``done``; this wrapper gives it ``done = terminated | truncated``. Everything else is the
env's: the automatic reset inside ``step``, ``info`` (with ``final_observation``), plus
``info["terminated"]`` and ``info["truncated"]``, the two flags ``done`` merges (a
bootstrapping update that tells a time limit from an ending needs them). Where gymnax is
installed the spaces are gymnax's own (``jaxlc.spaces``); gymnax is not needed otherwise.

Pure functions, nothing jitted: jit, vmap and scan at the call site. The wrapper is a frozen
dataclass like the env, so it is hashable and can be a static argument (rejax keeps the env
as a static field of its jitted algorithm).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax

from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EnvState


@dataclasses.dataclass(frozen=True)
class GymnaxV0Wrapper:
    """``env`` with gymnax 0.x's ``step -> (obs, state, reward, done, info)``."""

    env: LaneChangeEnv

    @property
    def default_params(self) -> EnvParams:
        return self.env.default_params

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    @property
    def name(self) -> str:
        return self.env.name

    def observation_space(self, params: EnvParams | None = None):
        return self.env.observation_space(params)

    def action_space(self, params: EnvParams | None = None):
        return self.env.action_space(params)

    def reset(self, key: jax.Array, params: EnvParams | None = None) -> tuple[jax.Array, EnvState]:
        return self.env.reset(key, params)

    def step(
        self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams | None = None
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One decision; a finished episode restarts inside, as in the env (``done`` says so)."""
        obs, state, reward, terminated, truncated, info = self.env.step(key, state, action, params)
        info = {**info, "terminated": terminated, "truncated": truncated}
        return obs, state, reward, terminated | truncated, info
