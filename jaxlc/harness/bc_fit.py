"""Behaviour cloning's training on the host: every seed in one jitted program
(``jaxlc.core.train_bc``), the held-out loss measured between chunks, each seed's best
network kept, and training stopped once none improves."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc.config import Config
from jaxlc.core import train_bc
from jaxlc.errors import RunError
from jaxlc.harness import progress
from jaxlc.harness.trained import bc_agent

_init = jax.jit(train_bc.init_members, static_argnames=("agent",))
_chunk = jax.jit(train_bc.train_chunk, static_argnames=("agent", "num_steps"))
_keep_better = jax.jit(train_bc.keep_better)
_held_out = jax.jit(train_bc.held_out, static_argnames=("agent",))


def held_out_episodes(num_episodes: int, fraction: float) -> np.ndarray:
    """(E,) bool: ``fraction`` of the episodes (at least one, for a fraction > 0), evenly
    spread over the set; none for 0."""
    k = max(1, int(num_episodes * fraction)) if fraction > 0 else 0
    i = np.arange(num_episodes)
    return (i + 1) * k // num_episodes > i * k // num_episodes


def _held_out_transitions(demos, fraction: float) -> np.ndarray:
    """(N,) bool: the transitions of the held-out episodes (``held_out_episodes``)."""
    if fraction == 0:
        return np.zeros(demos.num_transitions, bool)
    if demos.num_episodes < 2:
        raise RunError(
            f"bc.holdout = {fraction} needs at least 2 demonstration episodes to hold some out, "
            f"the run has {demos.num_episodes}; set bc.holdout=0 to train bc.max_steps steps on all of them"
        )
    return held_out_episodes(demos.num_episodes, fraction)[demos.episode_ids]


def train_bc_seeds(cfg: Config, demos) -> tuple:
    """BC networks for every seed, stacked (one vmapped program), and what their training
    did: ``{"steps", "stopped_early", "train_accuracy", "held_out_loss", "held_out_accuracy",
    "held_out_transitions"}`` (the accuracies and losses per seed; None without held-out episodes). Every ``bc.check_every`` steps the held-out episodes' cross-entropy is
    measured; each seed keeps its network of the lowest, and training stops once no seed has
    improved for ``bc.patience`` checks (or at ``bc.max_steps``)."""
    hyper, agent = cfg.bc_hyper(), bc_agent(cfg)
    # A chunk reads only the step size and batch size: one compiled chunk for any stopping rule.
    chunk_hyper = hyper.replace(max_steps=0, holdout=0.0, check_every=0, patience=0)
    hold = _held_out_transitions(demos, hyper.holdout)
    obs_all, acts_all = demos.observations(), np.asarray(demos.actions, np.int32)
    held_obs, held_acts = (jnp.asarray(obs_all[hold]), jnp.asarray(acts_all[hold])) if hold.any() else (None, None)
    if hold.any():  # a copy only when some are held out
        obs_all, acts_all = obs_all[~hold], acts_all[~hold]
    obs, acts = jnp.asarray(obs_all), jnp.asarray(acts_all)
    del obs_all  # the demonstrations' frames, stacked: the largest array here; keep one copy
    seed_keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(s), 1) for s in cfg.seeds])
    k_init, k_run = jax.vmap(jax.random.split, out_axes=1)(seed_keys)
    state = _init(k_init, obs, agent)
    n = len(cfg.seeds)
    best, best_loss, since = state.params, np.full(n, np.inf), np.zeros(n, int)
    held_acc, steps, chunk = np.full(n, np.nan), 0, 0
    bar = progress.bar(hyper.max_steps, 0, "step")
    while steps < hyper.max_steps:
        size = min(hyper.check_every, hyper.max_steps - steps)
        state, _, accs = _chunk(state, k_run, chunk, obs, acts, chunk_hyper, agent, size)
        accs.block_until_ready()  # the progress bar counts steps done, not dispatched
        steps, chunk = steps + size, chunk + 1
        if held_obs is not None:
            loss, acc = (np.asarray(x) for x in _held_out(state.params, held_obs, held_acts, agent))
            better = loss < best_loss
            best = _keep_better(jnp.asarray(better), state.params, best)
            best_loss, held_acc = np.where(better, loss, best_loss), np.where(better, acc, held_acc)
            since = np.where(better, 0, since + 1)
        if bar is not None:
            bar.update(size)
            if held_obs is not None:
                bar.set_postfix_str(f"held-out loss {', '.join(f'{v:.3f}' for v in best_loss)}")
        if held_obs is not None and (since >= hyper.patience).all():
            break
    if bar is not None:
        bar.close()
    params = best if held_obs is not None else state.params
    info = {
        "steps": steps,
        "stopped_early": steps < hyper.max_steps,
        "train_accuracy": np.asarray(accs[:, -100:].mean(axis=1)).tolist(),
        "held_out_loss": best_loss.tolist() if held_obs is not None else None,
        "held_out_accuracy": held_acc.tolist() if held_obs is not None else None,
        "held_out_transitions": int(hold.sum()),
    }
    return params, info
