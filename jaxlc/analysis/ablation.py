"""Ablations of d3qn_demo, each one vmapped sweep: arms x seeds in one compiled program.

    result = run_ablation(cfg, "demo_share", "runs/ablate-demo_share")

Studies (the arms' default values; ``values`` replaces them):

demo_share      the demos' share of every batch: 0 (vanilla D3QN), 0.1, 0.25, 0.5
demo_episodes   demonstration episodes the member may sample: 5, 20, 50 (the first
                episodes of one generated pool, so the smaller sets are subsets)
sampling        uniform over demos + agent data (the paper's Algorithm 1), a fixed
                demo share per batch (``ratio``), prioritized replay (DQfD)
hyper           [hyper] and [teacher] overrides (no defaults): each arm a tuple of
                ``section.key=value`` overrides in the --set syntax, e.g.
                ("hyper.gamma=0.95", "hyper.lr_final_fraction=0.1") (a tuning sweep; the
                empty arm, shown as "config", keeps the config's values). Each arm's
                D3QN hyperparameters and labelling expert are those of the config with its
                overrides (``Config.hyper_params``, ``Config.teacher_params``); the expert's
                labels count only where an arm sets hyper.teacher_margin_weight itself.

Every arm of a seed starts from the same network weights and plays the same first
scenarios (member key = PRNGKey(seed)), so differences between arms are paired. The
sampling study runs all three arms in a prioritized program (the sum trees exist for
every member): ``uniform`` and ``ratio`` there are prioritized sampling with alpha = 0
and beta = 0 (every priority 1, every weight 1), which is exactly uniform sampling
within each pool, drawn from other random numbers than the ratio sampler uses.

Outputs in the run directory: config.toml, study.json, train_metrics.csv, curves.png,
ablation.json (held-out rates per arm, pooled over seeds, with 95 % intervals),
ablation.png and report.md.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from jaxlc.analysis.figures import plot_rates
from jaxlc.config import Config, ConfigError, apply_overrides, load_config, parse_override
from jaxlc.errors import RunError
from jaxlc.files import write_text
from jaxlc.harness.experiment import train_and_evaluate
from jaxlc.harness.hosts import is_primary
from jaxlc.harness.metrics import read_csv
from jaxlc.harness.report import margin_note, plot_curves, table
from jaxlc.harness.sweep import TRACED_SECTIONS, Variant
from jaxlc.harness.trained import STUDY_FILE, read_study, study_record

STUDIES = ("demo_share", "demo_episodes", "sampling", "hyper")
DEFAULT_VALUES = {
    "demo_share": (0.0, 0.1, 0.25, 0.5),
    "demo_episodes": (5, 20, 50),
    "sampling": ("uniform", "ratio", "prioritized"),
    "hyper": None,
}
SAMPLING = {
    "uniform": {"pool_share": True, "alpha": 0.0, "beta": 0.0},
    "ratio": {"pool_share": False, "alpha": 0.0, "beta": 0.0},
    "prioritized": {"pool_share": False},
}


def arm_label(arm) -> str:
    """A hyper arm's name in reports: its overrides joined, or "config" for none."""
    return " ".join(arm) or "config"


def saved_values(study: str, values: list) -> tuple:
    """A study's values as study.json holds them (lists) back as parse_values / parse_arms give them."""
    return tuple(tuple(v) for v in values) if study == "hyper" else tuple(values)


def study_arms(study: str, values: tuple) -> list[Variant]:
    if study == "demo_share":
        return [Variant(f"share {v:g}", demo_share=float(v)) for v in values]
    if study == "demo_episodes":
        return [Variant(f"{n} episodes", demo_episodes=int(n)) for n in values]
    if study == "hyper":
        return [Variant(arm_label(arm), overrides=tuple(arm)) for arm in values]
    return [Variant(v, **SAMPLING[v]) for v in values]


def check_study(study: str) -> str:
    if study not in STUDIES:
        raise RunError(f"unknown study {study!r}; choose one of {', '.join(STUDIES)}")
    return study


