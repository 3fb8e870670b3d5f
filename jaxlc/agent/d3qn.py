"""D3QN: double DQN targets, a dueling network, and the paper's demo-aware loss (Eq. 8).

Pieces (all pure; jit at the call site):

* ``double_q_target`` - r + discount * Q_target(s', argmax_a Q_online(s', a)).
* ``D3QNConfig`` (static) - network, loss kind, twin networks, target updates, extras: the
  run config's [agent] section itself, with its defaults.
* ``D3QNHyper`` (traced, vmappable) - gamma, learning rate, epsilon schedule, margin...,
  built from the run config's [hyper] (``Config.hyper_params``), which holds its defaults.
* ``init`` / ``update`` - one gradient step on a batch; ``greedy`` / ``epsilon_greedy``.

Loss on a batch of n1 demonstration and n2 agent transitions (``batch.is_demo``), each
part averaged over its own count and then summed (the paper's Eq. 8; a part with no
samples contributes 0):

    L = mean_demo(td^2) + mean_agent(td^2)            (squared TD; Huber optional)
      + margin_weight * mean_demo(max_a [Q(s,a) + m [a != a_E]] - Q(s, a_E))  (DQfD, optional)
      + teacher_margin_weight * mean_labelled_agent(the same, a_E = teacher_action)
                                                       (``teacher_margin``, optional)
      + l2_weight * sum ||w||^2                        (optional)

With prioritised replay the TD terms are weighted by the importance weights. With
``twin=True`` two networks are trained, each one's target evaluated by the other's
target copy at its own greedy action (the paper's Eq. 3).

The teacher term is DAgger's idea in DQfD's loss: demonstrations label only the
demonstrator's states, so a learner that drifts into states no demo visits (a lane change
into a gap the demonstrator would refuse) gets no signal there but the rare collision.
A teacher that can be asked in any state (the scripted expert on the simulator state)
labels the agent's own transitions as they are collected, and the margin pulls the
learner's greedy action toward the teacher's there too.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxlc.actions import NUM_ACTIONS
from jaxlc.agent.networks import QNetwork

LOSSES = ("squared", "huber")
TARGET_UPDATES = ("period", "polyak")


@dataclasses.dataclass(frozen=True)
class D3QNConfig:
    """The Q-network and its update (static: a change recompiles)."""

    conv_features: tuple[int, ...] = (8, 16, 32)  # channels of the stride-2 3x3 convs (paper: 16, 32, 64)
    hidden: tuple[int, ...] = (128,)  # units of the dense layers after them (paper: 256, 128)
    dueling: bool = True  # value and advantage streams
    conv_impl: str = "auto"  # "xla", "im2col" or "auto" (the faster on this backend)
    loss: str = "squared"  # TD loss: "squared" or "huber"
    twin: bool = False  # two Q-networks (the paper's Eq. 3), each one's target evaluated by the other's target copy
    target_update: str = "period"  # "period" (a copy every target_period updates) or "polyak"
    target_period: int = 500  # updates between target-network copies
    max_grad_norm: float = 10.0  # the gradient's global norm is clipped to this
    # Not in a config file: the env's action count, and the method's choice of the margin
    # loss on teacher-labelled agent transitions (d3qn_dagger's sweep sets it).
    num_actions: int = dataclasses.field(default=NUM_ACTIONS, metadata={"config": False})
    teacher_margin: bool = dataclasses.field(default=False, metadata={"config": False})

    def validate(self) -> D3QNConfig:
        if self.loss not in LOSSES:
            raise ValueError(f"D3QNConfig.loss must be one of {LOSSES}, got {self.loss!r}")
        if self.target_update not in TARGET_UPDATES:
            raise ValueError(f"D3QNConfig.target_update must be one of {TARGET_UPDATES}, got {self.target_update!r}")
        if self.target_period < 1:
            raise ValueError(f"D3QNConfig.target_period must be >= 1, got {self.target_period}")
        if self.max_grad_norm <= 0:
            raise ValueError(f"D3QNConfig.max_grad_norm must be > 0, got {self.max_grad_norm}")
        return self

    def network(self) -> QNetwork:
        return QNetwork(self.num_actions, self.conv_features, self.hidden, self.dueling, self.conv_impl)


@struct.dataclass
class D3QNHyper:
    """Traced hyperparameters: one value per sweep member can be vmapped. The run config's
    [hyper] (``jaxlc.config.HyperSection``, field for field but the schedules, which it gives
    as fractions of the run and this as counts; a test keeps them equal). No defaults of its
    own: ``Config.hyper_params(**overrides)`` builds it (``load_config("paper")``'s: the paper's)."""

    gamma: jax.Array  # () discount
    learning_rate: jax.Array  # () initial Adam step size
    lr_decay_steps: jax.Array  # () updates over which it decays linearly ...
    lr_final_fraction: jax.Array  # () ... to this fraction of itself (1 = constant)
    epsilon_start: jax.Array  # ()
    epsilon_end: jax.Array  # ()
    epsilon_decay_steps: jax.Array  # () env steps of the linear epsilon schedule
    huber_delta: jax.Array  # () for loss = "huber"
    polyak_tau: jax.Array  # () for target_update = "polyak"
    margin: jax.Array  # () DQfD large margin
    margin_weight: jax.Array  # () 0 disables the large-margin loss
    l2_weight: jax.Array  # () 0 disables L2 regularisation (DQfD: 1e-5)
    teacher_margin_weight: jax.Array  # () the margin loss on teacher-labelled agent transitions (teacher_margin)


@struct.dataclass
class Batch:
    """What the loss reads. ``jaxlc.replay.Batch`` has these fields (and more), so a
    sampled replay batch goes into ``update`` as it is."""

    obs: jax.Array  # (B, H, W, K) uint8
    action: jax.Array  # (B,) int32
    reward: jax.Array  # (B,) float32, n-step discounted return within the episode
    discount: jax.Array  # (B,) float32, gamma^k, 0 if the episode terminated within the n steps
    next_obs: jax.Array  # (B, H, W, K) uint8
    is_demo: jax.Array  # (B,) bool
    weight: jax.Array  # (B,) float32 importance weights (1 without prioritised replay)
    teacher_action: jax.Array | None = None  # (B,) int32 a teacher's action for obs (-1: none); teacher_margin


@struct.dataclass
class TrainState:
    params: Any  # online network(s); with twin, a pair
    target_params: Any
    opt_state: Any
    step: jax.Array  # () int32, updates done


def _optimizer(config: D3QNConfig) -> optax.GradientTransformation:
    # The step size is applied in `update`, from traced hyperparameters.
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.scale_by_adam())


def init(key: jax.Array, config: D3QNConfig, obs_shape: tuple[int, int, int]) -> TrainState:
    net = config.network()
    dummy = jnp.zeros((1,) + tuple(obs_shape), jnp.uint8)
    if config.twin:
        k1, k2 = jax.random.split(key)
        params = (net.init(k1, dummy), net.init(k2, dummy))
    else:
        params = net.init(key, dummy)
    return TrainState(
        params=params, target_params=params, opt_state=_optimizer(config).init(params), step=jnp.zeros((), jnp.int32)
    )


def learning_rate(step: jax.Array, hyper: D3QNHyper) -> jax.Array:
    frac = jnp.clip(step / jnp.maximum(hyper.lr_decay_steps, 1.0), 0.0, 1.0)
    return hyper.learning_rate * (1.0 + (hyper.lr_final_fraction - 1.0) * frac)


def epsilon(env_step: jax.Array, hyper: D3QNHyper) -> jax.Array:
    """Linear epsilon schedule from epsilon_start to epsilon_end."""
    frac = jnp.clip(env_step / jnp.maximum(hyper.epsilon_decay_steps, 1.0), 0.0, 1.0)
    return hyper.epsilon_start + (hyper.epsilon_end - hyper.epsilon_start) * frac


def double_q_target(q_next_online: jax.Array, q_next_target: jax.Array, reward: jax.Array, discount: jax.Array):
    """r + discount * Q_target(s', argmax_a Q_online(s', a)) for (B, A) Q-values."""
    best = jnp.argmax(q_next_online, axis=-1)
    return reward + discount * jnp.take_along_axis(q_next_target, best[:, None], axis=-1)[:, 0]


def split_mean(values: jax.Array, is_demo: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Means of the demo part and of the agent part (0 for an empty part): Eq. 8."""
    demo = is_demo.astype(jnp.float32)
    agent = 1.0 - demo
    mean = lambda w: jnp.sum(w * values) / jnp.maximum(jnp.sum(w), 1.0)
    return mean(demo), mean(agent)


