"""``jaxlc evaluate``: evaluate a saved run again (its newest checkpoint)."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc.cli.common import SPLIT_NAMES, CliError, add_episodes_flag, add_out_flag, add_set_flag

HELP = "evaluate a saved run again (in place, or into --out DIR)"
DESCRIPTION = """Evaluate a saved run again: its config.toml, newest checkpoint and BC networks play the greedy
policies on held-out scenarios, and eval.json, report.md and the figures of RUN_DIR are
rewritten (training metrics are read from train_metrics.csv, not recomputed), or written to
--out DIR, leaving RUN_DIR as it was. A validation evaluation on other scenarios that way
keeps the held-out eval.json that `jaxlc analyse collisions` replays. Only [eval] can change:
the networks are trained. A run trained on randomised roads ([scenario.randomize]) plays
roads drawn the same way, or with --fixed-road the config's one road ([scenario]); `jaxlc
analyse robustness --conditions road` plays a grid of other fixed roads.

With --policy PATH instead of RUN_DIR: one exported policy (RUN/policies/<method>_seed<seed>.msgpack)
plays its seed's held-out scenarios (the run's split and change margin unless given; --episodes:
the run's episodes per seed by default); prints its success and collision rates, and with --out DIR
writes DIR/eval_<method>_seed<seed>.json. No checkpoint or run directory is read. With --policy P,
a reference policy (planner, expert, maintain, ...) plays seed 0's scenarios of the default
config's task the same way (DIR/eval_<P>.json)."""
EXAMPLES = """examples:
  jaxlc evaluate runs/default --split validation --out validation   # other scenarios; runs/default unchanged
  jaxlc evaluate runs/default --change-margin 0.05 --set eval.baselines=[] --out cautious
  jaxlc evaluate --policy runs/default/policies/d3qn_demo_seed0.msgpack --episodes 500
  jaxlc evaluate --policy planner --episodes 200 --split validation
"""


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="?", help="a run directory (jaxlc train or jaxlc ablate)")
    p.add_argument(
        "--policy",
        default=None,
        metavar="P|PATH",
        help="instead of a run directory: a reference policy (as jaxlc viz names them) on the default config's "
        "task, or an exported policy file",
    )
    add_episodes_flag(p, "held-out episodes per method, split over its seeds (eval.episodes)")
    p.add_argument(
        "--split",
        default=None,
        choices=SPLIT_NAMES,
        help="the scenario stream (eval.split: tuning, validation or test; default: the run's)",
    )
    p.add_argument(
        "--eval-seed",
        type=int,
        default=None,
        metavar="S",
        help='a custom held-out scenario seed instead (eval.seed, split "custom")',
    )
    p.add_argument(
        "--change-margin",
        type=float,
        default=None,
        metavar="M",
        help="decision-time caution of the Q-network methods (eval.change_margin; jaxlc analyse caution sweeps it)",
    )
    p.add_argument(
        "--fixed-road",
        action="store_true",
        help="play [scenario]'s one road, without the run's [scenario.randomize] (a run trained on random roads)",
    )
    add_set_flag(p, "eval.* value of the run's config", "eval.baselines=[]")
    add_out_flag(p, "eval.json, report.md and the figures, a new or empty one", default_text="RUN_DIR, rewritten")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from jaxlc.harness.report import table
    from jaxlc.harness.results import reevaluate

    if (args.run_dir is None) == (args.policy is None):
        raise CliError("name a run directory (RUN_DIR) or one policy (--policy P|PATH), not both")
    if args.policy is not None:
        return evaluate_policy_file(args)
    t0 = time.time()
    evaluation = reevaluate(
        args.run_dir,
        args.episodes,
        args.eval_seed,
        args.out,
        args.change_margin,
        overrides=args.overrides,
        split=args.split,
        fixed_road=args.fixed_road,
    )
    print(table(evaluation))
    print(f"\nevaluated in {time.time() - t0:.1f} s; report: {os.path.join(args.out or args.run_dir, 'report.md')}")
    return 0


def evaluate_policy_file(args: argparse.Namespace) -> int:
    """``jaxlc evaluate --policy P|PATH``: one reference policy or exported network, no run directory."""
    import json

    from jaxlc.cli.viz import load_policy_arg
    from jaxlc.config import is_change_margin, load_config
    from jaxlc.evaluation.heldout import SPLITS
    from jaxlc.evaluation.policies import POLICIES
    from jaxlc.files import write_text
    from jaxlc.harness.policy_file import evaluate_policy
    from jaxlc.harness.report import table
    from jaxlc.harness.results import evaluate_reference

    if args.overrides or args.fixed_road:
        flag = "--set" if args.overrides else "--fixed-road"
        raise CliError(f"{flag} changes a run's config; with --policy use --episodes, --eval-seed and --change-margin")
    if args.episodes is not None and args.episodes < 1:
        raise CliError(f"--episodes must be >= 1, got {args.episodes}")
    if args.change_margin is not None and not is_change_margin(args.change_margin):
        raise CliError(f"--change-margin must be a finite number >= 0, got {args.change_margin}")
    if args.split is not None and args.eval_seed is not None:
        raise CliError("--split and --eval-seed: give one of them")
    if args.policy in POLICIES:  # a reference policy on the default config's task, seed 0's scenarios
        if args.change_margin is not None:
            raise CliError(f"--change-margin is for Q-networks; {args.policy} is a reference policy")
        cfg, method, seed, default_margin, name = load_config(None), args.policy, 0, 0.0, args.policy
        play = lambda episodes, eval_seed, margin: evaluate_reference(args.policy, cfg, episodes, eval_seed)
    else:
        loaded = load_policy_arg(args.policy)
        cfg, method, seed, default_margin = loaded.cfg, loaded.method, loaded.seed, loaded.change_margin
        name = f"{method}_seed{seed}"
        play = lambda episodes, eval_seed, margin: evaluate_policy(loaded, episodes, eval_seed, margin)
    out_path = None if args.out is None else os.path.join(args.out, f"eval_{name}.json")
    if out_path is not None and os.path.exists(out_path):
        raise CliError(f"--out {args.out}: {os.path.basename(out_path)} exists there; name another folder")
    episodes = cfg.eval_episodes_per_seed if args.episodes is None else args.episodes
    if args.eval_seed is not None:
        split, eval_seed = "custom", args.eval_seed
    elif args.split is not None:
        split, eval_seed = args.split, SPLITS[args.split]
    else:
        split, eval_seed = cfg.eval.split, cfg.eval.scenario_seed
    margin = default_margin if args.change_margin is None else args.change_margin
    t0 = time.time()
    print(
        f"evaluating {name} on {episodes} held-out episodes ({split} split, scenario seed {eval_seed})...", flush=True
    )
    result = play(episodes, eval_seed, margin)
    print(table({"methods": {name: result}}))
    print(
        f"\n{name}: success {result['success_rate']:.3f}, collision {result['collision_rate']:.3f} over "
        f"{result['episodes']} episodes ({time.time() - t0:.1f} s)"
    )
    if out_path is not None:
        record = {
            "policy": args.policy if args.policy in POLICIES else os.path.abspath(args.policy),
            "method": method,
            "seed": seed,
            "split": split,
            "eval_seed": eval_seed,
            "episodes": episodes,
            "change_margin": margin,
            "result": result,
        }
        write_text(out_path, json.dumps(record, indent=2) + "\n")
        print(f"-> {out_path}")
    return 0
