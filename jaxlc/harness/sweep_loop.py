"""The D3QN sweep's host loop: the compiled sweep (``jaxlc.harness.sweep``) runs
``train.chunk_steps`` vector steps per call; after each chunk the episodes that ended are
logged, the progress bar moves, and every ``train.checkpoint_every`` chunks the metrics CSV
and then an orbax checkpoint are written (in that order, so a resumed run keeps the CSV rows
up to its checkpoint's env steps and recomputes the rest exactly). Nothing is left on the
host that a resume could not rebuild.
"""

from __future__ import annotations

import collections
import os
import time

import numpy as np

from jaxlc.config import Config, to_dict
from jaxlc.errors import NonFiniteError, RunError
from jaxlc.harness import hosts, progress
from jaxlc.harness.checkpoint import CheckpointError, Checkpoints
from jaxlc.harness.learning_log import LearningLog
from jaxlc.harness.metrics import episode_rows, read_csv, write_csv
from jaxlc.harness.rundir import check_unchanged
from jaxlc.harness.sweep import build_sweep
from jaxlc.harness.trained import arms


def _pretrain(sweep, state):
    """train.pretrain_updates updates of the demo-sampling members on the demonstrations
    alone, in pieces of a chunk's updates (progress between them)."""
    cfg, members = sweep.cfg, sweep.pretrained_members
    total, piece = cfg.train.pretrain_updates, cfg.train.chunk_steps * cfg.train.updates_per_step
    hosts.say(f"pre-training {len(members)} members on the demonstrations alone: {total} updates each")
    bar = progress.bar(total, 0, unit="update")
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
    bar = progress.bar(n_chunks, chunk_done)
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