def large_margin(q: jax.Array, expert_action: jax.Array, margin: jax.Array) -> jax.Array:
    """DQfD's J_E: max_a [Q(s,a) + margin [a != a_E]] - Q(s, a_E), per sample (B,)."""
    penalty = margin * (1.0 - jax.nn.one_hot(expert_action, q.shape[-1]))
    return jnp.max(q + penalty, axis=-1) - jnp.take_along_axis(q, expert_action[:, None], axis=-1)[:, 0]


def _l2(params) -> jax.Array:
    return sum(
        jnp.sum(w**2)
        for path, w in jax.tree_util.tree_flatten_with_path(params)[0]
        if "kernel" in jax.tree_util.keystr(path)
    )


def _single_loss(params, online_next_params, target_next_params, batch: Batch, hyper: D3QNHyper, config: D3QNConfig):
    """Loss of one network; its target uses `online_next_params` for argmax, `target_next_params` to evaluate."""
    net = config.network()
    q = net.apply(params, batch.obs)
    q_taken = jnp.take_along_axis(q, batch.action[:, None], axis=-1)[:, 0]
    q_next_online = net.apply(online_next_params, batch.next_obs)
    q_next_target = net.apply(target_next_params, batch.next_obs)
    target = jax.lax.stop_gradient(double_q_target(q_next_online, q_next_target, batch.reward, batch.discount))
    td = target - q_taken
    if config.loss == "huber":
        per_sample = optax.huber_loss(td, delta=hyper.huber_delta)
    else:
        per_sample = td**2
    demo_td, agent_td = split_mean(batch.weight * per_sample, batch.is_demo)
    margin_demo, _ = split_mean(large_margin(q, batch.action, hyper.margin), batch.is_demo)
    loss = demo_td + agent_td + hyper.margin_weight * margin_demo + hyper.l2_weight * _l2(params)
    metrics = {"td_demo": demo_td, "td_agent": agent_td, "margin": margin_demo, "q_mean": jnp.mean(q_taken)}
    if config.teacher_margin:
        margin_teacher = teacher_margin(q, batch, hyper.margin)
        loss = loss + hyper.teacher_margin_weight * margin_teacher
        metrics["margin_teacher"] = margin_teacher
    return loss, (td, metrics | {"loss": loss})


