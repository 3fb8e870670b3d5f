"""D3QN training, the compiled part: one sweep member's step, and the members vmapped.

A *member* is one (method, seed) of D3QN training: its own environments, replay
buffer, networks, optimiser and key. Everything a member needs that may differ between
members (demo share, learning rate, epsilon schedule...) is in ``MemberHyper``
(traced), so a whole sweep is ``jax.vmap`` over stacked members: the vanilla D3QN is
the same program with demo_share = 0. Static sizes are in ``Program``.

Per vector step (``train_step``, all of a member's ``num_envs`` environments at once):

    action = epsilon-greedy(Q(obs))                 epsilon decays with the env steps
    obs, ... = env.step(...)                        auto-reset; final_observation kept
    replay.add(...)                                 with the teacher's label of s_t (teacher_margin)
    updates_per_step x: batch = replay.sample(...); d3qn.update(...); priorities

``train_chunk`` runs ``chunk_steps`` of these in a ``lax.scan`` and returns the state
and, per step and environment, what is needed to log every finished episode (no host
round trip inside a chunk). ``make_train`` is the whole training of a sweep as one
function, PureJaxRL-style: ``jax.jit(make_train(program, ...))(keys, hyper, env_params,
demos)``. Nothing here is jitted and nothing reads a config file: the host side
(``jaxlc.harness``) builds ``Program`` and ``MemberHyper`` from the run's config, jits
these functions and runs them chunk by chunk between checkpoints.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc import replay
from jaxlc.agent import d3qn
from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EnvState


@dataclasses.dataclass(frozen=True)
class Program:
    """Static sizes and choices (hashable: a jit static argument)."""

    env: LaneChangeEnv
    agent: d3qn.D3QNConfig
    replay: replay.ReplayConfig
    batch_size: int
    mode: str  # "prioritized" (sum trees in the buffer), or "uniform" / "ratio" (MemberHyper.pool_share picks)
    n_step: int
    updates_per_step: int
    chunk_steps: int  # vector steps per train_chunk

    @property
    def num_envs(self) -> int:
        return self.replay.num_envs


@struct.dataclass
class MemberHyper:
    """Traced per member: vmap over a stack of these."""

    d3qn: d3qn.D3QNHyper
    demo_share: jax.Array  # () fraction of each batch from demos (0: vanilla D3QN)
    pool_share: jax.Array  # () bool, demo share = the demos' fraction of the pool (uniform sampling)
    demo_limit: jax.Array  # () int32, demos this member may sample: the store's first ones
    alpha: jax.Array  # () priority exponent (prioritized)
    beta: jax.Array  # () importance-weight exponent (prioritized)
    eps_agent: jax.Array  # () priority bonus of agent transitions
    eps_demo: jax.Array  # () priority bonus of demos
    teacher: ExpertParams  # the scripted expert that labels agent transitions (read with agent.teacher_margin)


@struct.dataclass
class MemberState:
    agent: d3qn.TrainState
    buffer: replay.ReplayState
    env_state: EnvState  # batched over the member's N environments
    obs: jax.Array  # (N, H, W, K) uint8, what the agent acts on next
    key: jax.Array  # (2,) uint32
    env_steps: jax.Array  # () int32 transitions collected (all N environments)
    ep_return: jax.Array  # (N,) float32 return so far of each running episode
    ep_length: jax.Array  # (N,) int32 decisions so far


@struct.dataclass
class StepLog:
    """What one vector step reports; stacked (chunk_steps, ...) by train_chunk."""

    done: jax.Array  # (N,) bool, an episode ended at this step
    episode_return: jax.Array  # (N,) float32, its return (where done)
    lateral_position: jax.Array  # (N,) m at its end
    collision: jax.Array  # (N,) bool
    success: jax.Array  # (N,) bool
    length: jax.Array  # (N,) int32 decisions
    env_steps: jax.Array  # () int32, the member's transitions after this step
    loss: jax.Array  # () float32 mean loss of this step's updates (nan without updates)
    q_mean: jax.Array  # () float32 mean Q(s, a) of the sampled actions (nan without updates)
    epsilon: jax.Array  # () float32
    td_error: jax.Array  # () float32 mean |TD error| over the batches (nan without updates)
    learning_rate: jax.Array  # () float32 Adam step size of the updates (nan without updates)
    grad_norm: jax.Array  # () float32 global gradient norm before clipping (nan without updates)


# The StepLog fields that are means over a step's updates (d3qn.update's metrics, and td_error).
UPDATE_METRICS = ("loss", "q_mean", "td_error", "learning_rate", "grad_norm")


def init_member(key: jax.Array, program: Program, env_params: EnvParams, demos: replay.DemoStore) -> MemberState:
    """A fresh member: networks from ``key``, its environments reset, an empty buffer."""
    k_net, k_env, k_run = jax.random.split(key, 3)
    n = program.num_envs
    obs, env_state = jax.vmap(program.env.reset, in_axes=(0, None))(jax.random.split(k_env, n), env_params)
    return MemberState(
        agent=d3qn.init(k_net, program.agent, program.env.observation_shape),
        buffer=replay.init(program.replay, obs, demos),
        env_state=env_state,
        obs=obs,
        key=k_run,
        env_steps=jnp.zeros((), jnp.int32),
        ep_return=jnp.zeros((n,), jnp.float32),
        ep_length=jnp.zeros((n,), jnp.int32),
    )


def _sample_share(state: MemberState, hyper: MemberHyper, demos: replay.DemoStore) -> jax.Array:
    # Uniform over demos + agent data is the ratio sampler at the pool's demo fraction;
    # writing it that way lets vanilla members (demo_share 0) leave the demos out, and lets
    # uniform and ratio members share one vmapped program.
    d = jnp.minimum(hyper.demo_limit, demos.size).astype(jnp.float32)
    pool = d / jnp.maximum(d + replay.num_valid(state.buffer).astype(jnp.float32), 1.0)
    return jnp.where(hyper.pool_share, jnp.where(hyper.demo_share > 0, pool, 0.0), hyper.demo_share)


def sample_batch(
    state: MemberState, hyper: MemberHyper, program: Program, demos: replay.DemoStore, key: jax.Array
) -> replay.Batch:
    """One batch of ``program.batch_size`` transitions for the member's next update."""
    prioritized = program.mode == "prioritized"
    return replay.sample(
        key,
        state.buffer,
        demos,
        program.batch_size,
        "prioritized" if prioritized else "ratio",
        _sample_share(state, hyper, demos),
        hyper.d3qn.gamma,
        program.n_step,
        hyper.beta,
        demo_limit=None if prioritized else hyper.demo_limit,
    )


