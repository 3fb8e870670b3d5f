"""Sampling batches (uniform, ratio, prioritized) with n-step returns, and priority updates.

Every mode draws B indices from each pool (demos, agent data) and picks one of the two
per batch position, so all shapes are static and anything numeric (demo_share, gamma,
beta, alpha, eps) is traced: a sweep can vmap it.

uniform
    One pool of demos and valid agent transitions, each equally likely (the paper's
    Algorithm 1): position b is a demo with probability D / (D + A).
ratio
    A ``demo_share`` s of every batch from demos, the rest from agent data (the paper's
    Eq. 8, R2D3 style), uniform within each pool. Positions 0 .. n1 - 1 are demos with
    n1 = floor(s B) + Bernoulli(frac(s B)): the batch split is fixed up to one sample, and
    the expected demo fraction is exactly s (plain rounding would give 6/64 for s = 0.1).
    ``is_demo`` marks the demo positions (n1 = is_demo.sum(), n2 = B - n1).
prioritized
    Proportional PER over demos and agent data together (DQfD), each pool in its own sum
    tree of priority**alpha, with the demo priorities scaled by the one factor c that
    gives the demos a share s of the probability mass:

        P(i) = s p_i / S_demo      (demo i)      P(j) = (1 - s) p_j / S_agent      (agent j)

    i.e. proportional PER over the joint pool with demo priorities c p_i,
    c = s S_agent / ((1 - s) S_demo), preserving the priority order inside each pool. The
    batch is drawn stratified exactly like ``ratio`` (n1 demo positions, drawn by
    priority), which has these marginals and less variance than independent draws.
    Importance weights are those of that joint distribution, (M P(i))**-beta with M = D + A,
    divided by the batch maximum. The loss averages the demo and the agent part of a
    batch each on its own (Eq. 8, ``d3qn.split_mean``), so the weights correct for the
    priorities within each pool (fully at beta = 1) while the demo share ``s`` still sets
    how much each part counts. ``natural_demo_share(state)`` = S_demo / (S_demo + S_agent) is c = 1, plain
    DQfD (the eps_demo bonus alone sets how often demos come back); it is traced, so it
    can be passed as ``demo_share``.

``demo_limit`` (traced, ratio and uniform) restricts the demos to the first ``demo_limit``
transitions of the store (its first episodes): one store serves sweep members that
each see a different number of demonstration episodes.

In every mode an empty pool gives its share to the other (no agent data yet: all demos;
no demos: all agent data); sampling needs at least one transition in one pool.

n-step: the return sums gamma**j r_{t+j} for j < k, where k <= n_step stops at the end of
the episode and at the newest stored transition (so the newest transitions are usable
at once, with shorter returns); ``discount`` is gamma**k, or 0 if the episode
terminated within those k steps (a truncation bootstraps from the final observation),
and ``next_obs`` is the observation k steps after s_t.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxlc.replay.store import DemoStore, ReplayState, num_valid, slot_to_transition
from jaxlc.replay.sumtree import num_tree_leaves, tree_get, tree_sample, tree_set, tree_total

MODES = ("uniform", "ratio", "prioritized")


@struct.dataclass
class Batch:
    obs: jax.Array  # (B, H, W, K) uint8, s_t, oldest frame first
    action: jax.Array  # (B,) int32
    reward: jax.Array  # (B,) float32, sum_{j<k} gamma**j r_{t+j} (n-step return inside the episode)
    discount: jax.Array  # (B,) float32, gamma**k, or 0 if the episode terminated within the k steps
    next_obs: jax.Array  # (B, H, W, K) uint8, s_{t+k}
    steps: jax.Array  # (B,) int32, k in 1 .. n_step
    is_demo: jax.Array  # (B,) bool
    weight: jax.Array  # (B,) float32, importance weight (1 unless prioritized)
    env: jax.Array  # (B,) int32, agent transitions: environment (0 for demos)
    index: jax.Array  # (B,) int32, demo index, or the agent transition's absolute index
    teacher_action: jax.Array  # (B,) int32, demos: the demonstrated action; agent: the stored label (-1: none)
    reward_1: jax.Array | None = None  # (B,) float32, one-step reward (with one_step_too)
    discount_1: jax.Array | None = None  # (B,) float32, gamma or 0 if terminated at once
    next_obs_1: jax.Array | None = None  # (B, H, W, K) uint8, s_{t+1}


def _stack_index(newest: jax.Array, first: jax.Array, k: int) -> jax.Array:
    """(B,) newest frame and episode first frame -> (B, K) frame indices, oldest first."""
    return jnp.maximum(first[:, None], newest[:, None] - (k - 1) + jnp.arange(k)[None, :])


def _to_stacks(frames: jax.Array) -> jax.Array:
    """(B, K, H, W) uint8 -> (B, H, W, K): for K = 2 / 4, one uint16 / uint32 per pixel
    (K innermost bytes moved one by one is slow on CPU; see jaxlc.framestack)."""
    k = frames.shape[1]
    dtype = {2: jnp.uint16, 4: jnp.uint32}.get(k)
    if dtype is None:
        return jnp.moveaxis(frames, 1, -1)
    packed = frames[:, 0].astype(dtype)
    for i in range(1, k):
        packed = packed | (frames[:, i].astype(dtype) << dtype(8 * i))
    return jax.lax.bitcast_convert_type(packed, jnp.uint8)  # little-endian: byte 0 = oldest


def _n_step(fetch, available, n_step: int, gamma):
    """Discounted return over k <= n_step steps of one episode. fetch(j) -> (r, term, trunc)
    of transition t + j; available(j) -> whether it is stored."""
    ret = terminal = alive = steps = None
    scale = jnp.ones((), jnp.float32)
    for j in range(n_step):
        r, term, trunc = fetch(j)
        take = jnp.ones_like(term) if j == 0 else alive & available(j)
        ret = jnp.where(take, scale * r, 0.0) if j == 0 else ret + jnp.where(take, scale * r, 0.0)
        steps = take.astype(jnp.int32) if j == 0 else steps + take.astype(jnp.int32)
        terminal = take & term if j == 0 else terminal | (take & term)
        alive = take & ~(term | trunc)
        scale = scale * gamma
    discount = jnp.where(terminal, 0.0, jnp.power(gamma, steps.astype(jnp.float32)))
    return ret.astype(jnp.float32), discount.astype(jnp.float32), steps


def _pool_fields(arrays, at, available, base_newest, first, n_step, gamma, k, one_step_too):
    """Fields of one pool. at(j) -> index tuple of transition t + j in its arrays."""
    reward, terminated, truncated = arrays
    fetch = lambda j: (reward[at(j)], terminated[at(j)], truncated[at(j)])
    ret, discount, steps = _n_step(fetch, available, n_step, gamma)
    idx = [_stack_index(base_newest, first, k), _stack_index(base_newest + steps, first, k)]
    out = {"reward": ret, "discount": discount, "steps": steps}
    if one_step_too:
        r0, term0, _ = fetch(0)
        out["reward_1"] = r0.astype(jnp.float32)
        out["discount_1"] = jnp.where(term0, 0.0, gamma).astype(jnp.float32)
        idx.append(_stack_index(base_newest + 1, first, k))
    return out, jnp.concatenate(idx, axis=1)  # (B, 2K or 3K) frame indices


def gather(
    state: ReplayState,
    demos: DemoStore,
    is_demo: jax.Array,
    env: jax.Array,
    index: jax.Array,
    gamma=0.99,
    n_step: int = 1,
    one_step_too: bool = False,
) -> Batch:
    """The transitions named by (is_demo, env, index) (B,) each, as a Batch (weight 1).

    Agent entries: env and absolute transition index (valid ones only: see valid_mask);
    demo entries: the demo index (env ignored)."""
    cfg = state.config
    k, n, t_cap, f_cap = cfg.frame_stack, cfg.num_envs, cfg.transitions_per_env, cfg.frames_per_env
    if n_step < 1:
        raise ValueError(f"n_step must be a positive integer, got {n_step!r}")
    d = demos.size
    gamma = jnp.asarray(gamma, jnp.float32)
    is_demo = jnp.asarray(is_demo, jnp.bool_) if d else jnp.zeros(jnp.shape(is_demo), jnp.bool_)
    env = jnp.clip(jnp.asarray(env, jnp.int32), 0, n - 1)
    index = jnp.asarray(index, jnp.int32)

    t = jnp.maximum(index, 0)
    at_a = lambda j: (env, (t + j) % t_cap)
    s0 = t % t_cap
    fields, fidx = _pool_fields(
        (state.reward, state.terminated, state.truncated),
        at_a,
        lambda j: t + j < state.count,
        state.frame_idx[env, s0],
        state.first_idx[env, s0],
        n_step,
        gamma,
        k,
        one_step_too,
    )
    frames = state.frames[env[:, None], fidx % f_cap]  # (B, 2K or 3K, H, W)
    action = state.action[env, s0]
    teacher = state.teacher_action[env, s0]
    if d:
        i = jnp.clip(index, 0, d - 1)
        at_d = lambda j: (jnp.minimum(i + j, d - 1),)
        dfields, didx = _pool_fields(
            (demos.reward, demos.terminated, demos.truncated),
            at_d,
            lambda j: i + j < d,
            demos.frame_idx[i],
            demos.first_idx[i],
            n_step,
            gamma,
            k,
            one_step_too,
        )
        pick = lambda a, b: jnp.where(is_demo.reshape(is_demo.shape + (1,) * (a.ndim - 1)), a, b)
        fields = {name: pick(dfields[name], fields[name]) for name in fields}
        frames = pick(demos.frames[didx], frames)
        action = pick(demos.action[i], action)
        teacher = pick(demos.action[i], teacher)
    stacks = [_to_stacks(frames[:, j * k : (j + 1) * k]) for j in range(frames.shape[1] // k)]
    return Batch(
        obs=stacks[0],
        action=action,
        reward=fields["reward"],
        discount=fields["discount"],
        next_obs=stacks[1],
        steps=fields["steps"],
        is_demo=is_demo,
        weight=jnp.ones(is_demo.shape, jnp.float32),
        env=jnp.where(is_demo, 0, env),
        index=index,
        teacher_action=teacher,
        reward_1=fields.get("reward_1"),
        discount_1=fields.get("discount_1"),
        next_obs_1=stacks[2] if one_step_too else None,
    )


def _agent_from_rank(state: ReplayState, rank: jax.Array) -> tuple[jax.Array, jax.Array]:
    """rank (B,) in [0, A) over all valid agent transitions -> (env, absolute index)."""
    counts = state.count - state.valid_from  # (N,)
    ends = jnp.cumsum(counts)
    env = jnp.minimum(jnp.sum(rank[:, None] >= ends[None, :], axis=1), state.config.num_envs - 1)
    return env, state.valid_from[env] + rank - (ends[env] - counts[env])


def natural_demo_share(state: ReplayState) -> jax.Array:
    """() float32 the demos' share of the total priority mass (plain DQfD PER)."""
    s_d, s_a = tree_total(state.demo_tree), tree_total(state.agent_tree)
    return jnp.where(s_d + s_a > 0, s_d / jnp.maximum(s_d + s_a, 1e-30), 0.0)