def parse_values(study: str, text: str | None) -> tuple:
    """``--values`` of a study other than hyper ("0,0.1,0.5"), checked; None gives the defaults."""
    check_study(study)
    if study == "hyper":
        if text is not None:
            raise RunError("--values is not for the hyper study: give each arm with --arm SECTION.KEY=VALUE [...]")
        raise RunError("the hyper study has no default arms: give each with --arm SECTION.KEY=VALUE [...]")
    if text is None:
        return DEFAULT_VALUES[study]
    items = [v.strip() for v in text.split(",") if v.strip()]
    if not items:
        raise RunError(f"--values for {study}: give at least one value")
    try:
        if study == "demo_share":
            values = tuple(float(v) for v in items)
            bad = [v for v in values if not 0.0 <= v <= 1.0]
        elif study == "demo_episodes":
            values = tuple(int(v) for v in items)
            bad = [v for v in values if v < 1]
        else:
            values, bad = tuple(items), [v for v in items if v not in SAMPLING]
    except ValueError:
        raise RunError(f"--values for {study}: cannot read {text!r} as a comma-separated list") from None
    if bad:
        allowed = {"demo_share": "in [0, 1]", "demo_episodes": ">= 1", "sampling": f"one of {', '.join(SAMPLING)}"}
        raise RunError(f"--values for {study}: {bad} not {allowed[study]}")
    if len(set(values)) != len(values):
        raise RunError(f"--values for {study}: {list(values)} repeats a value")
    return values


def parse_arms(arms) -> tuple[tuple[str, ...], ...]:
    """The hyper study's ``--arm`` token lists, checked and normalised: each arm a tuple of
    ``section.key=value`` overrides of [hyper] or [teacher]; ``["config"]`` is the empty arm
    (the config's own values)."""
    if not arms:
        raise RunError(
            "the hyper study has no default arms: give each with --arm SECTION.KEY=VALUE [...] "
            "(--arm config: the config's own values)"
        )
    out = []
    for tokens in arms:
        if list(tokens) == ["config"]:
            out.append(())
            continue
        if "config" in tokens:
            raise RunError(f"--arm {' '.join(tokens)}: 'config' is an arm of its own (the config's values)")
        arm = [_arm_token(token) for token in tokens]
        keys = [t.split("=", 1)[0] for t in arm]
        if len(set(keys)) != len(keys):
            raise RunError(f"--arm {' '.join(arm)}: sets a key twice")
        out.append(tuple(arm))
    labels = [arm_label(a) for a in out]
    if len(set(labels)) != len(labels):
        raise RunError(f"--arm: {labels} repeats an arm")
    return tuple(out)


def _arm_token(token: str) -> str:
    """One ``--arm`` override, checked (a key of a traced section) and without spaces around "=" and the key."""
    section, key, _ = parse_override(token)  # a ConfigError unless section.key=value
    if section not in TRACED_SECTIONS:
        raise RunError(
            f"--arm {token}: only [hyper] and [teacher] keys can differ from arm to arm (they are "
            f"traced, and every arm runs in one program); set {section}.{key} for all arms with --set"
        )
    return f"{section}.{key}={token.split('=', 1)[1].strip()}"


def check_arms(cfg: Config, arms) -> None:
    """Every hyper arm applies to cfg (known keys, allowed values), before anything runs."""
    for arm in arms:
        try:
            apply_overrides(cfg, arm)
        except ConfigError as err:
            raise RunError(f"--arm {arm_label(arm)}: {err}") from None


