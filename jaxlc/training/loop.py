"""The training itself: BC's seeds in one vmapped program, and the D3QN sweep's host loop.

Host loop: the compiled sweep runs ``train.chunk_steps`` vector steps per call; after
each chunk the episodes that ended are logged, the progress bar moves, and every
``train.checkpoint_every`` chunks the metrics CSV and then an orbax checkpoint are
written (in that order, so a resumed run keeps the CSV rows up to its checkpoint's
env steps and recomputes the rest exactly). Nothing is left on the host that a resume
could not rebuild.
"""

from __future__ import annotations

import collections
import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc.agent import bc as bc_lib
from jaxlc.config import Config, to_dict
from jaxlc.errors import NonFiniteError, RunError
from jaxlc.training import hosts
from jaxlc.training.checkpoint import CheckpointError, Checkpoints
from jaxlc.training.learning_log import LearningLog
from jaxlc.training.metrics import episode_rows, read_csv, write_csv
from jaxlc.training.rundir import check_unchanged
from jaxlc.training.sweep import build_sweep
from jaxlc.training.trained import arms, bc_agent


@functools.partial(jax.jit, static_argnames=("agent",))
def _init_bc_members(keys, obs, agent):
    return jax.vmap(lambda k: bc_lib.init_bc(k, obs, agent))(keys)


@functools.partial(jax.jit, static_argnames=("agent", "num_steps"))
def _bc_chunk(state, keys, chunk, obs, actions, hyper: bc_lib.BCHyper, agent, num_steps: int):
    """``num_steps`` steps of every seed; chunk i draws its minibatches from fold_in(key, i)."""
    train = lambda s, k: bc_lib.train_steps(s, jax.random.fold_in(k, chunk), obs, actions, agent, hyper, num_steps)
    return jax.vmap(train)(state, keys)


@jax.jit
def _keep_better(better, new, old):
    """Per seed (leading axis), ``new`` where ``better`` else ``old``."""
    pick = lambda a, b: jnp.where(better.reshape(better.shape + (1,) * (a.ndim - 1)), a, b)
    return jax.tree.map(pick, new, old)


@functools.partial(jax.jit, static_argnames=("agent",))
def _bc_held_out(params, obs, actions, agent):
    return jax.vmap(lambda p: bc_lib.held_out_loss(p, obs, actions, agent))(params)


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
    state = _init_bc_members(k_init, obs, agent)
    n = len(cfg.seeds)
    best, best_loss, since = state.params, np.full(n, np.inf), np.zeros(n, int)
    held_acc, steps, chunk = np.full(n, np.nan), 0, 0
    bar = _progress(hyper.max_steps, 0, "step") if hosts.is_primary() else None
    while steps < hyper.max_steps:
        size = min(hyper.check_every, hyper.max_steps - steps)
        state, _, accs = _bc_chunk(state, k_run, chunk, obs, acts, chunk_hyper, agent, size)
        accs.block_until_ready()  # the progress bar counts steps done, not dispatched
        steps, chunk = steps + size, chunk + 1
        if held_obs is not None:
            loss, acc = (np.asarray(x) for x in _bc_held_out(state.params, held_obs, held_acts, agent))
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


def _progress(total: int, initial: int, unit: str = "chunk"):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency; stay usable without it
        return None
    return tqdm(total=total, initial=initial, unit=unit, dynamic_ncols=True, file=sys.stdout)


def _pretrain(sweep, state):
    """train.pretrain_updates updates of the demo-sampling members on the demonstrations
    alone, in pieces of a chunk's updates (progress between them)."""
    cfg, members = sweep.cfg, sweep.pretrained_members
    total, piece = cfg.train.pretrain_updates, cfg.train.chunk_steps * cfg.train.updates_per_step
    hosts.say(f"pre-training {len(members)} members on the demonstrations alone: {total} updates each")
    bar = _progress(total, 0, unit="update") if hosts.is_primary() else None
    first = last = None
    t0 = time.time()
    for done in range(0, total, piece):
        state, losses = sweep.pretrain(state, min(piece, total - done))
        losses = hosts.to_host(losses)
        bad = ~np.isfinite(losses)
        if bad.any():
            row, update = np.argwhere(bad)[0]
            method, seed = sweep.members[members[row]]
            raise NonFiniteError(
                f"non-finite loss for {method} seed {seed} at pre-training update {done + update + 1} of {total}, "
                "before the first env step (no checkpoint yet)"
            )
        first = losses[:, 0] if first is None else first
        last = losses[:, -1]
        if bar is not None:
            bar.set_postfix_str(f"loss {np.mean(last):.3f}", refresh=False)
            bar.update(losses.shape[1])
    if bar is not None:
        bar.close()
    hosts.say(
        f"pre-training loss, mean over members: {np.mean(first):.3f} at the first update, {np.mean(last):.3f} "
        f"at the last ({time.time() - t0:.1f} s)"
    )
    return state


def _recent_outcomes(method: str, rows: list[dict]) -> str:
    """The progress bar's summary of a method's recent training episodes; "no episode yet"
    until one has ended (rather than means of nothing)."""
    if not rows:
        return f"{method}: no episode yet"
    mean = lambda key: np.mean([r[key] for r in rows])
    return f"{method}: R {mean('return'):.2f} succ {mean('success'):.2f} coll {mean('collision'):.2f}"


