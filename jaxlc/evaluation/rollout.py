"""Run whole episodes of a policy, one per environment, fully on device.

``episode_outcomes`` plays exactly one episode in each of ``num_episodes`` environments
(no auto-reset: a finished environment is frozen), so every episode is counted once and
the outcome is deterministic in the key. Not jitted here; jit at the call site with
``num_episodes`` and ``policy`` static.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxlc.env import LaneChangeEnv
from jaxlc.evaluation.policies import Policy
from jaxlc.sim.params import EnvParams

# The ego's speed per decision, kept as a histogram per episode (a static size, where the
# decision count is traced): bins of SPEED_BIN m/s from 0, the last one open above.
SPEED_BIN = 0.25  # m/s
SPEED_BINS = 128  # 0 .. 32 m/s
# Decisions per iteration of the loop that runs until every episode has ended: every
# environment steps until the longest episode ends, rounded up to a multiple of this.
CHUNK = 8
KEYS_PER_SPLIT = 32  # the policy's per-decision keys come from splits of this many (a multiple of CHUNK)


@struct.dataclass
class EpisodeOutcomes:
    success: jax.Array  # (E,) bool
    collision: jax.Array  # (E,) bool
    failure: jax.Array  # (E,) bool, 240 m passed without success
    truncated: jax.Array  # (E,) bool, time limit
    episode_return: jax.Array  # (E,) float32
    length: jax.Array  # (E,) int32 decisions
    lateral_position: jax.Array  # (E,) m at the end
    traffic_speed: jax.Array  # (E,) m/s, mean over the episode's decisions
    traffic_collision: jax.Array  # (E,) bool, two surrounding vehicles overlapped (never expected)
    ego_speed: jax.Array  # (E,) m/s, the ego's speed after each decision, mean over the episode's decisions
    ego_slow: jax.Array  # (E,) int32 decisions after which the ego was slower than params.traffic_speed_min
    ego_speed_hist: jax.Array  # (E, SPEED_BINS) int32 decisions per SPEED_BIN-wide bin of the ego's speed


def episode_outcomes(
    env: LaneChangeEnv, policy: Policy, key: jax.Array, params: EnvParams, num_episodes: int
) -> EpisodeOutcomes:
    """One episode per environment, ``params.max_steps`` decisions at most."""
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(k_reset, num_episodes), params)
    step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    act = jax.vmap(policy, in_axes=(0, 0, 0, None))
    zeros = jnp.zeros(num_episodes)
    false = jnp.zeros(num_episodes, bool)
    init = {
        "obs": obs,
        "state": state,
        "done": false,
        "success": false,
        "collision": false,
        "failure": false,
        "truncated": false,
        "return": zeros,
        "length": jnp.zeros(num_episodes, jnp.int32),
        "lateral": zeros,
        "speed_sum": zeros,
        "traffic_collision": false,
        "ego_speed_sum": zeros,
        "ego_slow": jnp.zeros(num_episodes, jnp.int32),
        "ego_hist": jnp.zeros((num_episodes, SPEED_BINS), jnp.int32),
    }

    def body(c, k):
        k_act, k_step = jax.random.split(k)
        action = act(jax.random.split(k_act, num_episodes), c["obs"], c["state"], params)
        obs, state, reward, terminated, truncated, info = step(
            jax.random.split(k_step, num_episodes), c["state"], action, params
        )
        live = ~c["done"]
        ego = info["ego_speed"]
        speed_bin = jnp.clip((ego / SPEED_BIN).astype(jnp.int32), 0, SPEED_BINS - 1)
        in_bin = (jnp.arange(SPEED_BINS) == speed_bin[:, None]) & live[:, None]  # (E, SPEED_BINS)
        keep = lambda new, old: jax.tree.map(
            lambda n, o: jnp.where(live.reshape((-1,) + (1,) * (n.ndim - 1)), n, o), new, old
        )
        return {
            "obs": keep(obs, c["obs"]),
            "state": keep(state, c["state"]),
            "done": c["done"] | terminated | truncated,
            "success": c["success"] | (live & info["success"]),
            "collision": c["collision"] | (live & info["collision"]),
            "failure": c["failure"] | (live & info["failure"]),
            "truncated": c["truncated"] | (live & truncated),
            "return": c["return"] + jnp.where(live, reward, 0.0),
            "length": c["length"] + live.astype(jnp.int32),
            "lateral": jnp.where(live, info["lateral_position"], c["lateral"]),
            "speed_sum": c["speed_sum"] + jnp.where(live, info["traffic_speed"], 0.0),
            "traffic_collision": c["traffic_collision"] | (live & info["traffic_collision"]),
            "ego_speed_sum": c["ego_speed_sum"] + jnp.where(live, ego, 0.0),
            "ego_slow": c["ego_slow"] + (live & (ego < params.traffic_speed_min)).astype(jnp.int32),
            "ego_hist": c["ego_hist"] + in_bin.astype(jnp.int32),
        }, None

    # max_steps is traced, so the loop length cannot be static: run chunks of CHUNK
    # decisions until every episode has ended (truncation guarantees that it does). The
    # decisions' keys come from splits of KEYS_PER_SPLIT, so no random draw depends on CHUNK.
    per_split = KEYS_PER_SPLIT // CHUNK

    def cond(c):
        return ~jnp.all(c[0]["done"])

    def chunk(c):
        carry, k, sub, i = c
        fresh = i % per_split == 0
        k_next, sub_next = jax.random.split(k)
        k, sub = jnp.where(fresh, k_next, k), jnp.where(fresh, sub_next, sub)
        keys = jax.lax.dynamic_slice_in_dim(jax.random.split(sub, KEYS_PER_SPLIT), (i % per_split) * CHUNK, CHUNK)
        carry, _ = jax.lax.scan(body, carry, keys)
        return carry, k, sub, i + 1

    final, *_ = jax.lax.while_loop(cond, chunk, (init, k_run, k_run, jnp.int32(0)))
    return EpisodeOutcomes(
        success=final["success"],
        collision=final["collision"],
        failure=final["failure"],
        truncated=final["truncated"],
        episode_return=final["return"],
        length=final["length"],
        lateral_position=final["lateral"],
        traffic_speed=final["speed_sum"] / jnp.maximum(final["length"], 1),
        traffic_collision=final["traffic_collision"],
        ego_speed=final["ego_speed_sum"] / jnp.maximum(final["length"], 1),
        ego_slow=final["ego_slow"],
        ego_speed_hist=final["ego_hist"],
    )
