"""Decision-time caution: a trained run's Q-networks under several change margins, no retraining.

    result = caution_curve("runs/default", margins=(0.0, 0.05, 0.1), split="tuning")

With margin m the greedy policy takes a lane-change action only where its Q-value beats
the best decision in lane by m, and that decision otherwise (``eval.change_margin``; 0 is
the paper's argmax).
A change the network barely prefers is the kind that collides: its value is a small
expected gain against a rare penalty. Every margin and method plays the same scenarios
(seed s of a method on ``fold_in(PRNGKey(eval_seed), s)``, as in the held-out
evaluation), pooled over the seeds and the eval seeds. Choose a margin on the tuning
split (the default), check it on validation, report it on test. With
``ensemble_rules`` ("mean", "unanimous") each method's seed networks also play as one
policy (``jaxlc.evaluation.decisions.ensemble_argmax``) on the same scenarios. Writes
caution.json, caution.md and caution.png into the output directory.
"""

from __future__ import annotations

import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc.analysis.figures import plot_caution
from jaxlc.config import is_change_margin
from jaxlc.errors import RunError
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation.decisions import ENSEMBLE_RULES, ensemble_name
from jaxlc.files import write_text
from jaxlc.harness.trained import arms, load_trained


def check_margins(margins) -> tuple[float, ...]:
    margins = tuple(float(m) for m in margins)
    if not margins:
        raise RunError("--margins: name at least one change margin")
    bad = [m for m in margins if not is_change_margin(m)]
    if bad:
        raise RunError(f"--margins: {bad} are not finite numbers >= 0")
    if len(set(margins)) != len(margins):
        raise RunError(f"--margins: {list(margins)} repeats a value")
    return margins


def check_rules(rules) -> tuple[str, ...]:
    rules = tuple(rules)
    unknown = [r for r in rules if r not in ENSEMBLE_RULES]
    if unknown:
        raise RunError(f"--ensemble: {unknown}: expected rules from {list(ENSEMBLE_RULES)}")
    if len(set(rules)) != len(rules):
        raise RunError(f"--ensemble: {list(rules)} repeats a rule")
    return rules


def caution_curve(
    run_dir: str,
    margins,
    eval_seeds=None,
    methods=None,
    episodes: int | None = None,
    out_dir: str | None = None,
    ensemble_rules=None,
    split: str | None = None,
) -> dict:
    """Rates of each Q-network method at each margin; ``episodes`` per method and eval
    seed, split over the run's seeds (default eval.episodes). The scenarios: custom
    ``eval_seeds``, or ``split``'s stream (default "tuning": a margin is chosen there). With ``ensemble_rules``
    (default: the run's eval.ensembles; () for none), also each method's seed networks deciding together (``ensemble_argmax``)
    on the same scenarios, at the same margins: result["ensembles"][method][rule]."""
    margins = check_margins(margins)
    ensemble_rules = None if ensemble_rules is None else check_rules(ensemble_rules)
    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    run = load_trained(run_dir)
    cfg = run.cfg
    ensemble_rules = tuple(cfg.eval.ensembles) if ensemble_rules is None else ensemble_rules
    if run.rl_params is None:
        raise RunError(f"{run_dir}: no Q-network method to make cautious (run.methods = {list(cfg.run.methods)})")
    available = arms(run.members)
    methods = tuple(available if methods is None else methods)
    unknown = [m for m in methods if m not in available]
    if unknown or not methods:
        raise RunError(
            f"--methods: {unknown or 'none named'}: expected names from this run's Q-network methods {available}"
        )
    if len(set(methods)) != len(methods):
        raise RunError(f"--methods: {list(methods)} repeats a name")
    if split is not None and eval_seeds is not None:
        raise RunError("--split and --eval-seeds: name one (--eval-seeds gives custom scenario seeds)")
    if split is not None and split not in ev.SPLITS:
        raise RunError(f"--split {split}: expected one of {list(ev.SPLITS)}")
    if eval_seeds is None:
        split = split or "tuning"
        eval_seeds = (ev.SPLITS[split],)
        print(f"scenario seed: the {split} split's {eval_seeds[0]}")
    eval_seeds = tuple(int(s) for s in eval_seeds)
    if not eval_seeds or len(set(eval_seeds)) != len(eval_seeds):
        raise RunError(f"--eval-seeds: {list(eval_seeds)}: expected one or more distinct scenario seeds")
    per_seed = cfg.eval_episodes_per_seed if episodes is None else -(-episodes // len(cfg.seeds))
    idx = [i for i, (m, _) in enumerate(run.members) if m in methods]
    members = [run.members[i] for i in idx]
    nets = jax.tree.map(lambda x: x[np.array(idx)], run.rl_params)
    keys = [jnp.stack([ev.eval_key(e, s) for _, s in members]) for e in eval_seeds]
    env, params, agent = run.env, run.env_params, cfg.agent_config()
    result = {
        "run": os.path.abspath(run_dir),
        "split": split or "custom",
        "eval_seeds": list(eval_seeds),
        "episodes_per_seed": per_seed,
        "margins": list(margins),
        "methods": {m: [] for m in methods},
        "timings_s": {},
    }
    rows_of = {method: np.array([i for i, (m, _) in enumerate(members) if m == method]) for method in methods}
    seeds_of = {method: [s for m, s in members if m == method] for method in methods}
    if ensemble_rules:
        result["ensembles"] = {m: {r: [] for r in ensemble_rules} for m in methods}
        # Each method's S networks, as one policy, on each of their S scenario sets.
        together, shared_seeds = ev.seed_ensembles(nets, members, methods)
        shared_keys = [ev.stack_keys(e, shared_seeds) for e in eval_seeds]
    for margin in margins:
        t0 = time.time()
        # A Python float, as evaluate_run passes: one trace for every margin and both callers.
        runs = [ev.evaluate_networks(env, params, agent, nets, k, per_seed, margin) for k in keys]
        outcomes = _pool(runs)  # (M, E)
        for method in methods:
            rows, seeds = rows_of[method], seeds_of[method]
            summary = ev.summarize(jax.tree.map(lambda x, rows=rows: x[rows], outcomes), seeds)
            result["methods"][method].append({"change_margin": margin, **summary})
        if ensemble_rules:  # every method's ensemble under every rule, in one program per scenario seed
            plays = _pool(
                [
                    ev.evaluate_policies(
                        env,
                        params,
                        k,
                        per_seed,
                        ensembles=together,
                        agent_config=agent,
                        change_margin=margin,
                        rules=ensemble_rules,
                    )
                    for k in shared_keys
                ],
                axis=2,
            )  # (E x rules, S, sum of episodes)
            for method, by_rule in ev.split_policies(plays, (), methods, ensemble_rules)[1].items():
                for rule, play in by_rule.items():
                    row = {"change_margin": margin, **ev.summarize(play, shared_seeds)}
                    result["ensembles"][method][rule].append(row)
        result["timings_s"][str(margin)] = time.time() - t0
        print(
            f"margin {margin:g}: "
            + ", ".join(
                f"{name} {_count(r[-1], 'collision')} collisions, {100 * r[-1]['success_rate']:.1f} % success"
                for name, r in _arms(result)
            )
            + f" ({time.time() - t0:.0f} s)",
            flush=True,
        )
    out_dir = out_dir or run_dir
    os.makedirs(out_dir, exist_ok=True)
    if os.path.exists(os.path.join(out_dir, "caution.json")):
        print(f"replacing the earlier caution.json, .md and .png in {out_dir}")
    text = report(result)
    plot_caution(result, os.path.join(out_dir, "caution.png"))  # first: the likeliest to fail
    write_text(os.path.join(out_dir, "caution.json"), json.dumps(result, indent=2) + "\n")
    write_text(os.path.join(out_dir, "caution.md"), text + "\n")
    return result


def _pool(parts, axis: int = 1):
    """Outcome fields (..., E_i), one per scenario seed, episodes on ``axis`` -> (..., sum of E_i)."""
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs], axis=axis), *parts)