def study_config(cfg: Config, study: str, values: tuple) -> Config:
    """cfg as the study runs it: d3qn_demo only, no BC, reference policies or ensembles; the
    sampling study in a prioritized program; enough demo episodes for demo_episodes."""
    run = dataclasses.replace(cfg.run, methods=("d3qn_demo",))
    replay, demos = cfg.replay, cfg.demos
    if study == "sampling":
        replay = dataclasses.replace(replay, mode="prioritized")
    if study == "demo_episodes":
        if replay.mode == "prioritized":
            raise RunError(
                "the demo_episodes study needs replay.mode 'ratio' or 'uniform' (the prioritized sum tree "
                "holds every demo)"
            )
        if demos.files:
            raise RunError("the demo_episodes study uses generated demonstrations; leave demos.files empty")
        demos = dataclasses.replace(demos, episodes=max(demos.episodes, max(values)))
    # An ablation chooses settings: on the tuning split unless another (not test) is named.
    split = "tuning" if cfg.eval.split == "test" else cfg.eval.split
    return dataclasses.replace(
        cfg,
        run=run,
        replay=replay,
        demos=demos,
        eval=dataclasses.replace(cfg.eval, baselines=(), ensembles=(), split=split),
    )


def _check_study(run_dir: str, study: dict, resume: bool) -> None:
    """Write study.json in a new study's directory; on resume, refuse another study."""
    path = os.path.join(run_dir, STUDY_FILE)
    if resume:
        saved = read_study(run_dir)
        if saved != json.loads(json.dumps(study)):  # tuples as the JSON lists they were saved as
            raise RunError(f"--resume {run_dir}: that directory holds the study {saved}, not {study}")
    else:
        write_text(path, json.dumps(study, indent=2) + "\n")


def run_ablation(
    cfg: Config | None, study: str, run_dir: str, values: tuple | None = None, resume: bool = False
) -> dict:
    """Train every arm x seed of ``study`` in one sweep (``train_and_evaluate`` with the arms),
    evaluate, write the study's outputs."""
    if resume and cfg is None:
        saved = read_study(run_dir)
        if saved is None:
            raise RunError(f"--resume {run_dir}: no {STUDY_FILE} there, so it is not an ablation study's directory")
        study, values = saved["study"], saved_values(saved["study"], saved["values"])
    values = parse_values(study, None) if values is None else values
    arms = study_arms(study, values)
    if cfg is not None:
        cfg = study_config(cfg, study, values)
        if study == "hyper":
            check_arms(cfg, values)
    record = study_record(study, values, arms)
    exp = train_and_evaluate(cfg, run_dir, resume, arms, on_open=lambda _: _check_study(run_dir, record, resume))
    if not is_primary():
        return {}
    return write_study_outputs(run_dir, exp.cfg, study, values, exp.evaluation["methods"], exp.rows, exp.timings)


def rewrite_outputs(run_dir: str) -> dict:
    """Rewrite a finished study's ablation.json, figures and report from its saved
    evaluation and training metrics (no training or evaluation)."""
    paths = [os.path.join(run_dir, f) for f in ("config.toml", STUDY_FILE, "ablation.json", "train_metrics.csv")]
    missing = [p for p in paths if not os.path.exists(p)]
    if missing:
        raise RunError(f"{run_dir} is not a finished study: {', '.join(missing)} missing")
    study = read_study(run_dir)
    with open(paths[2]) as f:
        old = json.load(f)
    return write_study_outputs(
        run_dir,
        load_config(paths[0], saved=True),
        study["study"],
        study["values"],
        old["arms"],
        read_csv(paths[3]),
        old["timings_s"],
    )