def train_sweep(cfg: Config, run_dir: str, demos, resume: bool, variants=None):
    """Train every D3QN member (of cfg's methods, or of the ablation ``variants``);
    returns (sweep, final state, rows, seconds)."""
    try:
        sweep = build_sweep(cfg, demos, variants)
    except ValueError as err:  # e.g. members that cannot be split over the processes
        raise RunError(str(err)) from None
    ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"), keep=cfg.train.keep_checkpoints)
    csv_path = os.path.join(run_dir, "train_metrics.csv")
    state = sweep.init()
    chunk_done, rows, elapsed = 0, [], 0.0
    learning = LearningLog(run_dir, sweep.members, write=hosts.is_primary())
    try:
        # A changed config is refused from a checkpoint's meta, before its state is read.
        unchanged = lambda meta: check_unchanged(cfg, meta["config"], run_dir)
        restored = ckpts.restore_latest(state, set_aside=True, check=unchanged) if resume else None
    except CheckpointError as err:
        raise RunError(f"--resume {run_dir}: {err}") from None
    if restored is not None:
        chunk_done, state, meta = restored
        env_steps = int(meta["env_steps"])
        rows = [r for r in read_csv(csv_path) if r["env_steps"] <= env_steps] if os.path.exists(csv_path) else []
        learning.resume(env_steps)
        elapsed = float(meta["seconds"])
        hosts.say(
            f"resumed from checkpoint {chunk_done} ({env_steps} env steps per member, {len(rows)} episodes logged)"
        )
    episodes = {}
    for r in rows:
        key = (r["method"], r["seed"])
        episodes[key] = max(episodes.get(key, 0), r["episode"])

    def checkpoint(done: int):
        nonlocal elapsed
        t0 = time.time()
        if hosts.is_primary():
            write_csv(csv_path, rows)
        learning.save()
        env_steps = int(hosts.to_host(state.env_steps)[0])
        ckpts.save(done, state, {"env_steps": env_steps, "seconds": elapsed, "chunks": done, "config": to_dict(cfg)})
        elapsed += time.time() - t0  # the sweep's time counts its checkpoints

    members = sweep.members
    t, n_chunks = cfg.train, cfg.num_chunks
    hosts.say(
        f"D3QN sweep on {sweep.num_devices} device(s): {len(members)} members ({', '.join(f'{m}/{s}' for m, s in members)}), {t.num_envs} envs each, "
        f"{n_chunks} chunks of {t.chunk_steps} steps after {cfg.warmup_steps} warm-up steps; "
        f"{n_chunks * t.chunk_steps * t.updates_per_step} updates of batch {t.batch_size} per member"
    )
    if chunk_done == 0 and restored is None:
        t0 = time.time()
        if sweep.pretrained_members:
            state = _pretrain(sweep, state)
        if cfg.warmup_steps:
            state, logs = sweep.warmup(state)
            rows += episode_rows(hosts.to_host(logs), members, episodes)
        elapsed += time.time() - t0
        checkpoint(0)
    bar = _progress(n_chunks, chunk_done) if hosts.is_primary() else None
    recent_chunks = collections.deque(maxlen=4)  # the progress bar's figures: the last 4 chunks' episodes
    try:
        for c in range(chunk_done, n_chunks):
            t0 = time.time()
            state, logs = sweep.chunk(state)
            logs = hosts.to_host(logs)
            dt = time.time() - t0
            elapsed += dt
            bad = ~np.isfinite(logs.loss)
            if bad.any():
                m, step = np.argwhere(bad)[0]
                method, seed = members[m]
                raise NonFiniteError(
                    f"non-finite loss for {method} seed {seed} at env step {int(logs.env_steps[m, step])} "
                    f"(chunk {c + 1}); the last good checkpoint is kept in {ckpts.directory}"
                )
            learning.add(logs, c + 1, dt)
            new = episode_rows(logs, members, episodes)
            rows += new
            if c == chunk_done:
                compile_s = dt
            elif c == chunk_done + 1:  # the first chunk includes compiling; the second is a fair clock
                hosts.say(
                    f"\nfirst chunk (with compiling) {compile_s:.1f} s, then {dt:.1f} s per chunk: about "
                    f"{(n_chunks - c - 1) * dt / 60:.1f} min of D3QN training left"
                )
            if bar is not None:
                recent_chunks.append(new)
                recent = [r for chunk_rows in recent_chunks for r in chunk_rows]
                steps_per_s = len(members) * t.num_envs * t.chunk_steps / dt
                bar.set_postfix_str(
                    f"{steps_per_s:,.0f} env steps/s, {sum(episodes.values())} episodes, "
                    + ", ".join(_recent_outcomes(m, [r for r in recent if r["method"] == m]) for m in arms(members)),
                    refresh=False,
                )
                bar.update(1)
            if (c + 1) % t.checkpoint_every == 0 or c + 1 == n_chunks:
                checkpoint(c + 1)
    finally:
        if bar is not None:
            bar.close()
        ckpts.close()
        learning.close()
    return sweep, state, rows, elapsed