def _learn(state: MemberState, hyper: MemberHyper, program: Program, demos: replay.DemoStore, key: jax.Array):
    batch = sample_batch(state, hyper, program, demos, key)
    agent, td, metrics = d3qn.update(state.agent, batch, hyper.d3qn, program.agent)
    buffer = state.buffer
    if program.mode == "prioritized":
        buffer = replay.update_priorities(
            buffer, batch.is_demo, batch.env, batch.index, td, hyper.alpha, hyper.eps_agent, hyper.eps_demo
        )
    return state.replace(agent=agent, buffer=buffer), metrics | {"td_error": jnp.mean(jnp.abs(td))}


def train_step(
    state: MemberState,
    hyper: MemberHyper,
    env_params: EnvParams,
    demos: replay.DemoStore,
    program: Program,
    learn: bool,
) -> tuple[MemberState, StepLog]:
    """One vector step: act, step the environments, store; then (if learn) update."""
    n = program.num_envs
    key, k_act, k_env, k_learn = jax.random.split(state.key, 4)
    eps = d3qn.epsilon(state.env_steps.astype(jnp.float32), hyper.d3qn)
    action = d3qn.epsilon_greedy(k_act, state.agent.params, state.obs, eps, program.agent)
    teacher_action = None
    if program.agent.teacher_margin:  # what the expert would do in s_t (exact state, deterministic)
        label = lambda s: expert_action(s, program.env.config, hyper.teacher)
        teacher_action = jax.vmap(label)(state.env_state)
    obs, env_state, reward, terminated, truncated, info = jax.vmap(program.env.step, in_axes=(0, 0, 0, None))(
        jax.random.split(k_env, n), state.env_state, action, env_params
    )
    buffer = replay.add(
        state.buffer, action, reward, terminated, truncated, info["final_observation"], obs, teacher_action
    )
    done = terminated | truncated
    ep_return = state.ep_return + reward
    ep_length = state.ep_length + 1
    env_steps = state.env_steps + n
    state = state.replace(
        buffer=buffer,
        env_state=env_state,
        obs=obs,
        key=key,
        env_steps=env_steps,
        ep_return=jnp.where(done, 0.0, ep_return),
        ep_length=jnp.where(done, 0, ep_length),
    )
    means = dict.fromkeys(UPDATE_METRICS, jnp.full((), jnp.nan, jnp.float32))
    if learn:
        per_update = []
        for k in jax.random.split(k_learn, program.updates_per_step):
            state, metrics = _learn(state, hyper, program, demos, k)
            per_update.append(metrics)
        means = {
            name: jnp.mean(jnp.stack([m[name] for m in per_update])).astype(jnp.float32) for name in UPDATE_METRICS
        }
    log = StepLog(
        done=done,
        episode_return=ep_return,
        lateral_position=info["lateral_position"],
        collision=info["collision"],
        success=info["success"],
        length=ep_length,
        env_steps=env_steps,
        epsilon=eps,
        **means,
    )
    return state, log


