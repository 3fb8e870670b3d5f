"""Behaviour cloning, the compiled part: every seed's network trained at once (vmapped).

The losses and one seed's steps are ``jaxlc.agent.bc``'s; here they are stacked over
seeds, so that one program trains them all. The host side (``jaxlc.harness.bc_fit``)
jits these, measures the held-out loss between chunks and keeps each seed's best.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc.agent import bc
from jaxlc.agent.d3qn import D3QNConfig


def init_members(keys: jax.Array, obs: jax.Array, agent: D3QNConfig) -> bc.BCState:
    """One fresh network and optimiser per key (stacked)."""
    return jax.vmap(lambda k: bc.init_bc(k, obs, agent))(keys)


def train_chunk(
    state: bc.BCState,
    keys: jax.Array,
    chunk: jax.Array,
    obs: jax.Array,
    actions: jax.Array,
    hyper: bc.BCHyper,
    agent: D3QNConfig,
    num_steps: int,
):
    """``num_steps`` steps of every seed; chunk i draws its minibatches from fold_in(key, i)."""
    train = lambda s, k: bc.train_steps(s, jax.random.fold_in(k, chunk), obs, actions, agent, hyper, num_steps)
    return jax.vmap(train)(state, keys)


def keep_better(better: jax.Array, new, old):
    """Per seed (leading axis), ``new`` where ``better`` else ``old``."""
    pick = lambda a, b: jnp.where(better.reshape(better.shape + (1,) * (a.ndim - 1)), a, b)
    return jax.tree.map(pick, new, old)


def held_out(params, obs: jax.Array, actions: jax.Array, agent: D3QNConfig):
    """Every seed's cross-entropy and accuracy on the held-out transitions."""
    return jax.vmap(lambda p: bc.held_out_loss(p, obs, actions, agent))(params)
