"""Run whole episodes of a policy, each exactly once, fully on device.

``episode_outcomes`` plays ``num_episodes`` episodes on ``slots`` environments: each
environment plays episodes in turn, taking the next unplayed one when its episode ends
(no auto-reset into random scenes), so every episode is counted once. Episode i starts
from ``fold_in(k_reset, i)`` and draws the policy's key of its decision d from its own key
chain folded with i, so the outcome of every episode is deterministic in the key and its
index, whatever the number of slots, CHUNK or the batch it plays in (up to float rounding,
which the batch size can change in a network's forward pass): ``first`` and ``count`` play
episodes first .. first + count - 1 of a longer evaluation, which is how a host loop plays
one in batches of a fixed size (one compiled program) with progress between them.
Fewer slots than episodes keep the environments busy (one per episode would step every
environment until the longest episode ends). Not jitted here; jit at the call site with
``num_episodes``, ``slots`` and ``policy`` static.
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


def default_slots(num_episodes: int) -> int:
    """Environments for ``num_episodes`` held-out episodes: on a CPU, whose time is the total
    of environment steps, one per EPISODES_PER_SLOT episodes (each plays them in turn, and few
    step idle at the end); on an accelerator, whose time is the number of sequential steps,
    one per episode. Every episode plays the same either way (up to float rounding)."""
    if jax.default_backend() == "cpu":
        return max(1, -(-num_episodes // EPISODES_PER_SLOT))
    return num_episodes


EPISODES_PER_SLOT = 8  # default_slots on a CPU


def episode_outcomes(
    env: LaneChangeEnv,
    policy: Policy,
    key: jax.Array,
    params: EnvParams,
    num_episodes: int,
    slots: int | None = None,
    first: jax.Array | int = 0,
    count: jax.Array | int | None = None,
) -> EpisodeOutcomes:
    """``num_episodes`` episodes of ``params.max_steps`` decisions at most, on ``slots``
    environments (None: ``default_slots``), fields (num_episodes, ...). With ``first`` and
    ``count`` (traced, ``count`` <= num_episodes) it plays episodes first .. first + count - 1
    of the key's stream into the first ``count`` rows; the rest stay zero."""
    n = num_episodes
    s = max(1, min(int(default_slots(n) if slots is None else slots), n))
    first = jnp.asarray(first, jnp.uint32)
    count = jnp.int32(n) if count is None else jnp.minimum(jnp.asarray(count, jnp.int32), n)
    k_reset, k_run = jax.random.split(key)
    episode_key = lambda k, ep: jax.random.fold_in(k, first + ep.astype(jnp.uint32))  # ep: the row
    reset = jax.vmap(env.reset_env, in_axes=(0, None))
    step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    act = jax.vmap(policy, in_axes=(0, 0, 0, None))

    def fresh(num):  # one episode's accumulators, for num slots
        zeros, false = jnp.zeros(num), jnp.zeros(num, bool)
        return {
            "success": false,
            "collision": false,
            "failure": false,
            "truncated": false,
            "return": zeros,
            "length": jnp.zeros(num, jnp.int32),
            "lateral": zeros,
            "speed_sum": zeros,
            "traffic_collision": false,
            "ego_speed_sum": zeros,
            "ego_slow": jnp.zeros(num, jnp.int32),
            "ego_hist": jnp.zeros((num, SPEED_BINS), jnp.int32),
        }

    def decision_keys(chain, sub, ep, d):
        """Episode ep's keys of its decision d, from its key chain (every episode's chain starts
        at k_run): a new split of KEYS_PER_SPLIT keys every KEYS_PER_SPLIT decisions, the
        decision's key one of them, split into the policy's and the step's, each folded with
        the episode's index (the draws of one environment per episode stepping in lockstep)."""
        new = d % KEYS_PER_SPLIT == 0
        chain_next, sub_next = jax.random.split(chain)
        chain, sub = jnp.where(new, chain_next, chain), jnp.where(new, sub_next, sub)
        k_act, k_step = jax.random.split(jax.random.split(sub, KEYS_PER_SPLIT)[d % KEYS_PER_SPLIT])
        return chain, sub, episode_key(k_act, ep), episode_key(k_step, ep)

    def body(c, _):
        live = ~c["done"]
        ep = jnp.minimum(c["ep"], n - 1)
        chain, sub, k_act, k_step = jax.vmap(decision_keys)(c["chain"], c["sub"], ep, c["acc"]["length"])
        action = act(k_act, c["obs"], c["state"], params)
        obs, state, reward, terminated, truncated, info = step(k_step, c["state"], action, params)
        a = c["acc"]
        ego = info["ego_speed"]
        speed_bin = jnp.clip((ego / SPEED_BIN).astype(jnp.int32), 0, SPEED_BINS - 1)
        acc = {
            "success": a["success"] | (live & info["success"]),
            "collision": a["collision"] | (live & info["collision"]),
            "failure": a["failure"] | (live & info["failure"]),
            "truncated": a["truncated"] | (live & truncated),
            "return": a["return"] + jnp.where(live, reward, 0.0),
            "length": a["length"] + live.astype(jnp.int32),
            "lateral": jnp.where(live, info["lateral_position"], a["lateral"]),
            "speed_sum": a["speed_sum"] + jnp.where(live, info["traffic_speed"], 0.0),
            "traffic_collision": a["traffic_collision"] | (live & info["traffic_collision"]),
            "ego_speed_sum": a["ego_speed_sum"] + jnp.where(live, ego, 0.0),
            "ego_slow": a["ego_slow"] + (live & (ego < params.traffic_speed_min)).astype(jnp.int32),
            "ego_hist": a["ego_hist"].at[jnp.arange(s), speed_bin].add(live.astype(jnp.int32)),
        }
        # A slot whose episode has ended steps on from where it ended until it is refilled: its
        # steps are counted nowhere (selecting the old state for it would cost more than them).
        return {
            **c,
            "obs": obs,
            "state": state,
            "chain": chain,
            "sub": sub,
            "done": c["done"] | terminated | truncated,
            "acc": acc,
        }, None

    chains = jnp.broadcast_to(k_run, (s,) + k_run.shape)  # every episode's key chain starts at k_run

    def refill(c):
        """Record the episodes that ended and start the next unplayed ones in their slots."""
        ended = c["done"] & (c["ep"] < n)
        out = jax.tree.map(lambda o, x: o.at[jnp.where(ended, c["ep"], n)].set(x, mode="drop"), c["out"], c["acc"])
        nxt = c["next"] + jnp.cumsum(ended) - 1
        start = ended & (nxt < count)
        ep = jnp.where(ended, jnp.where(start, nxt, n), c["ep"])
        obs, state = reset(jax.vmap(episode_key, in_axes=(None, 0))(k_reset, jnp.minimum(ep, n - 1)), params)
        begin = lambda new, old: jax.tree.map(
            lambda x, y: jnp.where(start.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), new, old
        )
        return {
            "obs": begin(obs, c["obs"]),
            "state": begin(state, c["state"]),
            "chain": begin(chains, c["chain"]),
            "sub": begin(chains, c["sub"]),
            "done": c["done"] & ~start,
            "ep": ep,
            "next": c["next"] + ended.sum(),
            "acc": begin(fresh(s), c["acc"]),
            "out": out,
        }

    rows = jnp.arange(s, dtype=jnp.int32)
    obs, state = reset(jax.vmap(episode_key, in_axes=(None, 0))(k_reset, rows), params)
    init = {
        "obs": obs,
        "state": state,
        "chain": chains,
        "sub": chains,
        "done": rows >= count,  # slots beyond count stay idle
        "ep": jnp.where(rows < count, rows, n),
        "next": jnp.int32(s),
        "acc": fresh(s),
        "out": fresh(n),
    }

    # max_steps is traced, so the loop length cannot be static: run chunks of CHUNK
    # decisions, then refill the slots whose episodes ended, until every slot is idle
    # (truncation guarantees that each episode ends).
    def chunk(c):
        c, _ = jax.lax.scan(body, c, None, length=CHUNK)
        return refill(c)

    final = jax.lax.while_loop(lambda c: ~jnp.all(c["done"]), chunk, init)["out"]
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
