"""A run's results: the held-out evaluation of its networks (eval.json) and its outputs
(eval.json, curves.png, trace.png, episode.gif, report.md), and the re-evaluation of a
saved run (``jaxlc evaluate``).

    evaluation = reevaluate("runs/default", split="validation", out_dir="runs/default-val")
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc import viz
from jaxlc.config import Config, EvalSection, apply_overrides, is_change_margin, parse_override
from jaxlc.errors import RunError
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation.policies import TEACHER
from jaxlc.evaluation.stats import ci_seeds_method
from jaxlc.files import write_text
from jaxlc.harness import hosts, progress
from jaxlc.harness.report import plot_curves, plot_trace, write_report
from jaxlc.harness.rundir import check_out_dir
from jaxlc.harness.trained import arms, bc_agent, load_trained


def evaluate_run(cfg: Config, rl_params, bc_params, episodes: int, members) -> dict:
    """eval.json's content: per method (pooled over seeds) and per reference policy, and
    each Q-network method's seed networks deciding together (eval.ensembles, methods with
    >= 2 seeds, on the same scenarios); ``episodes`` per seed."""
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    seeds = list(cfg.seeds)
    out = {
        "methods": {},
        "baselines": {},
        "split": cfg.eval.split,
        "eval_seed": cfg.eval.scenario_seed,
        "episodes_per_seed": episodes,
        "change_margin": cfg.eval.change_margin,
        "ci_seeds": ci_seeds_method(len(seeds)),
        # "randomized": every episode draws its road from [scenario.randomize]; "fixed": [scenario]'s one road
        "roads": "randomized" if cfg.randomize else "fixed",
    }
    groups = []
    if rl_params is not None:
        keys = jnp.stack([ev.eval_key(cfg.eval.scenario_seed, s) for _, s in members])
        groups.append(_Nets(list(members), rl_params, keys, cfg.eval.change_margin, agent))
    if bc_params is not None:
        keys = ev.stack_keys(cfg.eval.scenario_seed, seeds)
        groups.append(_Nets([("bc", s) for s in seeds], bc_params, keys, 0.0, bc_agent(cfg)))
    if len(groups) == 2 and groups[0].agent == groups[1].agent:  # one architecture (no agent.twin): one program
        groups = [_merge(*groups)]
    parts_s = out["parts_s"] = {}  # seconds of each of its compiled programs, compiling included
    # The reference policies and each Q-network method's seeds deciding together all play
    # every seed's scenarios: one program plays them one after another.
    names = tuple(cfg.eval.baselines)
    together = arms(members) if rl_params is not None and cfg.eval.ensembles and len(seeds) >= 2 else []
    rules = tuple(cfg.eval.ensembles) if together else ()
    t0 = time.time()
    for group in groups:
        n = len(group.members) * episodes
        hosts.say(f"  {n} episodes of {len(group.members)} networks (one compiled program)...")
        with _episode_bar(n) as done:
            outcomes = ev.evaluate_networks(
                env, params, group.agent, group.params, group.keys, episodes, group.margin, progress=done
            )
        outcomes = jax.tree.map(np.asarray, outcomes)
        for method in arms(group.members):
            idx = [i for i, (m, _) in enumerate(group.members) if m == method]
            out["methods"][method] = ev.summarize(jax.tree.map(lambda x, idx=idx: x[idx], outcomes), seeds)
    parts_s["networks"] = time.time() - t0
    if not names and not together:
        return out
    later = (len(names) + len(together) * len(rules)) * len(seeds) * episodes  # the second program's episodes
    hosts.say(
        f"  networks done in {parts_s['networks']:.1f} s; {later} episodes of {_playing(names, together, rules)}..."
    )
    t0 = time.time()
    nets = ev.seed_ensembles(rl_params, members, together)[0] if together else None
    with _episode_bar(later) as done:
        outcomes = ev.evaluate_policies(
            env,
            params,
            ev.stack_keys(cfg.eval.scenario_seed, seeds),
            episodes,
            names,
            cfg.teacher_params() if TEACHER in names else None,
            ensembles=nets,
            agent_config=agent,
            change_margin=cfg.eval.change_margin,
            rules=rules,
            plan_config=cfg.planner,
            progress=done,
        )
    references, ensembles = ev.split_policies(jax.tree.map(np.asarray, outcomes), names, together, rules)
    out["baselines"] = {name: ev.summarize(o, seeds) for name, o in references.items()}
    if together:
        out["ensembles"] = {
            method: {rule: ev.summarize(o, seeds, seed_ci=False) for rule, o in by_rule.items()}
            for method, by_rule in ensembles.items()
        }
    parts_s["references and ensembles"] = time.time() - t0
    return out


def evaluate_reference(name: str, cfg: Config, episodes: int, eval_seed: int) -> dict:
    """A reference policy (``policies.POLICIES``) on ``episodes`` held-out scenarios of seed 0
    of cfg's task, the scenarios seed 0's networks play: ``summarize``'s dict."""
    keys = ev.stack_keys(eval_seed, [0])
    outcomes = ev.evaluate_policies(cfg.make_env(), cfg.env_params(), keys, episodes, (name,), plan_config=cfg.planner)
    return ev.summarize(jax.tree.map(lambda x: np.asarray(x)[0], outcomes), [0])


