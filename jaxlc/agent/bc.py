"""Behaviour cloning, the paper's imitation-learning baseline.

The same Q-network, its outputs read as logits and trained with cross-entropy on the
demonstrators' actions; the policy is the argmax. ``train_bc`` is one jittable program
(minibatches drawn uniformly from the demonstration arrays inside ``lax.scan``), so it
vmaps over seeds like the rest.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxlc.agent.d3qn import D3QNConfig


@struct.dataclass
class BCHyper:
    """The run config's [bc] (``jaxlc.config.BCSection``, which gives the steps per env step
    of the run where this counts them; a test keeps the fields equal). No defaults of its
    own: ``Config.bc_hyper(**overrides)`` builds it."""

    learning_rate: jax.Array  # () Adam step size
    batch_size: int = struct.field(pytree_node=False)  # demonstrated decisions per gradient step
    num_steps: int = struct.field(pytree_node=False)  # gradient steps


def bc_loss(params, obs: jax.Array, actions: jax.Array, config: D3QNConfig):
    """Mean cross-entropy of the demonstrators' actions, and accuracy."""
    logits = config.network().apply(params, obs)
    loss = optax.softmax_cross_entropy_with_integer_labels(logits, actions).mean()
    return loss, jnp.mean(jnp.argmax(logits, axis=-1) == actions)


def train_bc(key: jax.Array, obs: jax.Array, actions: jax.Array, config: D3QNConfig, hyper: BCHyper):
    """Train from scratch on (N, H, W, K) uint8 observations and (N,) actions.

    Returns (params, per-step losses (num_steps,), per-step accuracies (num_steps,)).
    """
    k_init, k_run = jax.random.split(key)
    params = config.network().init(k_init, obs[:1])
    tx = optax.adam(1.0)  # the step size is traced: applied below
    opt_state = tx.init(params)

    def step(carry, k):
        params, opt_state = carry
        idx = jax.random.randint(k, (hyper.batch_size,), 0, obs.shape[0])
        (loss, acc), grads = jax.value_and_grad(bc_loss, has_aux=True)(params, obs[idx], actions[idx], config)
        updates, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, jax.tree.map(lambda u: hyper.learning_rate * u, updates))
        return (params, opt_state), (loss, acc)

    (params, _), (losses, accs) = jax.lax.scan(step, (params, opt_state), jax.random.split(k_run, hyper.num_steps))
    return params, losses, accs