def _arms(result: dict):
    """(name, rows) of every single-network method and every ensemble, in table order."""
    for method, rows in result["methods"].items():
        yield method, rows
        for rule, ens_rows in result.get("ensembles", {}).get(method, {}).items():
            yield ensemble_name(method, rule, len(rows[0]["seeds"])), ens_rows


def _count(r: dict, key: str) -> str:
    return f"{round(r[f'{key}_rate'] * r['episodes'])} / {r['episodes']}"


def table(result: dict) -> str:
    header = (
        "| method | change margin | collisions | collision % [95 % CI] | success % [95 % CI] | "
        "failure (240 m passed) % | decisions per episode |"
    )
    lines = [header, "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, rows in _arms(result):
        for r in rows:
            c, s = r["collision_ci95"], r["success_ci95"]
            lines.append(
                f"| {name} | {r['change_margin']:g} | {_count(r, 'collision')} | {100 * r['collision_rate']:.2f} "
                f"[{100 * c[0]:.2f}, {100 * c[1]:.2f}] | {100 * r['success_rate']:.1f} [{100 * s[0]:.1f}, "
                f"{100 * s[1]:.1f}] | {100 * r['failure_rate']:.1f} | {r['length_mean']:.1f} |"
            )
    return "\n".join(lines)


def report(result: dict) -> str:
    return "\n".join(
        [
            "# Decision-time caution: change margins without retraining",
            "",
            (
                f"`{result['run']}`; scenario seeds {result['eval_seeds']}, {result['episodes_per_seed']} episodes per "
                "network and scenario seed, pooled over seeds (95 % Wilson intervals). A lane-change action is taken "
                "only where its Q-value beats the best decision in lane by the margin (that decision otherwise); "
                "margin 0 is the plain argmax."
                + (
                    ' "S seeds together": the method\'s seed networks as one policy on the same scenarios, choosing '
                    'the argmax of their mean Q; "mean" applies the margin to the mean, "unanimous" takes a lane '
                    "change only where every network's own Q for it leads its best decision in lane by the margin."
                    if result.get("ensembles")
                    else ""
                )
            ),
            "",
            table(result),
            "",
            "![caution](caution.png)",
        ]
    )