def teacher_margin(q: jax.Array, batch: Batch, margin: jax.Array) -> jax.Array:
    """() mean large-margin loss toward ``batch.teacher_action`` over the labelled agent
    samples (demos have their own term; -1 = unlabelled); 0 when none is labelled."""
    if batch.teacher_action is None:
        raise ValueError("D3QNConfig.teacher_margin needs Batch.teacher_action (the replay buffer's labels)")
    labelled = (~batch.is_demo & (batch.teacher_action >= 0)).astype(jnp.float32)
    per_sample = large_margin(q, jnp.maximum(batch.teacher_action, 0), margin)
    return jnp.sum(labelled * per_sample) / jnp.maximum(jnp.sum(labelled), 1.0)


def loss_fn(params, target_params, batch: Batch, hyper: D3QNHyper, config: D3QNConfig):
    """Total loss and (td errors (B,), metrics). Twin: the two networks' losses summed."""
    if not config.twin:
        return _single_loss(params, params, target_params, batch, hyper, config)
    (p1, p2), (t1, t2) = params, target_params
    l1, (td1, m1) = _single_loss(p1, p1, t2, batch, hyper, config)
    l2, (td2, _) = _single_loss(p2, p2, t1, batch, hyper, config)
    return l1 + l2, (0.5 * (td1 + td2), m1 | {"loss": l1 + l2})


def update(state: TrainState, batch: Batch, hyper: D3QNHyper, config: D3QNConfig):
    """One gradient step; returns (state, td errors (B,) for priorities, metrics)."""
    grads, (td, metrics) = jax.grad(loss_fn, has_aux=True)(state.params, state.target_params, batch, hyper, config)
    updates, opt_state = _optimizer(config).update(grads, state.opt_state, state.params)
    lr = learning_rate(state.step, hyper)
    params = optax.apply_updates(state.params, jax.tree.map(lambda u: -lr * u, updates))
    step = state.step + 1
    if config.target_update == "polyak":
        target = optax.incremental_update(params, state.target_params, hyper.polyak_tau)
    else:
        copy = step % config.target_period == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), params, state.target_params)
    metrics = metrics | {"learning_rate": lr, "grad_norm": optax.tree.norm(grads)}
    return TrainState(params=params, target_params=target, opt_state=opt_state, step=step), td, metrics


def q_values(params, obs: jax.Array, config: D3QNConfig) -> jax.Array:
    """(..., A) Q-values; with twin networks, their mean."""
    net = config.network()
    if config.twin:
        return 0.5 * (net.apply(params[0], obs) + net.apply(params[1], obs))
    return net.apply(params, obs)


def greedy(params, obs: jax.Array, config: D3QNConfig) -> jax.Array:
    return jnp.argmax(q_values(params, obs, config), axis=-1).astype(jnp.int32)


def epsilon_greedy(key: jax.Array, params, obs: jax.Array, eps: jax.Array, config: D3QNConfig) -> jax.Array:
    """Greedy with probability 1 - eps, uniform otherwise; obs (B, H, W, K) -> (B,) int32."""
    k_explore, k_action = jax.random.split(key)
    greedy_a = greedy(params, obs, config)
    random_a = jax.random.randint(k_action, greedy_a.shape, 0, config.num_actions, dtype=jnp.int32)
    return jnp.where(jax.random.uniform(k_explore, greedy_a.shape) < eps, random_a, greedy_a)
