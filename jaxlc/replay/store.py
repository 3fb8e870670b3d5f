"""Agent and demonstration stores: each frame once, stacks rebuilt by index.

Agent store (circular, written by N environments at once). Each environment e owns a
*frame stream*: a ring of F frames holding, in order, its first frame(s), then at every
step the newest frame of the observation the step led to (the final observation when
the episode ended) and, when it ended, also the first frame of the next episode:

    stream:  r0 r0 r0 r0 | f1 f2 ... fL | r1 g1 g2 ... | r2 ...
             (init seeds K frames)        (r = a reset frame, f / g frames after steps)

Frame a (absolute, never wrapped) lives at slot a % F. Transitions live in a second ring
of T = capacity // N slots per environment; transition t (absolute) at slot t % T keeps
``frame_idx`` (absolute index of its observation's newest frame) and ``first_idx`` (its
episode's first frame). Its observation is the frames

    max(first_idx, frame_idx - K + 1 + k),  k = 0 .. K-1       (oldest first)

and its next observation the same ending at ``frame_idx + 1``: clamping at the
episode's first frame repeats it, exactly as the environment does after a reset, so a
stack never mixes episodes. A transition is valid while it is among the last T of its
environment *and* every frame it references is among the last F - 1 written (one slot
is a scratch slot: the reset frame is written every step, and only kept when an episode
ended, so ``add`` needs no branch). The oldest referenced frame increases with t, so the
valid transitions of an environment are always the range [valid_from[e], count).

Frame capacity defaults to ceil(1.1 T) + 8: episodes of L steps use L + 1 frames, so the
frame ring outlives the transition ring for episodes of 10 steps or more; with shorter
episodes the frame ring runs out first and the oldest transitions become invalid
earlier (correct, just fewer stored). ``add`` zeroes their priorities as they go.

Demo store: the frames of a ``jaxlc.demos.format.DemoSet`` (already "each frame once,
episode after episode"), with the same per-transition fields; never overwritten.

Absolute indices are int32: 2**31 frames per environment stream (about 2 billion steps
per environment) before they overflow.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc.replay.sumtree import num_tree_leaves, tree_from_leaves, tree_set


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    """Static sizes of the replay buffer. Changing any field recompiles."""

    capacity: int = 100_000  # agent transitions over all environments (T = capacity // num_envs each)
    num_envs: int = 1  # environments adding at once (N)
    obs_height: int = 45  # H
    obs_width: int = 80  # W
    frame_stack: int = 4  # K, frames per observation, oldest first
    frame_capacity: int | None = None  # F, frames per environment stream; None: ceil(1.1 T) + 8
    prioritized: bool = True  # keep sum trees (needed for mode="prioritized"; 8-16 bytes per transition)

    def __post_init__(self):
        self.validate()

    def validate(self) -> ReplayConfig:
        """Raise ValueError naming the first bad field."""
        for name in ("capacity", "num_envs", "obs_height", "obs_width", "frame_stack"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"ReplayConfig.{name} must be a positive integer, got {value!r}")
        if self.capacity < self.num_envs:
            raise ValueError(
                f"ReplayConfig.capacity={self.capacity} must be at least num_envs={self.num_envs} "
                f"(each environment keeps capacity // num_envs transitions)"
            )
        if self.frame_capacity is not None:
            f = self.frame_capacity
            if not isinstance(f, (int, np.integer)) or isinstance(f, bool) or f < self.frame_stack + 3:
                raise ValueError(
                    f"ReplayConfig.frame_capacity must be None or an integer >= frame_stack + 3 = "
                    f"{self.frame_stack + 3}, got {f!r}"
                )
        if not isinstance(self.prioritized, bool):
            raise ValueError(f"ReplayConfig.prioritized must be a bool, got {self.prioritized!r}")  # noqa: TRY004 - validate() reports every bad field as a ValueError
        return self

    @property
    def transitions_per_env(self) -> int:  # T
        return self.capacity // self.num_envs

    @property
    def frames_per_env(self) -> int:  # F
        if self.frame_capacity is not None:
            return int(self.frame_capacity)
        return math.ceil(1.1 * self.transitions_per_env) + 8

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        return (self.obs_height, self.obs_width, self.frame_stack)


@struct.dataclass
class ReplayState:
    """The agent store plus the priorities of agent and demo transitions.

    Sizes: N = num_envs, T = transitions_per_env, F = frames_per_env, P_a / P_d = powers
    of two >= N * T / the number of demo transitions (1 when not prioritized)."""

    frames: jax.Array  # (N, F, H, W) uint8, frame a of env e's stream at [e, a % F]
    frame_count: jax.Array  # (N,) int32, frames written to each stream (absolute index of the next)
    episode_first: jax.Array  # (N,) int32, absolute index of the first frame of each env's current episode
    action: jax.Array  # (N, T) int32, transition t of env e at [e, t % T]
    teacher_action: jax.Array  # (N, T) int32, a teacher's action for s_t (-1: none; see add)
    reward: jax.Array  # (N, T) float32
    terminated: jax.Array  # (N, T) bool
    truncated: jax.Array  # (N, T) bool
    frame_idx: jax.Array  # (N, T) int32, absolute index of the newest frame of s_t
    first_idx: jax.Array  # (N, T) int32, absolute index of s_t's episode's first frame
    count: jax.Array  # () int32, transitions added per env (all envs add together)
    valid_from: jax.Array  # (N,) int32, oldest valid transition of each env (valid: [valid_from, count))
    agent_tree: jax.Array  # (2 P_a,) float32 sum tree of priority**alpha, leaf e * T + t % T; 0 = invalid
    demo_tree: jax.Array  # (2 P_d,) float32 sum tree of demo priority**alpha, leaf = demo index
    max_priority: jax.Array  # () float32, largest priority**alpha set so far (new transitions get it)
    config: ReplayConfig = struct.field(pytree_node=False)
    num_demos: int = struct.field(pytree_node=False, default=0)  # D of the DemoStore it was made for


@struct.dataclass
class DemoStore:
    """Demonstrations on device, read only. D transitions, F_d frames (both may be 0)."""

    frames: jax.Array  # (F_d, H, W) uint8, episode after episode, each its lengths + 1 frames
    frame_idx: jax.Array  # (D,) int32, index into frames of the newest frame of s_t
    first_idx: jax.Array  # (D,) int32, index of its episode's first frame
    action: jax.Array  # (D,) int32
    reward: jax.Array  # (D,) float32
    terminated: jax.Array  # (D,) bool
    truncated: jax.Array  # (D,) bool

    @property
    def size(self) -> int:  # D (static)
        return int(self.action.shape[0])


def _check_obs(config: ReplayConfig, name: str, obs, lead: tuple[int, ...]) -> None:
    want = lead + config.obs_shape
    if tuple(obs.shape) != want or obs.dtype != jnp.uint8:
        raise ValueError(
            f"{name} must be uint8 of shape {want} (num_envs, obs_height, obs_width, frame_stack) "
            f"per ReplayConfig, got {obs.dtype} {tuple(obs.shape)}"
        )


def init(config: ReplayConfig, first_obs: jax.Array, demos: DemoStore | None = None) -> ReplayState:
    """An empty agent store whose streams start with ``first_obs`` (N, H, W, K) uint8.

    All K frames of each stack are written (K - 1 of them repeats of the reset frame for
    a fresh episode), so any observation, fresh or mid-episode, is rebuilt exactly.
    ``demos`` sizes the demo priority tree (every demo starts at priority 1, the initial
    maximum); pass the same store to ``sample``."""
    config.validate()
    n, t, f, k = config.num_envs, config.transitions_per_env, config.frames_per_env, config.frame_stack
    _check_obs(config, "first_obs", first_obs, (n,))
    h, w = config.obs_height, config.obs_width
    frames = jnp.zeros((n, f, h, w), jnp.uint8).at[:, :k].set(jnp.moveaxis(first_obs, -1, 1))
    d = 0 if demos is None else demos.size
    if config.prioritized:
        agent_tree = jnp.zeros((2 * num_tree_leaves(n * t),), jnp.float32)
        demo_tree = tree_from_leaves(jnp.ones((d,), jnp.float32))
    else:
        agent_tree = jnp.zeros((2,), jnp.float32)
        demo_tree = jnp.zeros((2,), jnp.float32)
    zeros = lambda dtype: jnp.zeros((n, t), dtype)
    return ReplayState(
        frames=frames,
        frame_count=jnp.full((n,), k, jnp.int32),
        episode_first=jnp.zeros((n,), jnp.int32),
        action=zeros(jnp.int32),
        teacher_action=jnp.full((n, t), -1, jnp.int32),
        reward=zeros(jnp.float32),
        terminated=zeros(jnp.bool_),
        truncated=zeros(jnp.bool_),
        frame_idx=zeros(jnp.int32),
        first_idx=zeros(jnp.int32),
        count=jnp.zeros((), jnp.int32),
        valid_from=jnp.zeros((n,), jnp.int32),
        agent_tree=agent_tree,
        demo_tree=demo_tree,
        max_priority=jnp.ones((), jnp.float32),
        config=config,
        num_demos=d,
    )


def add(
    state: ReplayState,
    action: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    final_obs: jax.Array,
    next_obs: jax.Array,
    teacher_action: jax.Array | None = None,
) -> ReplayState:
    """Store one step of all N environments, as a gymnax-style auto-reset step gives it.

    action, reward, terminated, truncated: (N,). ``final_obs``: (N, H, W, K) uint8,
    ``info["final_observation"]`` (where the step led, before any reset). ``next_obs``:
    (N, H, W, K) uint8, the observation ``step`` returned (the new episode's first where
    the episode ended). ``teacher_action``: (N,) int32, what a teacher (the scripted
    expert, on the simulator state) would have done in s_t, for a loss that imitates it
    on the agent's own states; None stores -1 (no label). s_t is the stream's current
    end, so it is not passed again. Only
    the newest frame of each is read: final_obs's where the episode ended, next_obs's
    where it goes on (the two agree there, up to the env's float rounding under jit).

    The new transitions get the maximum priority; transitions whose frames this add
    evicts (possible only with episodes shorter than about 10 steps) get priority 0."""
    cfg = state.config
    n, t_cap, f_cap, k = cfg.num_envs, cfg.transitions_per_env, cfg.frames_per_env, cfg.frame_stack
    _check_obs(cfg, "final_obs", final_obs, (n,))
    _check_obs(cfg, "next_obs", next_obs, (n,))
    if teacher_action is None:
        teacher_action = jnp.full((n,), -1, jnp.int32)
    fields = (
        ("action", action),
        ("teacher_action", teacher_action),
        ("reward", reward),
        ("terminated", terminated),
        ("truncated", truncated),
    )
    for name, arr in fields:
        if tuple(jnp.shape(arr)) != (n,):
            raise ValueError(f"{name} must have shape (num_envs,) = ({n},), got {tuple(jnp.shape(arr))}")
    terminated = jnp.asarray(terminated, jnp.bool_)
    truncated = jnp.asarray(truncated, jnp.bool_)
    done = terminated | truncated
    envs = jnp.arange(n)
    fc = state.frame_count
    count = state.count
    slot = count % t_cap

    # Frames: the newest frame of where the step led, then the reset frame into the next
    # slot (kept only when the episode ended; otherwise that slot is scratch). Where the
    # episode goes on, the frame is taken from next_obs, the stack the agent acts on next:
    # under jit the env's final_observation can differ from it by rounding (+-1 grey
    # level on a few pixels), and the stored s_{t+1} must be what the agent saw.
    newest = jnp.where(done[:, None, None], final_obs[..., -1], next_obs[..., -1])
    frames = state.frames.at[envs, fc % f_cap].set(newest)
    frames = frames.at[envs, (fc + 1) % f_cap].set(next_obs[..., -1])
    new_fc = fc + 1 + done.astype(jnp.int32)
    new_first = jnp.where(done, fc + 1, state.episode_first)

    put = lambda arr, value: arr.at[:, slot].set(value.astype(arr.dtype))
    frame_idx = put(state.frame_idx, fc - 1)
    first_idx = put(state.first_idx, state.episode_first)
    new_count = count + 1

    # Validity: the last T transitions whose oldest frame is among the last F - 1 written.
    # Two frames evicted per add invalidate at most K + 1 transitions (the oldest frame of
    # a transition never decreases with t), so K + 2 candidates per env suffice.
    lo = jnp.maximum(state.valid_from, new_count - t_cap)
    cand = lo[:, None] + jnp.arange(k + 2)[None, :]  # (N, K + 2)
    cslot = cand % t_cap
    oldest = jnp.maximum(first_idx[envs[:, None], cslot], frame_idx[envs[:, None], cslot] - k + 1)
    evicted = (cand < new_count) & (oldest < (new_fc - (f_cap - 1))[:, None])
    valid_from = lo + jnp.sum(evicted, axis=1, dtype=jnp.int32)

    agent_tree = state.agent_tree
    if cfg.prioritized:
        # One pass: the new transitions at the max priority, evicted ones at 0 (never the
        # same leaf: a new transition is valid since frame_capacity >= frame_stack + 3).
        leaf = jnp.concatenate([envs * t_cap + slot, (envs[:, None] * t_cap + cslot).ravel()])
        value = jnp.concatenate([jnp.full((n,), state.max_priority), jnp.zeros((evicted.size,), jnp.float32)])
        agent_tree = tree_set(agent_tree, leaf, value, jnp.concatenate([jnp.ones((n,), bool), evicted.ravel()]))

    return state.replace(
        frames=frames,
        frame_count=new_fc,
        episode_first=new_first,
        action=put(state.action, jnp.asarray(action)),
        teacher_action=put(state.teacher_action, jnp.asarray(teacher_action)),
        reward=put(state.reward, jnp.asarray(reward)),
        terminated=put(state.terminated, terminated),
        truncated=put(state.truncated, truncated),
        frame_idx=frame_idx,
        first_idx=first_idx,
        count=new_count,
        valid_from=valid_from,
        agent_tree=agent_tree,
    )


def slot_to_transition(state: ReplayState, slot: jax.Array) -> jax.Array:
    """Absolute index of the transition last written to ``slot`` (may be < 0: never written)."""
    t_cap = state.config.transitions_per_env
    return state.count - 1 - (state.count - 1 - slot) % t_cap


def valid_mask(state: ReplayState) -> jax.Array:
    """(N, T) bool: which agent slots hold a valid transition."""
    t = slot_to_transition(state, jnp.arange(state.config.transitions_per_env))[None, :]
    return (t >= state.valid_from[:, None]) & (t >= 0)


def num_valid(state: ReplayState) -> jax.Array:
    """() int32 valid agent transitions over all environments."""
    return jnp.sum(state.count - state.valid_from)


def demo_store_from(demos, config: ReplayConfig) -> DemoStore:
    """Device arrays of a ``DemoSet`` (or None / an empty set: an empty store, vanilla D3QN)."""
    h, w, k = config.obs_height, config.obs_width, config.frame_stack
    if demos is None or demos.num_transitions == 0:
        z = lambda dtype: jnp.zeros((0,), dtype)
        return DemoStore(
            frames=jnp.zeros((0, h, w), jnp.uint8),
            frame_idx=z(jnp.int32),
            first_idx=z(jnp.int32),
            action=z(jnp.int32),
            reward=z(jnp.float32),
            terminated=z(jnp.bool_),
            truncated=z(jnp.bool_),
        )
    if tuple(demos.frames.shape[1:]) != (h, w):
        raise ValueError(
            f"DemoSet.frames are {tuple(demos.frames.shape[1:])} but ReplayConfig.obs_height, obs_width = ({h}, {w})"
        )
    recorded_k = demos.metadata.get("frame_stack")
    if recorded_k is not None and int(recorded_k) != k:
        raise ValueError(f"DemoSet metadata.frame_stack = {recorded_k} but ReplayConfig.frame_stack = {k}")
    first = demos.frame_offsets[demos.episode_ids]
    newest = first + demos.step_in_episode
    if np.any(newest + 1 >= demos.frames.shape[0]) or demos.frames.shape[0] >= 2**31:
        raise ValueError("DemoSet.frames is too short for its lengths (or too long for int32 indices)")
    return DemoStore(
        frames=jnp.asarray(demos.frames, jnp.uint8),
        frame_idx=jnp.asarray(newest, jnp.int32),
        first_idx=jnp.asarray(first, jnp.int32),
        action=jnp.asarray(demos.actions, jnp.int32),
        reward=jnp.asarray(demos.rewards, jnp.float32),
        terminated=jnp.asarray(demos.terminated, jnp.bool_),
        truncated=jnp.asarray(demos.truncated, jnp.bool_),
    )


def bytes_per_transition(config: ReplayConfig) -> float:
    """Bytes of the agent store (frames, fields, priorities) per stored transition."""
    first = jax.ShapeDtypeStruct((config.num_envs,) + config.obs_shape, jnp.uint8)
    shapes = jax.eval_shape(lambda o: init(config, o), first)
    total = sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree.leaves(shapes))
    return total / (config.num_envs * config.transitions_per_env)
