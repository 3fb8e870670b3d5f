"""The whole experiment in one call: demos, BC, the D3QN sweep, evaluation, report.

    result = run_experiment(cfg, "runs/default")          # or resume=True on a killed run

Host loop: the compiled sweep runs ``train.chunk_steps`` vector steps per call; after
each chunk the episodes that ended are logged, the progress bar moves, and every
``train.checkpoint_every`` chunks the metrics CSV and then an orbax checkpoint are
written (in that order, so a resumed run keeps the CSV rows up to its checkpoint's
env steps and recomputes the rest exactly). Nothing is left on the host that a resume
could not rebuild.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc.agent import bc as bc_lib
from jaxlc.config import (
    DEMO_METHODS,
    Config,
    apply_overrides,
    dump_toml,
    is_change_margin,
    load_config,
    parse_override,
    to_dict,
)
from jaxlc.demos import format as demo_format
from jaxlc.demos.generate import generate_demos
from jaxlc.files import write_text
from jaxlc.policy_file import export_policies
from jaxlc.training import evaluation as ev
from jaxlc.training import hosts
from jaxlc.training.checkpoint import CheckpointError, Checkpoints, load_params, save_params
from jaxlc.training.learning_log import LearningLog
from jaxlc.training.memory import check_fits
from jaxlc.training.metrics import episode_rows, read_csv, write_csv
from jaxlc.training.report import plot_curves, plot_trace, write_report
from jaxlc.training.sweep import build_sweep

CONFIG_FILE = "config.toml"


class RunError(RuntimeError):
    """A run directory that cannot be used as asked (exists, holds another config...)."""


class NonFiniteError(RuntimeError):
    """The loss became NaN or Inf; the last good checkpoint is kept."""


def _say(msg: str) -> None:
    if hosts.is_primary():
        print(msg, flush=True)


# --- demonstrations --------------------------------------------------------------------------
def load_demo_files(cfg: Config) -> demo_format.DemoSet | None:
    """The merged ``demos.files`` (None without files, or without a method that learns
    from demonstrations); a missing or bad file is a RunError naming it."""
    if not cfg.demos.files or not (set(DEMO_METHODS) & set(cfg.run.methods)):
        return None
    env, params = cfg.make_env(), cfg.env_params()
    try:
        return demo_format.merge([demo_format.load(f, env.config, params) for f in cfg.demos.files])
    except FileNotFoundError as err:
        raise RunError(f"demo file {err.filename} does not exist") from None
    except demo_format.DemoFormatError as err:
        raise RunError(str(err)) from None


def prepare_demos(cfg: Config, run_dir: str, files: demo_format.DemoSet | None = None) -> demo_format.DemoSet | None:
    """The run's demonstrations, saved in the run directory (reloaded on resume):
    ``files`` (the loaded ``demos.files``), or generated."""
    if not (set(DEMO_METHODS) & set(cfg.run.methods)):
        return None
    env, params = cfg.make_env(), cfg.env_params()
    path = os.path.join(run_dir, "demos.npz")
    if os.path.exists(path):
        return demo_format.load(path, env.config, params)
    if cfg.demos.files:
        demos = files if files is not None else load_demo_files(cfg)
    else:
        t0 = time.time()
        demos = generate_demos(env, params, jax.random.PRNGKey(cfg.demos.seed), cfg.demos.episodes,
                               expert=cfg.demonstrator_params(), human_like=cfg.demos.source == "human_like")  # fmt: skip
        _say(f"generated {demos.num_episodes} {cfg.demos.source} demonstrations in {time.time() - t0:.1f} s")
    if cfg.demos.drop_collisions:
        demos = demos.without_collisions()
    if demos.num_transitions == 0:
        needing = ", ".join(m for m in cfg.run.methods if m in DEMO_METHODS)
        raise RunError(f"no demonstration is left (all collided?): {needing} need some")
    if hosts.is_primary():  # every process generated the same demos; one writes them
        demo_format.save(demos, path)
    return demos


def _demo_summary(demos) -> str:
    if demos is None:
        return "none"
    return (f"{demos.num_episodes} episodes, {demos.num_transitions} transitions, source "
            f"{demos.metadata.get('source')}, {int(demos.success.sum())} successful")  # fmt: skip


# --- behaviour cloning -----------------------------------------------------------------------
def bc_agent(cfg: Config):
    """BC trains one network of the D3QN architecture (never a twin pair)."""
    return dataclasses.replace(cfg.agent_config(), twin=False)


@functools.partial(jax.jit, static_argnames=("agent", "batch_size", "num_steps"))
def _train_bc_members(keys, obs, actions, learning_rate, agent, batch_size: int, num_steps: int):
    hyper = bc_lib.BCHyper(learning_rate, batch_size, num_steps)
    return jax.vmap(lambda k: bc_lib.train_bc(k, obs, actions, agent, hyper))(keys)


def train_bc_seeds(cfg: Config, demos) -> tuple:
    """BC networks for every seed, stacked (one vmapped program); and the final accuracies."""
    obs = jnp.asarray(demos.observations())
    acts = jnp.asarray(demos.actions, jnp.int32)
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(s), 1) for s in cfg.seeds])
    b = cfg.bc
    params, _, accs = _train_bc_members(keys, obs, acts, jnp.float32(b.learning_rate), bc_agent(cfg), b.batch_size,
                                        cfg.bc_steps)  # fmt: skip
    return params, np.asarray(accs[:, -100:].mean(axis=1))


def load_bc(bc_dir: str, cfg: Config, demos):
    """The saved BC networks; a RunError when they do not fit this config's network."""
    try:
        return load_params(bc_dir, _bc_like(cfg, demos))
    except Exception as err:  # noqa: BLE001 - orbax raises many kinds for a mismatch or damage
        raise RunError(f"{bc_dir} does not read back into this config's BC networks ({type(err).__name__}: "
                       f"{str(err)[:160]}); was the run's {CONFIG_FILE} edited?") from None  # fmt: skip


