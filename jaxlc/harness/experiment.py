"""The whole experiment in one call: demos, BC, the D3QN sweep, evaluation, report.

    result = run_experiment(cfg, "runs/default")          # or resume=True on a killed run

``train_and_evaluate`` is the part an ablation shares (its arms instead of the methods, its
own outputs). The steps live in their own modules: the run directory (``rundir``), BC
(``bc_fit``), the D3QN sweep's loop (``sweep_loop``), the evaluation and outputs (``results``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable

import jax

from jaxlc.config import DEMO_METHODS, Config
from jaxlc.demos import format as demo_format
from jaxlc.demos.generate import generate_demos
from jaxlc.errors import RunError
from jaxlc.files import write_text
from jaxlc.harness import hosts
from jaxlc.harness.bc_fit import train_bc_seeds
from jaxlc.harness.checkpoint import save_params
from jaxlc.harness.memory import check_disk, check_fits
from jaxlc.harness.policy_file import export_policies
from jaxlc.harness.results import demo_summary, evaluate_run, write_outputs
from jaxlc.harness.rundir import open_run_dir_everywhere
from jaxlc.harness.sweep import Variant
from jaxlc.harness.sweep_loop import train_sweep
from jaxlc.harness.trained import bc_agent, load_bc


def load_demo_files(cfg: Config) -> demo_format.DemoSet | None:
    """The merged ``demos.files`` (None without files, or without a method that learns
    from demonstrations); a missing or bad file is a RunError naming it."""
    if not cfg.demos.files or not (set(DEMO_METHODS) & set(cfg.run.methods)):
        return None
    env, params = cfg.make_env(), cfg.env_params()
    try:
        return demo_format.merge([demo_format.load(f, env.config, params) for f in cfg.demos.files])
    except demo_format.DemoFormatError as err:
        raise RunError(str(err)) from None


def generate_config_demos(cfg: Config, progress: Callable[[int], None] | None = None) -> demo_format.DemoSet:
    """``demos.episodes`` demonstrations by the config's demonstrator, from ``demos.seed``:
    what a run generates (``jaxlc demos generate`` too); ``progress(done)`` between batches."""
    return generate_demos(
        cfg.make_env(),
        cfg.env_params(),
        jax.random.PRNGKey(cfg.demos.seed),
        cfg.demos.episodes,
        expert=cfg.demonstrator_params(),
        planner=cfg.demonstrator_planner(),
        human_like=cfg.demos.source == "human_like",
        progress=progress,
    )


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
        demos = generate_config_demos(cfg)
        hosts.say(f"generated {demos.num_episodes} {cfg.demos.source} demonstrations in {time.time() - t0:.1f} s")
    if cfg.demos.drop_collisions:
        demos = demos.without_collisions()
    if demos.num_transitions == 0:
        needing = ", ".join(m for m in cfg.run.methods if m in DEMO_METHODS)
        raise RunError(f"no demonstration is left (all collided?): {needing} need some")
    if hosts.is_primary():  # every process generated the same demos; one writes them
        demo_format.save(demos, path)
    return demos


@dataclasses.dataclass
class Experiment:
    """What ``train_and_evaluate`` trained and measured (process 0's view; the others get an
    empty evaluation)."""

    cfg: Config
    evaluation: dict
    rows: list[dict]  # the D3QN members' training episodes (train_metrics.csv)
    timings: dict
    members: list  # (method or arm, seed) of the D3QN sweep
    rl_params: object  # stacked over members, or None
    bc_params: object  # stacked over seeds, or None


def train_and_evaluate(
    cfg: Config | None,
    run_dir: str,
    resume: bool = False,
    variants: list[Variant] | None = None,
    on_open: Callable[[Config], None] | None = None,
) -> Experiment:
    """Open the run directory, make the demonstrations, train BC and the D3QN sweep (of cfg's
    methods, or of the ablation ``variants``), evaluate every policy. ``on_open(cfg)`` runs on
    process 0 once the directory is open, before any training (an ablation records its study)."""
    if cfg is not None and cfg.rl_methods:
        try:  # before anything is written or compiled
            arms = len(variants) if variants else None
            check_fits(cfg, num_arms=arms)
            warning = check_disk(cfg, run_dir, num_arms=arms)
        except MemoryError as err:
            raise RunError(str(err)) from None
        if warning and hosts.is_primary():
            print(warning, file=sys.stderr)
    files = load_demo_files(cfg) if cfg is not None and not resume else None  # checked before the folder exists
    cfg = open_run_dir_everywhere(cfg, run_dir, resume)
    if on_open is not None and hosts.is_primary():
        on_open(cfg)
    timings = {}
    t0 = time.time()
    demos = prepare_demos(cfg, run_dir, files)
    timings["demonstrations"] = time.time() - t0

    bc_params = None
    if "bc" in cfg.run.methods:
        t0 = time.time()
        bc_params = _behaviour_cloning(cfg, run_dir, demos)
        timings["behaviour cloning"] = time.time() - t0

    rl_params, rows, members = None, [], []
    if cfg.rl_methods:
        sweep, state, rows, seconds = train_sweep(cfg, run_dir, demos, resume, variants)
        timings["D3QN sweep"] = seconds
        members = sweep.members
        rl_params = state.agent.params if hosts.count() == 1 else hosts.to_host(state.agent.params)

    evaluation = {}
    if hosts.is_primary():  # process 0 evaluates and writes the outputs
        t0 = time.time()
        hosts.say(f"evaluating {cfg.eval_episodes_per_seed} held-out episodes per seed of every policy...")
        evaluation = evaluate_run(cfg, rl_params, bc_params, cfg.eval_episodes_per_seed, members)
        evaluation["demos"] = {"summary": demo_summary(demos)}
        timings["evaluation"] = time.time() - t0
        hosts.say(f"evaluated in {timings['evaluation']:.1f} s")
    return Experiment(cfg, evaluation, rows, timings, members, rl_params, bc_params)


def _behaviour_cloning(cfg: Config, run_dir: str, demos):
    """BC's networks: read back from the run directory, or trained and saved there."""
    bc_dir = os.path.join(run_dir, "checkpoints", "bc")
    if os.path.exists(bc_dir):
        return load_bc(bc_dir, cfg, demos)
    t0, b = time.time(), cfg.bc
    steps = f"at most {b.max_steps} steps each, stopping when the held-out loss stops falling"
    steps = steps if b.holdout > 0 else f"{b.max_steps} steps each"
    hosts.say(f"training {len(cfg.seeds)} behaviour-cloning networks ({steps})...")
    bc_params, info = train_bc_seeds(cfg, demos)
    save_params(bc_dir, bc_params)
    if hosts.is_primary():
        write_text(os.path.join(run_dir, "bc_training.json"), json.dumps(info, indent=2) + "\n")
    held = info["held_out_accuracy"]
    held = f", held-out accuracy {', '.join(f'{a:.3f}' for a in held)}" if held else ""
    hosts.say(
        f"behaviour cloning: {info['steps']} steps x {len(cfg.seeds)} seeds, training accuracy "
        f"{', '.join(f'{a:.3f}' for a in info['train_accuracy'])}{held} ({time.time() - t0:.1f} s)"
    )
    return bc_params


def run_experiment(cfg: Config | None, run_dir: str, resume: bool = False) -> dict:
    """Train (or resume), evaluate and report: the run directory's policies, eval.json,
    figures and report.md; returns the evaluation dict (empty on processes other than 0)."""
    exp = train_and_evaluate(cfg, run_dir, resume)
    if hosts.is_primary():
        cfg = exp.cfg
        export_policies(run_dir, cfg, exp.members, exp.rl_params, exp.bc_params, bc_agent(cfg))
        t0 = time.time()
        write_outputs(cfg, run_dir, exp.evaluation, exp.rows, exp.timings, exp.rl_params, exp.bc_params, exp.members)
        exp.timings["report"] = time.time() - t0
    return exp.evaluation