def pretrain(
    state: MemberState, hyper: MemberHyper, demos: replay.DemoStore, program: Program, num_updates: int
) -> tuple[MemberState, jax.Array]:
    """DQfD's pre-training: ``num_updates`` updates before the member's first env step, every
    batch from the demonstrations (the buffer is still empty, so the sampler draws demos
    only); returns the state and each update's loss (num_updates,)."""

    def body(s, _):
        key, k = jax.random.split(s.key)
        s, metrics = _learn(s.replace(key=key), hyper, program, demos, k)
        return s, metrics["loss"]

    return jax.lax.scan(body, state, None, length=num_updates)


def train_chunk(
    state: MemberState,
    hyper: MemberHyper,
    env_params: EnvParams,
    demos: replay.DemoStore,
    program: Program,
    learn: bool = True,
    num_steps: int | None = None,
) -> tuple[MemberState, StepLog]:
    """``num_steps`` (default ``program.chunk_steps``) vector steps in one lax.scan."""
    steps = program.chunk_steps if num_steps is None else num_steps
    body = lambda s, _: train_step(s, hyper, env_params, demos, program, learn)
    return jax.lax.scan(body, state, None, length=steps)


# The sweep: members stacked along a leading axis, vmapped (the harness jits these).


def init_members(keys: jax.Array, env_params: EnvParams, demos: replay.DemoStore, program: Program) -> MemberState:
    """Fresh members, one per key (stacked)."""
    return jax.vmap(lambda k: init_member(k, program, env_params, demos))(keys)


def run_members(
    state: MemberState,
    hyper: MemberHyper,
    env_params: EnvParams,
    demos: replay.DemoStore,
    program: Program,
    learn: bool,
    num_steps: int,
) -> tuple[MemberState, StepLog]:
    """``num_steps`` vector steps of every member."""
    return jax.vmap(lambda s, h: train_chunk(s, h, env_params, demos, program, learn, num_steps))(state, hyper)


def pretrain_members(
    state: MemberState,
    hyper: MemberHyper,
    demos: replay.DemoStore,
    program: Program,
    num_updates: int,
    members: tuple[int, ...],
) -> tuple[MemberState, jax.Array]:
    """``num_updates`` pre-training updates (``pretrain``) of the stacked members at the
    indices ``members``, the others unchanged; returns the state and the losses
    (len(members), num_updates)."""
    idx = np.asarray(members)
    pick = lambda tree: jax.tree.map(lambda x: x[idx], tree)
    trained, losses = jax.vmap(lambda s, h: pretrain(s, h, demos, program, num_updates))(pick(state), pick(hyper))
    return jax.tree.map(lambda x, y: x.at[idx].set(y), state, trained), losses


def make_train(
    program: Program,
    num_chunks: int,
    warmup_steps: int = 0,
    pretrain_updates: int = 0,
    pretrained: tuple[int, ...] = (),
):
    """The whole training of a sweep as one function, ``train(keys, hyper, env_params, demos)
    -> (state, logs)``: fresh members from ``keys``, ``pretrain_updates`` updates on the demos
    for the members at the indices ``pretrained``, ``warmup_steps`` steps without updates,
    then ``num_chunks`` chunks with updates. ``logs`` is the chunks' StepLog stacked
    (num_chunks, members, chunk_steps, ...); the warm-up's episodes are not in it."""

    def train(keys, hyper: MemberHyper, env_params: EnvParams, demos: replay.DemoStore):
        state = init_members(keys, env_params, demos, program)
        if pretrain_updates and pretrained:
            state, _ = pretrain_members(state, hyper, demos, program, pretrain_updates, pretrained)
        if warmup_steps:
            state, _ = run_members(state, hyper, env_params, demos, program, False, warmup_steps)
        chunk = lambda s, _: run_members(s, hyper, env_params, demos, program, True, program.chunk_steps)
        return jax.lax.scan(chunk, state, None, length=num_chunks)

    return train