def learning_summary(rows: list[dict], arms: list[str], seeds: list[int]) -> dict:
    """Per arm, from the training episodes (epsilon-greedy, so below the greedy rates):
    success and collision rates over all of them and over the first quarter of each
    seed's episodes (how fast the arm learns), mean and std over seeds."""
    out = {}
    for arm in arms:
        per_seed = {f"{k}_{part}": [] for part in ("all", "first_quarter") for k in ("success", "collision")}
        for seed in seeds:
            eps = [r for r in rows if r["method"] == arm and r["seed"] == seed]
            if not eps:
                continue
            for part, sub in (("all", eps), ("first_quarter", eps[: max(len(eps) // 4, 1)])):
                for k in ("success", "collision"):
                    per_seed[f"{k}_{part}"].append(float(np.mean([r[k] for r in sub])))
        out[arm] = {
            k: {
                "mean": float(np.mean(v)) if v else float("nan"),
                "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                "per_seed": v,
            }
            for k, v in per_seed.items()
        }
    return out


def write_study_outputs(
    run_dir: str, cfg: Config, study: str, values, arm_results: dict, rows: list[dict], timings: dict
) -> dict:
    """ablation.json, curves.png, ablation.png and report.md (train_metrics.csv is
    written by the training loop at its checkpoints)."""
    names = list(arm_results)
    result = {
        "study": study,
        "values": list(values),
        "arms": arm_results,
        "split": cfg.eval.split,
        "eval_seed": cfg.eval.scenario_seed,
        "episodes_per_seed": cfg.eval_episodes_per_seed,
        "change_margin": cfg.eval.change_margin,
        "spread_success": _spread(arm_results, "success_rate"),
        "spread_collision": _spread(arm_results, "collision_rate"),
        "training": learning_summary(rows, names, list(cfg.seeds)),
        "timings_s": timings,
    }
    write_text(os.path.join(run_dir, "ablation.json"), json.dumps(result, indent=2) + "\n")
    plot_curves(rows, names, list(cfg.seeds), os.path.join(run_dir, "curves.png"))
    plot_rates(
        arm_results,
        os.path.join(run_dir, "ablation.png"),
        f"ablation of {study}: d3qn_demo, {len(cfg.seeds)} seeds, {cfg.train.env_steps} env steps, "
        f"{cfg.eval.episodes} held-out episodes per arm",
    )
    _write_report(run_dir, cfg, result)
    return result


def _value_labels(study: str, values) -> list[str]:
    return [arm_label(v) if study == "hyper" else str(v) for v in values]


def _spread(arms: dict, key: str) -> float:
    """Largest minus smallest held-out rate over the arms: how much the study matters."""
    rates = [r[key] for r in arms.values()]
    return float(max(rates) - min(rates)) if rates else 0.0


def _write_report(run_dir: str, cfg: Config, result: dict) -> None:
    lines = [
        f"# Ablation `{result['study']}`: {', '.join(_value_labels(result['study'], result['values']))}",
        "",
        (
            f"d3qn_demo, seeds {list(cfg.seeds)}, {cfg.train.env_steps} env steps per member, replay mode "
            f"`{cfg.replay.mode}`, all arms in one vmapped sweep (arms of one seed share their initial weights and "
            f"scenarios). Held-out: {result['episodes_per_seed']} greedy episodes per seed and arm."
            + margin_note(result.get("change_margin", 0.0))
        ),
        "",
        table({"methods": result["arms"]}),
        "",
        (
            f"Spread over the arms: success {100 * result['spread_success']:.1f} points, collisions "
            f"{100 * result['spread_collision']:.1f} points."
        ),
        "",
        "Per seed, held-out success % (collision %):",
        "",
    ]
    for arm, r in result["arms"].items():
        lines.append(
            f"- {arm}: "
            + ", ".join(
                f"seed {s}: {100 * v['success_rate']:.1f} ({100 * v['collision_rate']:.1f})"
                for s, v in r["per_seed"].items()
            )
        )
    lines += [
        "",
        (
            "Training episodes (epsilon-greedy), mean +- std over seeds: success and collision rates over the first "
            "quarter of each seed's episodes (learning speed) and over all of them:"
        ),
        "",
        "| arm | success, first quarter | collisions, first quarter | success, all | collisions, all |",
        "| --- | --- | --- | --- | --- |",
    ]
    pm = lambda d: f"{100 * d['mean']:.1f} +- {100 * d['std']:.1f}"
    for arm, t in result["training"].items():
        lines.append(
            f"| {arm} | {pm(t['success_first_quarter'])} | {pm(t['collision_first_quarter'])} "
            f"| {pm(t['success_all'])} | {pm(t['collision_all'])} |"
        )
    lines += [
        "",
        "![held-out rates](ablation.png)",
        "",
        "![training curves](curves.png)",
        "",
        "| stage | seconds |",
        "| --- | ---: |",
    ]
    lines += [f"| {k} | {v:.1f} |" for k, v in result["timings_s"].items()]
    write_text(os.path.join(run_dir, "report.md"), "\n".join(lines) + "\n")