@contextlib.contextmanager
def _episode_bar(total: int):
    """A progress bar of ``total`` held-out episodes (with its time estimate) while they play in
    batches (``heldout.in_batches``): yields the ``progress`` callback, None on the other processes."""
    bar = progress.bar(total, unit="episode")
    try:
        yield None if bar is None else bar.update
    finally:
        if bar is not None:
            bar.close()


def _playing(names, together, rules) -> str:
    """The second program's policies, in words."""
    parts = [f"{len(names)} reference policies ({', '.join(names)})"] if names else []
    if together:
        parts.append(f"{len(together) * len(rules)} seed ensembles ({', '.join(rules)} of {', '.join(together)})")
    return " and ".join(parts) + " (one compiled program)"


class _Nets(NamedTuple):
    """Networks evaluated in one call of ``evaluate_networks``."""

    members: list  # (method, seed) per network
    params: object  # their parameters, stacked on a leading axis
    keys: jax.Array  # (M, ...) their scenario keys
    margin: object  # eval.change_margin (Q-networks) or 0.0 (BC's argmax): a scalar or (M,)
    agent: object  # D3QNConfig of the architecture


def _merge(a: _Nets, b: _Nets) -> _Nets:
    """Both groups as one, each network keeping its own margin."""
    margins = jnp.concatenate([jnp.full(len(g.members), g.margin, jnp.float32) for g in (a, b)])
    params = jax.tree.map(lambda x, y: jnp.concatenate([jnp.asarray(x), jnp.asarray(y)]), a.params, b.params)
    return _Nets(a.members + b.members, params, jnp.concatenate([a.keys, b.keys]), margins, a.agent)


def demo_summary(demos) -> str:
    """eval.json's and report.md's one-line account of the demonstrations used."""
    if demos is None:
        return "none"
    return (
        f"{demos.num_episodes} episodes, {demos.num_transitions} transitions, source "
        f"{demos.metadata.get('source')}, {int(demos.success.sum())} successful"
    )


def best_method(evaluation: dict) -> str | None:
    methods = evaluation.get("methods", {})
    if not methods:
        return None
    return max(methods, key=lambda m: (methods[m]["success_rate"], -methods[m]["collision_rate"]))