def _bc_like(cfg: Config, demos):
    """Host (numpy) zeros shaped like the stacked BC networks: BC parameters are saved and
    restored as host arrays (every process of a multi-process run holds them whole)."""
    agent = bc_agent(cfg)
    obs = jnp.zeros((1,) + cfg.make_env().observation_shape, jnp.uint8)
    one = jax.eval_shape(lambda k: agent.network().init(k, obs), jax.random.PRNGKey(0))
    return jax.tree.map(lambda x: np.zeros((len(cfg.seeds),) + x.shape, x.dtype), one)


# --- the run directory -----------------------------------------------------------------------
def open_run_dir(cfg: Config | None, run_dir: str, resume: bool) -> Config:
    """Create (or, with resume, reopen) a run directory; returns the config it runs."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if resume:
        if not os.path.exists(path):
            raise RunError(f"--resume {run_dir}: no {CONFIG_FILE} there, so it is not a jaxlc run directory")
        saved = load_config(path)
        if cfg is None or cfg == saved:
            return saved
        changed = config_changes(cfg, to_dict(saved))
        refused = [k for k in changed if not k.startswith(RESUMABLE_CHANGES)]
        if refused:
            raise RunError(f"--resume {run_dir}: a resumed run keeps its config; {', '.join(refused)} would change "
                           f"what it trains (only {', '.join(RESUMABLE_CHANGES)}* may change): train a new run")  # fmt: skip
        dump_toml(cfg, path)
        _say(f"resuming with {', '.join(changed)} changed")
        return cfg
    if cfg is None:
        raise ValueError("a config is needed for a new run")
    if os.path.exists(path):
        raise RunError(f"{run_dir} already holds a run; pass --resume {run_dir} to continue it, or another --out")
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise RunError(f"--out {run_dir} is a file; name a new or empty folder for the run")
    if os.path.isdir(run_dir) and os.listdir(run_dir):  # never write over files that are not a run's
        raise RunError(f"--out {run_dir} holds files but no jaxlc run ({', '.join(sorted(os.listdir(run_dir))[:3])}"
                       f"{', ...' if len(os.listdir(run_dir)) > 3 else ''}); name a new or empty folder")  # fmt: skip
    try:
        os.makedirs(run_dir, exist_ok=True)
    except OSError as err:
        raise RunError(f"--out {run_dir}: cannot create the folder ({err.strerror}: {err.filename})") from None
    dump_toml(cfg, path)
    return cfg


# Keys a resumed run may change from the config its checkpoints were written with.
RESUMABLE_CHANGES = ("train.checkpoint_every", "train.keep_checkpoints", "eval.")


def config_changes(cfg: Config, saved: dict) -> list[str]:
    """The ``section.key`` names where ``cfg`` differs from ``saved`` (a ``to_dict``, as saved in JSON)."""
    now = to_dict(cfg)
    changed = [f"{name}.{key}" for name, table in now.items() for key, value in table.items()
               if saved.get(name, {}).get(key) != value]  # fmt: skip
    return changed + [f"{name}.{key}" for name, table in saved.items() for key in table if key not in now.get(name, {})]


def check_unchanged(cfg: Config, saved: dict | None, run_dir: str) -> None:
    """Refuse to resume when the run's config differs from the one its checkpoint was
    written with (beyond ``RESUMABLE_CHANGES``): the result would be neither run."""
    if saved is None:  # a checkpoint from before the config was saved with it
        return
    refused = [k for k in config_changes(cfg, saved) if not k.startswith(RESUMABLE_CHANGES)]
    if refused:
        raise RunError(f"--resume {run_dir}: its {CONFIG_FILE} differs from the config its checkpoints were written "
                       f"with in {', '.join(refused)}; restore those values, or train a new run")  # fmt: skip


def _open_run_dir_everywhere(cfg: Config | None, run_dir: str, resume: bool) -> Config:
    """open_run_dir on process 0; the other processes stop with it if it refuses, and
    otherwise read the config it wrote (a single process: just open_run_dir)."""
    if hosts.count() == 1:
        return open_run_dir(cfg, run_dir, resume)
    error = None
    if hosts.is_primary():
        try:
            cfg = open_run_dir(cfg, run_dir, resume)
        except RunError as err:
            error = err
    if not hosts.agree(error is None):
        raise error or RunError(f"process 0 could not open the run directory {run_dir} (see its output)")
    return cfg if hosts.is_primary() else load_config(os.path.join(run_dir, CONFIG_FILE))


# --- the D3QN sweep --------------------------------------------------------------------------
def _progress(total: int, initial: int):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency; stay usable without it
        return None
    return tqdm(total=total, initial=initial, unit="chunk", dynamic_ncols=True, file=sys.stdout)


def arms(members) -> list[str]:
    """The methods (or ablation arms) of a sweep's members, in order."""
    return list(dict.fromkeys(m for m, _ in members))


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
        restored = ckpts.restore_latest(state, set_aside=True) if resume else None
    except CheckpointError as err:
        raise RunError(f"--resume {run_dir}: {err}") from None
    if restored is not None:
        chunk_done, state, meta = restored
        check_unchanged(cfg, meta.get("config"), run_dir)
        env_steps = int(meta["env_steps"])
        rows = [r for r in read_csv(csv_path) if r["env_steps"] <= env_steps] if os.path.exists(csv_path) else []
        learning.resume(env_steps)
        elapsed = float(meta.get("seconds", 0.0))
        _say(f"resumed from checkpoint {chunk_done} ({env_steps} env steps per member, {len(rows)} episodes logged)")
    episodes = {}
    for r in rows:
        key = (r["method"], r["seed"])
        episodes[key] = max(episodes.get(key, 0), r["episode"])

    def checkpoint(done: int):
        if hosts.is_primary():
            write_csv(csv_path, rows)
        learning.save()
        env_steps = int(hosts.to_host(state.env_steps)[0])
        ckpts.save(done, state, {"env_steps": env_steps, "seconds": elapsed, "chunks": done, "config": to_dict(cfg)})

    members = sweep.members
    t, n_chunks = cfg.train, cfg.num_chunks
    _say(f"D3QN sweep on {sweep.num_devices} device(s): {len(members)} members ({', '.join(f'{m}/{s}' for m, s in members)}), {t.num_envs} envs each, "
         f"{n_chunks} chunks of {t.chunk_steps} steps after {cfg.warmup_steps} warm-up steps; "
         f"{n_chunks * t.chunk_steps * t.updates_per_step} updates of batch {t.batch_size} per member")  # fmt: skip
    if chunk_done == 0 and restored is None:
        t0 = time.time()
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
                _say(f"\nfirst chunk (with compiling) {compile_s:.1f} s, then {dt:.1f} s per chunk: about "
                     f"{(n_chunks - c - 1) * dt / 60:.1f} min of D3QN training left")  # fmt: skip
            if bar is not None:
                recent_chunks.append(new)
                recent = [r for chunk_rows in recent_chunks for r in chunk_rows]
                steps_per_s = len(members) * t.num_envs * t.chunk_steps / dt
                bar.set_postfix_str(
                    f"{steps_per_s:,.0f} env steps/s, {sum(episodes.values())} episodes, "
                    + ", ".join(
                        f"{m}: R {np.mean([r['return'] for r in recent if r['method'] == m] or [np.nan]):.2f} "
                        f"succ {np.mean([r['success'] for r in recent if r['method'] == m] or [np.nan]):.2f} "
                        f"coll {np.mean([r['collision'] for r in recent if r['method'] == m] or [np.nan]):.2f}"
                        for m in arms(members)
                    ),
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


# --- evaluation ------------------------------------------------------------------------------
def evaluate_run(cfg: Config, rl_params, bc_params, episodes: int, members) -> dict:
    """eval.json's content: per method (pooled over seeds) and per reference policy;
    ``episodes`` per seed."""
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    seeds = list(cfg.seeds)
    out = {"methods": {}, "baselines": {}, "eval_seed": cfg.eval.seed, "episodes_per_seed": episodes,
           "change_margin": cfg.eval.change_margin}  # fmt: skip
    if rl_params is not None:
        keys = jnp.stack([ev.eval_key(cfg.eval.seed, s) for _, s in members])
        outcomes = ev.evaluate_networks(env, params, agent, rl_params, keys, episodes, cfg.eval.change_margin)
        outcomes = jax.tree.map(np.asarray, outcomes)
        for method in arms(members):
            idx = [i for i, (m, _) in enumerate(members) if m == method]
            out["methods"][method] = ev.summarize(jax.tree.map(lambda x, idx=idx: x[idx], outcomes), seeds)
    if bc_params is not None:
        keys = ev.stack_keys(cfg.eval.seed, seeds)
        outcomes = ev.evaluate_networks(env, params, bc_agent(cfg), bc_params, keys, episodes)
        out["methods"]["bc"] = ev.summarize(outcomes, seeds)
    keys = ev.stack_keys(cfg.eval.seed, seeds)
    for name in cfg.eval.baselines:
        out["baselines"][name] = ev.summarize(ev.evaluate_baseline(env, params, name, keys, episodes), seeds)
    return out


def best_method(evaluation: dict) -> str | None:
    methods = evaluation.get("methods", {})
    if not methods:
        return None
    return max(methods, key=lambda m: (methods[m]["success_rate"], -methods[m]["collision_rate"]))


def write_outputs(cfg: Config, run_dir: str, evaluation: dict, rows: list[dict], timings: dict, rl_params,
                  bc_params, members) -> None:  # fmt: skip
    """eval.json, curves.png, trace.png, episode.gif and report.md."""
    from jaxlc import viz

    evaluation["timings_s"] = timings
    write_text(os.path.join(run_dir, "eval.json"), json.dumps(evaluation, indent=2) + "\n")
    plot_curves(rows, list(cfg.run.methods), list(cfg.seeds), os.path.join(run_dir, "curves.png"),
                bc_eval=evaluation["methods"].get("bc"))  # fmt: skip
    best = best_method(evaluation)
    if best is not None:
        seed = cfg.seeds[0]
        if best == "bc":
            net, agent, margin = jax.tree.map(lambda x: x[0], bc_params), bc_agent(cfg), 0.0
        else:
            i = members.index((best, seed))
            net, agent, margin = jax.tree.map(lambda x: x[i], rl_params), cfg.agent_config(), cfg.eval.change_margin
        key = jax.random.fold_in(ev.eval_key(cfg.eval.seed, seed), 10**6)
        policy = ev.greedy_policy(net, agent, margin)
        frames = viz.run_episode(cfg.make_env(), policy, seed, cfg.env_params(), key=key)
        plot_trace(frames.hud, os.path.join(run_dir, "trace.png"),
                   f"{best}, seed {seed}: one held-out episode ({frames.outcome})")  # fmt: skip
        viz.write_gif(frames, os.path.join(run_dir, "episode.gif"))
    write_report(run_dir, cfg, evaluation, timings, best)


# --- everything --------------------------------------------------------------------------------
def run_experiment(cfg: Config | None, run_dir: str, resume: bool = False) -> dict:
    """Train (or resume), evaluate and report; returns the evaluation dict."""
    if cfg is not None and cfg.rl_methods:
        try:  # before anything is written or compiled
            check_fits(cfg)
        except MemoryError as err:
            raise RunError(str(err)) from None
    files = load_demo_files(cfg) if cfg is not None and not resume else None  # checked before the folder exists
    cfg = _open_run_dir_everywhere(cfg, run_dir, resume)
    timings = {}
    t0 = time.time()
    demos = prepare_demos(cfg, run_dir, files)
    timings["demonstrations"] = time.time() - t0

    bc_params = None
    if "bc" in cfg.run.methods:
        t0 = time.time()
        bc_dir = os.path.join(run_dir, "checkpoints", "bc")
        if os.path.exists(bc_dir):
            bc_params = load_bc(bc_dir, cfg, demos)
        else:
            _say(f"training {len(cfg.seeds)} behaviour-cloning networks ({cfg.bc_steps} steps each)...")
            bc_params, acc = train_bc_seeds(cfg, demos)
            save_params(bc_dir, bc_params)
            _say(f"behaviour cloning: {cfg.bc_steps} steps x {len(cfg.seeds)} seeds, training accuracy "
                 f"{', '.join(f'{a:.3f}' for a in acc)} ({time.time() - t0:.1f} s)")  # fmt: skip
        timings["behaviour cloning"] = time.time() - t0

    rl_params, rows, members = None, [], []
    if cfg.rl_methods:
        sweep, state, rows, seconds = train_sweep(cfg, run_dir, demos, resume)
        timings["D3QN sweep (this and earlier sessions)"] = seconds
        members = sweep.members
        rl_params = state.agent.params if hosts.count() == 1 else hosts.to_host(state.agent.params)

    if not hosts.is_primary():  # process 0 evaluates and writes the outputs
        return {}
    export_policies(run_dir, cfg, members, rl_params, bc_params, bc_agent(cfg))
    t0 = time.time()
    _say(f"evaluating {cfg.eval_episodes_per_seed} held-out episodes per seed of every policy...")
    evaluation = evaluate_run(cfg, rl_params, bc_params, cfg.eval_episodes_per_seed, members)
    evaluation["demos"] = {"summary": _demo_summary(demos)}
    timings["evaluation"] = time.time() - t0
    _say(f"evaluated in {timings['evaluation']:.1f} s")
    t0 = time.time()
    write_outputs(cfg, run_dir, evaluation, rows, timings, rl_params, bc_params, members)
    timings["report"] = time.time() - t0
    return evaluation


@dataclasses.dataclass
class TrainedRun:
    """A saved run's config and its trained networks (newest checkpoint)."""

    cfg: Config
    demos: object  # DemoSet or None
    rl_params: object  # stacked over members, or None
    members: list
    rows: list[dict]
    bc_params: object  # stacked over seeds, or None


def _study_arms(run_dir: str):
    """The ablation arms of an ablation run directory (None for a training run)."""
    path = os.path.join(run_dir, "study.json")
    if not os.path.exists(path):
        return None
    from jaxlc.training.ablation import saved_values, study_arms

    with open(path) as f:
        study = json.load(f)
    return study_arms(study["study"], saved_values(study["study"], study["values"]))


def load_trained(run_dir: str) -> TrainedRun:
    """Read a run directory: config, demos, the newest readable checkpoint, BC networks."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.exists(path):
        raise RunError(f"{run_dir}: no {CONFIG_FILE} there, so it is not a jaxlc run directory")
    cfg = load_config(path)
    demos_path = os.path.join(run_dir, "demos.npz")
    demos = demo_format.load(demos_path, cfg.make_env().config, cfg.env_params()) if os.path.exists(demos_path) else None  # fmt: skip
    rl_params, members, rows = None, [], []
    if cfg.rl_methods:
        sweep = build_sweep(cfg, demos, _study_arms(run_dir))
        ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"), keep=cfg.train.keep_checkpoints)
        try:
            restored = ckpts.restore_latest(sweep.init())
        except CheckpointError as err:
            raise RunError(f"{run_dir}: {err}") from None
        finally:
            ckpts.close()
        if restored is None:
            raise RunError(f"{run_dir}: no readable checkpoint in {ckpts.directory}")
        step, state, _ = restored
        if step < cfg.num_chunks:
            print(f"warning: the newest checkpoint is chunk {step} of {cfg.num_chunks}: the run did not finish; "
                  f"evaluating it as it stands (resume it with jaxlc train --resume {run_dir})")  # fmt: skip
        rl_params, members = state.agent.params, sweep.members
        csv_path = os.path.join(run_dir, "train_metrics.csv")
        rows = read_csv(csv_path) if os.path.exists(csv_path) else []
    bc_params = None
    if "bc" in cfg.run.methods:
        bc_dir = os.path.join(run_dir, "checkpoints", "bc")
        if not os.path.exists(bc_dir):
            raise RunError(f"{run_dir}: the run lists bc but {bc_dir} is missing")
        bc_params = load_bc(bc_dir, cfg, demos)
    return TrainedRun(cfg, demos, rl_params, members, rows, bc_params)


def check_out_dir(out_dir: str | None) -> None:
    """An analysis's ``--out DIR`` must be a new or empty directory: it never overwrites an earlier result."""
    if out_dir is not None and os.path.exists(out_dir) and not (os.path.isdir(out_dir) and not os.listdir(out_dir)):
        raise RunError(f"--out {out_dir} exists and is not an empty directory; name a new or empty one")


def check_eval_overrides(overrides) -> None:
    """A re-evaluation may change [eval] only: the networks were trained with the rest."""
    for text in overrides:
        section, key, _ = parse_override(text)
        if section != "eval":
            raise RunError(f"--set {text}: a re-evaluation changes eval.* keys only (the networks were trained "
                           f"with the run's {section}.{key}; train a new run to change it)")  # fmt: skip


def reevaluate(run_dir: str, episodes: int | None = None, eval_seed: int | None = None,
               out_dir: str | None = None, change_margin: float | None = None, overrides=()) -> dict:  # fmt: skip
    """Evaluate a saved run again (its newest checkpoint) and rewrite its outputs, or
    write them to ``out_dir`` (a new or empty directory) and leave the run's untouched:
    a validation evaluation on other scenarios then keeps the held-out one. ``overrides``:
    ``eval.key=value`` changes of the run's [eval] (``episodes``, ``eval_seed`` and
    ``change_margin``, when given, are applied after them)."""
    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    if change_margin is not None and not is_change_margin(change_margin):
        raise RunError(f"--change-margin must be a finite number >= 0, got {change_margin}")
    check_out_dir(out_dir)
    check_eval_overrides(overrides)
    run = load_trained(run_dir)
    cfg = apply_overrides(run.cfg, overrides) if overrides else run.cfg
    if eval_seed is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, seed=eval_seed))
    if episodes is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, episodes=episodes))
    if change_margin is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, change_margin=change_margin))
    t0 = time.time()
    evaluation = evaluate_run(cfg, run.rl_params, run.bc_params, cfg.eval_episodes_per_seed, run.members)
    evaluation["demos"] = {"summary": _demo_summary(run.demos)}
    old = os.path.join(run_dir, "eval.json")
    timings = {}
    if os.path.exists(old):
        with open(old) as f:
            timings = json.load(f).get("timings_s", {})
    timings["evaluation"] = time.time() - t0
    if out_dir is not None:
        evaluation["evaluated_run"] = os.path.abspath(run_dir)
        os.makedirs(out_dir, exist_ok=True)
    write_outputs(cfg, out_dir or run_dir, evaluation, run.rows, timings, run.rl_params, run.bc_params, run.members)
    return evaluation