def _check(state: ReplayState, demos: DemoStore, mode: str) -> None:
    cfg = state.config
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "prioritized" and not cfg.prioritized:
        raise ValueError("mode='prioritized' needs ReplayConfig.prioritized=True (the sum trees)")
    if demos.size != state.num_demos and (cfg.prioritized or mode == "prioritized"):
        raise ValueError(
            f"demo store has {demos.size} transitions but the replay state was initialised for "
            f"{state.num_demos}: pass the same DemoStore to init and sample"
        )
    if tuple(demos.frames.shape[1:]) != (cfg.obs_height, cfg.obs_width):
        raise ValueError(
            f"DemoStore.frames are {tuple(demos.frames.shape[1:])} but ReplayConfig.obs_height, obs_width = "
            f"({cfg.obs_height}, {cfg.obs_width})"
        )


def sample(
    key: jax.Array,
    state: ReplayState,
    demos: DemoStore,
    batch_size: int,
    mode: str = "uniform",
    demo_share=0.0,
    gamma=0.99,
    n_step: int = 1,
    beta=0.4,
    one_step_too: bool = False,
    demo_limit=None,
) -> Batch:
    """A batch of ``batch_size`` transitions (see the module docstring for the modes).

    Static: batch_size, mode, n_step, one_step_too. Traced: demo_share (ratio and
    prioritized), gamma, beta (prioritized), demo_limit (ratio and uniform; None = all
    demos). With one_step_too (n_step > 1, DQfD's
    combined loss) the batch also holds the one-step reward, discount and next_obs."""
    _check(state, demos, mode)
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if demo_limit is not None and mode == "prioritized":
        raise ValueError("demo_limit is for modes 'ratio' and 'uniform'; the prioritized sum tree holds every demo")
    b, d = batch_size, demos.size
    # d_use: demos this call may draw from (traced with demo_limit, else the static d)
    d_use = d if demo_limit is None else jnp.clip(jnp.asarray(demo_limit, jnp.int32), 0, d)
    t_cap = state.config.transitions_per_env
    k_pool, k_round, k_demo, k_agent = jax.random.split(key, 4)
    a = num_valid(state)
    weight = jnp.ones((b,), jnp.float32)
    if mode == "uniform":
        u = jax.random.randint(k_pool, (b,), 0, jnp.maximum(a + d_use, 1))
        is_demo = u < d_use
        demo_i = jnp.clip(u, 0, max(d - 1, 0))
        env, index = _agent_from_rank(state, jnp.clip(u - d_use, 0, jnp.maximum(a - 1, 0)))
    else:
        if mode == "ratio":
            demo_ok, agent_ok = jnp.asarray(d_use) > 0, a > 0
        else:
            s_d, s_a = tree_total(state.demo_tree), tree_total(state.agent_tree)
            demo_ok, agent_ok = (s_d > 0) & (d > 0), s_a > 0
        share = jnp.clip(jnp.asarray(demo_share, jnp.float32), 0.0, 1.0)
        share = jnp.where(agent_ok, jnp.where(demo_ok, share, 0.0), 1.0)
        x = share * b
        n1 = jnp.floor(x) + (jax.random.uniform(k_round) < x - jnp.floor(x))
        is_demo = jnp.arange(b) < n1
        if mode == "ratio":
            demo_i = jax.random.randint(k_demo, (b,), 0, jnp.maximum(d_use, 1))
            env, index = _agent_from_rank(state, jax.random.randint(k_agent, (b,), 0, jnp.maximum(a, 1)))
        else:
            demo_i = jnp.clip(tree_sample(state.demo_tree, jax.random.uniform(k_demo, (b,))), 0, max(d - 1, 0))
            leaf = tree_sample(state.agent_tree, jax.random.uniform(k_agent, (b,)))
            env = jnp.minimum(leaf // t_cap, state.config.num_envs - 1)
            index = slot_to_transition(state, leaf % t_cap)
            p_demo = share * tree_get(state.demo_tree, demo_i) / jnp.maximum(s_d, 1e-30)
            p_agent = (1.0 - share) * tree_get(state.agent_tree, leaf) / jnp.maximum(s_a, 1e-30)
            prob = jnp.maximum(jnp.where(is_demo, p_demo, p_agent), 1e-30)
            w = jnp.power((a + d).astype(jnp.float32) * prob, -jnp.asarray(beta, jnp.float32))
            weight = w / jnp.max(w)
    batch = gather(state, demos, is_demo, env, jnp.where(is_demo, demo_i, index), gamma, n_step, one_step_too)
    return batch.replace(weight=weight)


def update_priorities(
    state: ReplayState,
    is_demo: jax.Array,
    env: jax.Array,
    index: jax.Array,
    td_error: jax.Array,
    alpha=0.6,
    eps_agent=1e-3,
    eps_demo=1.0,
) -> ReplayState:
    """Set priority**alpha = (|td_error| + eps)**alpha of sampled transitions (B,) each,
    eps = eps_demo for demos and eps_agent otherwise (DQfD's bonus). Pass the batch's
    ``is_demo, env, index``. Agent transitions that were overwritten or became invalid
    since they were sampled are skipped (never revived); a repeated index keeps one of its
    values. alpha, eps_agent, eps_demo are traced."""
    cfg = state.config
    if not cfg.prioritized:
        raise ValueError("update_priorities needs ReplayConfig.prioritized=True (the sum trees)")
    is_demo = jnp.asarray(is_demo, jnp.bool_)
    env = jnp.asarray(env, jnp.int32)
    index = jnp.asarray(index, jnp.int32)
    eps = jnp.where(is_demo, jnp.asarray(eps_demo, jnp.float32), jnp.asarray(eps_agent, jnp.float32))
    prio = jnp.power(jnp.abs(td_error.astype(jnp.float32)) + eps, jnp.asarray(alpha, jnp.float32))
    env_c = jnp.clip(env, 0, cfg.num_envs - 1)
    agent_ok = ~is_demo & (env >= 0) & (env < cfg.num_envs) & (index >= state.valid_from[env_c]) & (index < state.count)
    demo_ok = is_demo & (index >= 0) & (index < state.num_demos)
    t_cap = cfg.transitions_per_env
    agent_tree = tree_set(state.agent_tree, env_c * t_cap + jnp.maximum(index, 0) % t_cap, prio, agent_ok)
    demo_tree = state.demo_tree
    if state.num_demos:
        demo_tree = tree_set(demo_tree, jnp.clip(index, 0, num_tree_leaves(state.num_demos) - 1), prio, demo_ok)
    new_max = jnp.max(jnp.where(agent_ok | demo_ok, prio, 0.0))
    return state.replace(
        agent_tree=agent_tree, demo_tree=demo_tree, max_priority=jnp.maximum(state.max_priority, new_max)
    )
