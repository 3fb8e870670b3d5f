"""Trained agents on scenarios they were not trained on (no retraining).

    result = evaluate_robustness("runs/default", episodes=600)

Each condition is a set of config overrides applied to the run's own config, on one
fixed road: a run trained with [scenario.randomize] plays without it, but under "as
trained". Two sets
(``CONDITION_SETS``): "traffic", denser traffic (25 vehicles instead of 15: a different
EnvConfig, so its own compiled evaluation) and slower or faster traffic (the IDM
desired-speed range); "road", ``ROAD_GRID``: lane width, long vehicles, goal distance,
traffic size, IDM headway and MOBIL politeness one at a time. Every policy of
the run (its D3QN members, BC, each Q-network method's seeds deciding together by the
run's ``eval.ensembles`` rules, the expert as the reference, and for a run with
d3qn_dagger its teacher, the expert it learns from) plays the same held-out
scenarios of each condition. Writes robustness.json, robustness.png and
robustness.md into the run directory, or into ``out_dir`` (a new or empty directory);
the run's own outputs are left as they are.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

from jaxlc.analysis.caution import check_rules
from jaxlc.analysis.figures import plot_robustness, robustness_table
from jaxlc.config import ConfigError, apply_overrides, load_config
from jaxlc.errors import RunError
from jaxlc.evaluation.decisions import ensemble_name
from jaxlc.evaluation.policies import TEACHER
from jaxlc.files import write_text
from jaxlc.harness.report import margin_note
from jaxlc.harness.results import evaluate_run
from jaxlc.harness.rundir import CONFIG_FILE, check_out_dir
from jaxlc.harness.trained import load_trained

KMH = 1.0 / 3.6
AS_TRAINED = "as trained"  # the run's own scenarios, its randomisation included
CONDITIONS: dict[str, tuple[str, ...]] = {
    AS_TRAINED: (),
    "dense (25 vehicles)": ("env.num_vehicles=25",),
    "slow traffic (10-30 km/h)": (f"scenario.traffic_speed_min={10 * KMH}", f"scenario.traffic_speed_max={30 * KMH}"),
    "fast traffic (40-70 km/h)": (f"scenario.traffic_speed_min={40 * KMH}", f"scenario.traffic_speed_max={70 * KMH}"),
}
# The road and its traffic one quantity at a time, at the ends of the ranges real roads
# span (and [scenario.randomize] can train on). A grid point fixes its values: a range of
# one value sets the traffic's IDM headway, which [scenario] cannot.
ROAD_GRID: dict[str, tuple[str, ...]] = {
    "default road": (),
    "lanes 3.0 m": ("scenario.lane_width=3.0",),
    "lanes 3.75 m": ("scenario.lane_width=3.75",),
    "30 % long vehicles": ("scenario.long_vehicle_share=0.3",),
    "goal at 180 m": ("scenario.goal_distance=180.0",),
    "goal at 300 m": ("scenario.goal_distance=300.0",),
    "8 vehicles": ("scenario.num_vehicles=8",),
    "25 vehicles": ("env.num_vehicles=25",),
    "short headways (IDM T = 1 s)": ("scenario.randomize.traffic_time_headway=[1.0, 1.0]",),
    "impolite lane changes (MOBIL p = 0)": ("scenario.mobil_politeness=0.0",),
}
CONDITION_SETS = {
    "traffic": CONDITIONS,
    "road": ROAD_GRID,
    "all": {**CONDITIONS, **{k: v for k, v in ROAD_GRID.items() if not v or v not in CONDITIONS.values()}},
}


def condition_config(run_dir: str, overrides: tuple[str, ...], as_trained: bool = False):
    """The run's config under a condition: one fixed road, the run's [scenario.randomize]
    left out (kept only ``as_trained``), then ``overrides``."""
    try:
        cfg = load_config(os.path.join(run_dir, CONFIG_FILE), saved=True)
        return apply_overrides(cfg if as_trained else dataclasses.replace(cfg, randomize=()), list(overrides))
    except ConfigError as err:
        raise RunError(f"robustness condition {list(overrides)}: {err}") from None


def reference_policies(cfg) -> tuple[str, ...]:
    """The baselines of every condition: the expert; and for a run where a method learns
    from its labels (d3qn_dagger) the teacher too, which the far lane and the [demos] speed
    plan may make more cautious than the expert."""
    return ("expert", TEACHER) if "d3qn_dagger" in cfg.run.methods else ("expert",)


def evaluate_robustness(
    run_dir: str,
    episodes: int | None = None,
    conditions: dict | None = None,
    out_dir: str | None = None,
    ensemble_rules=None,
) -> dict:
    """Every policy of the run under every condition (default: the "traffic" set);
    ``episodes`` per policy (split over the seeds, default eval.episodes). Each Q-network
    method with >= 2 seeds also plays as its seeds deciding together, by every rule of
    ``ensemble_rules`` (default: the run's eval.ensembles; () for none). The outputs go
    to ``out_dir`` (a new or empty directory) when given, else into the run directory."""
    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    check_out_dir(out_dir)
    conditions = CONDITIONS if conditions is None else conditions
    run = load_trained(run_dir)
    rules = run.cfg.eval.ensembles if ensemble_rules is None else check_rules(ensemble_rules)
    result = {
        "episodes_per_seed": None,
        "eval_seed": run.cfg.eval.scenario_seed,
        "change_margin": run.cfg.eval.change_margin,
        "conditions": {},
        "ensembles": {},  # an ensemble's label in "conditions" -> its method
        "timings_s": {},
    }
    baselines = reference_policies(run.cfg)
    for name, overrides in conditions.items():
        cfg = condition_config(run_dir, overrides, as_trained=name == AS_TRAINED)
        ev = dataclasses.replace(cfg.eval, baselines=baselines, ensembles=rules, episodes=episodes or cfg.eval.episodes)
        cfg = dataclasses.replace(cfg, eval=ev)
        t0 = time.time()
        out = evaluate_run(cfg, run.rl_params, run.bc_params, cfg.eval_episodes_per_seed, run.members)
        policies = {}
        for method, summary in out["methods"].items():  # each method, then its seeds deciding together
            policies[method] = summary
            for rule, e in out.get("ensembles", {}).get(method, {}).items():
                label = ensemble_name(method, rule, len(e["seeds"]))
                policies[label] = e
                result["ensembles"][label] = method
        policies |= out["baselines"]
        result["conditions"][name] = {"overrides": list(overrides), **policies}
        result["episodes_per_seed"] = cfg.eval_episodes_per_seed
        result["timings_s"][name] = time.time() - t0
        print(
            f"{name}: "
            + ", ".join(
                f"{m} {100 * r['success_rate']:.1f} % success / {100 * r['collision_rate']:.1f} % collisions"
                for m, r in policies.items()
            ),
            flush=True,
        )
    out_dir = out_dir or run_dir
    write_text(os.path.join(out_dir, "robustness.json"), json.dumps(result, indent=2) + "\n")
    plot_robustness(result, os.path.join(out_dir, "robustness.png"))
    _write_report(out_dir, result)
    return result


def _write_report(run_dir: str, result: dict) -> None:
    lines = [
        "# Robustness: the trained policies on scenarios they were not trained on",
        "",
        (
            f"{result['episodes_per_seed']} held-out episodes per seed, policy and condition (the same scenarios for "
            "every policy of a condition); rates pooled over seeds, 95 % Wilson intervals."
            + margin_note(result.get("change_margin", 0.0))
        ),
        "",
        robustness_table(result),
        "",
        "![robustness](robustness.png)",
    ]
    write_text(os.path.join(run_dir, "robustness.md"), "\n".join(lines) + "\n")
