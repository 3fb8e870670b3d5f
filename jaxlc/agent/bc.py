"""Behaviour cloning, the paper's imitation-learning baseline.

The same Q-network, its outputs read as logits and trained with cross-entropy on the
demonstrators' actions; the policy is the argmax. ``train_steps`` is one jittable
program (minibatches drawn uniformly from the demonstration arrays inside ``lax.scan``),
so it vmaps over seeds like the rest; the trainer calls it in chunks and stops when the
cross-entropy on held-out demonstration episodes (``held_out_loss``) stops falling.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxlc.agent.d3qn import D3QNConfig


@struct.dataclass
class BCHyper:
    """The behaviour-cloning baseline: a classifier of the demonstrated actions."""

    learning_rate: float = 1e-3  # Adam step size
    batch_size: int = struct.field(pytree_node=False, default=64)  # demonstrated decisions per gradient step
    max_steps: int = struct.field(
        pytree_node=False, default=7_500
    )  # gradient steps per seed (at most, with held-out episodes)
    # Fraction of the demonstration episodes held out (spread over the set) to stop on:
    # training ends when their cross-entropy has not fallen for `patience` checks, and each
    # seed keeps its network of the lowest. 0: none held out, max_steps steps on every episode
    # (the default: the speed-noise demonstrations' random speed labels keep the loss high,
    # and the greedy policy still improves after it stops falling).
    holdout: float = struct.field(pytree_node=False, default=0.0)
    check_every: int = struct.field(
        pytree_node=False, default=250
    )  # gradient steps between held-out checks (and progress reports)
    patience: int = struct.field(
        pytree_node=False, default=3
    )  # checks without a lower held-out loss before training stops


@struct.dataclass
class BCState:
    params: dict
    opt_state: optax.OptState


def _optimizer() -> optax.GradientTransformation:
    return optax.adam(1.0)  # the step size is traced: applied in train_steps


def bc_loss(params, obs: jax.Array, actions: jax.Array, config: D3QNConfig):
    """Mean cross-entropy of the demonstrators' actions, and accuracy."""
    logits = config.network().apply(params, obs)
    loss = optax.softmax_cross_entropy_with_integer_labels(logits, actions).mean()
    return loss, jnp.mean(jnp.argmax(logits, axis=-1) == actions)


def init_bc(key: jax.Array, obs: jax.Array, config: D3QNConfig) -> BCState:
    """A fresh network for (N, H, W, K) observations, and its Adam state."""
    params = config.network().init(key, obs[:1])
    return BCState(params=params, opt_state=_optimizer().init(params))


def train_steps(
    state: BCState,
    key: jax.Array,
    obs: jax.Array,
    actions: jax.Array,
    config: D3QNConfig,
    hyper: BCHyper,
    num_steps: int,
):
    """``num_steps`` Adam steps on minibatches of (N, H, W, K) uint8 observations and (N,)
    actions; returns (state, per-step losses (num_steps,), per-step accuracies (num_steps,))."""
    tx = _optimizer()

    def step(state, k):
        idx = jax.random.randint(k, (hyper.batch_size,), 0, obs.shape[0])
        (loss, acc), grads = jax.value_and_grad(bc_loss, has_aux=True)(state.params, obs[idx], actions[idx], config)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, jax.tree.map(lambda u: hyper.learning_rate * u, updates))
        return BCState(params=params, opt_state=opt_state), (loss, acc)

    state, (losses, accs) = jax.lax.scan(step, state, jax.random.split(key, num_steps))
    return state, losses, accs


def held_out_loss(params, obs: jax.Array, actions: jax.Array, config: D3QNConfig, batch: int = 512):
    """(cross-entropy, accuracy) over all of (M, H, W, K) held-out observations, ``batch`` at a time."""
    m = obs.shape[0]
    pad = -m % batch
    obs = jnp.concatenate([obs, jnp.zeros((pad, *obs.shape[1:]), obs.dtype)])
    acts = jnp.concatenate([actions, jnp.zeros((pad,), actions.dtype)])
    valid = jnp.arange(m + pad) < m

    def part(i):
        sl = lambda x: jax.lax.dynamic_slice_in_dim(x, i * batch, batch)
        logits = config.network().apply(params, sl(obs))
        ce = optax.softmax_cross_entropy_with_integer_labels(logits, sl(acts))
        right = jnp.argmax(logits, axis=-1) == sl(acts)
        return jnp.sum(jnp.where(sl(valid), ce, 0.0)), jnp.sum(sl(valid) & right)

    ce, right = jax.lax.map(part, jnp.arange((m + pad) // batch))
    return jnp.sum(ce) / m, jnp.sum(right) / m


def train_bc(key: jax.Array, obs: jax.Array, actions: jax.Array, config: D3QNConfig, hyper: BCHyper):
    """``hyper.max_steps`` steps from scratch, no held-out checks.

    Returns (params, per-step losses (max_steps,), per-step accuracies (max_steps,)).
    """
    k_init, k_run = jax.random.split(key)
    state, losses, accs = train_steps(init_bc(k_init, obs, config), k_run, obs, actions, config, hyper, hyper.max_steps)
    return state.params, losses, accs