def write_outputs(
    cfg: Config, run_dir: str, evaluation: dict, rows: list[dict], timings: dict, rl_params, bc_params, members
) -> None:
    """eval.json, curves.png, trace.png, episode.gif and report.md."""
    evaluation["timings_s"] = timings
    write_text(os.path.join(run_dir, "eval.json"), json.dumps(evaluation, indent=2) + "\n")
    plot_curves(
        rows,
        list(cfg.run.methods),
        list(cfg.seeds),
        os.path.join(run_dir, "curves.png"),
        bc_eval=evaluation["methods"].get("bc"),
    )
    best = best_method(evaluation)
    if best is not None:
        seed = cfg.seeds[0]
        if best == "bc":
            net, agent, margin = jax.tree.map(lambda x: x[0], bc_params), bc_agent(cfg), 0.0
        else:
            i = members.index((best, seed))
            net, agent, margin = jax.tree.map(lambda x: x[i], rl_params), cfg.agent_config(), cfg.eval.change_margin
        key = jax.random.fold_in(ev.eval_key(cfg.eval.scenario_seed, seed), 10**6)
        policy = ev.greedy_policy(net, agent, margin)
        frames = viz.run_episode(cfg.make_env(), policy, seed, cfg.env_params(), key=key)
        plot_trace(
            frames.hud,
            os.path.join(run_dir, "trace.png"),
            f"{best}, seed {seed}: one held-out episode ({frames.outcome})",
        )
        viz.write_gif(frames, os.path.join(run_dir, "episode.gif"))
    write_report(run_dir, cfg, evaluation, timings, best)


def check_eval_overrides(overrides) -> None:
    """A re-evaluation may change [eval] only: the networks were trained with the rest."""
    for text in overrides:
        section, key, _ = parse_override(text)
        if section != "eval":
            raise RunError(
                f"--set {text}: a re-evaluation changes eval.* keys only (the networks were trained "
                f"with the run's {section}.{key}; train a new run to change it)"
            )


def reevaluate(
    run_dir: str,
    episodes: int | None = None,
    eval_seed: int | None = None,
    out_dir: str | None = None,
    change_margin: float | None = None,
    overrides=(),
    split: str | None = None,
    fixed_road: bool = False,
) -> dict:
    """Evaluate a saved run again (its newest checkpoint) and rewrite its outputs, or
    write them to ``out_dir`` (a new or empty directory) and leave the run's untouched:
    a validation evaluation on other scenarios then keeps the held-out one. ``overrides``:
    ``eval.key=value`` changes of the run's [eval] (``episodes``, ``split``, ``eval_seed`` (a
    custom scenario seed: split "custom") and ``change_margin``, when given, are applied after them).
    ``fixed_road``: a run trained on randomised roads plays [scenario]'s one road, without
    its [scenario.randomize] (eval.json's "roads" says which)."""
    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    if change_margin is not None and not is_change_margin(change_margin):
        raise RunError(f"--change-margin must be a finite number >= 0, got {change_margin}")
    if split is not None and eval_seed is not None:
        raise RunError('--split and --eval-seed: name one (a custom --eval-seed is split "custom")')
    if split is not None and split not in ev.SPLITS:
        raise RunError(f"--split {split}: expected one of {list(ev.SPLITS)}")
    check_out_dir(out_dir)
    check_eval_overrides(overrides)
    run = load_trained(run_dir)
    cfg = apply_overrides(run.cfg, overrides) if overrides else run.cfg
    if fixed_road:
        cfg = dataclasses.replace(cfg, randomize=())
    if split is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, split=split, seed=EvalSection.seed))
    if eval_seed is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, split="custom", seed=eval_seed))
    if episodes is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, episodes=episodes))
    if change_margin is not None:
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, change_margin=change_margin))
    t0 = time.time()
    evaluation = evaluate_run(cfg, run.rl_params, run.bc_params, cfg.eval_episodes_per_seed, run.members)
    evaluation["demos"] = {"summary": demo_summary(run.demos)}
    if fixed_road and run.cfg.randomize:
        evaluation["randomize_left_out"] = sorted(name for name, _ in run.cfg.randomize)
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
