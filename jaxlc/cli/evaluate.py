"""``jaxlc evaluate``: evaluate a saved run again (its newest checkpoint)."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc.cli.common import SPLIT_NAMES, add_episodes_flag, add_out_flag, add_set_flag

HELP = "evaluate a saved run again (in place, or into --out DIR)"
DESCRIPTION = """Evaluate a saved run again: its config.toml, newest checkpoint and BC networks play the greedy
policies on held-out scenarios, and eval.json, report.md and the figures of RUN_DIR are
rewritten (training metrics are read from train_metrics.csv, not recomputed), or written to
--out DIR, leaving RUN_DIR as it was. A validation evaluation on other scenarios that way
keeps the held-out eval.json that `jaxlc analyse collisions` replays. Only [eval] can change:
the networks are trained."""
EXAMPLES = """examples:
  jaxlc evaluate runs/default --episodes 200
  jaxlc evaluate runs/default --split validation --out validation   # other scenarios; runs/default unchanged
  jaxlc evaluate runs/default --change-margin 0.05 --set eval.baselines=[] --out cautious
"""


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (jaxlc train or jaxlc ablate)")
    add_episodes_flag(p, "held-out episodes per method, split over its seeds (eval.episodes)")
    p.add_argument("--split", default=None, choices=SPLIT_NAMES,
                   help="the scenario stream (eval.split: tuning, validation or test; default: the run's)")  # fmt: skip
    p.add_argument("--eval-seed", type=int, default=None, metavar="S",
                   help="a custom held-out scenario seed instead (eval.seed, split \"custom\")")  # fmt: skip
    p.add_argument("--change-margin", type=float, default=None, metavar="M",
                   help="decision-time caution of the Q-network methods (eval.change_margin; "
                        "jaxlc analyse caution sweeps it)")  # fmt: skip
    add_set_flag(p, "eval.* value of the run's config", "eval.baselines=[]")
    add_out_flag(p, "eval.json, report.md and the figures, a new or empty one", default_text="RUN_DIR, rewritten")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from jaxlc.training.report import table
    from jaxlc.training.results import reevaluate

    t0 = time.time()
    evaluation = reevaluate(args.run_dir, args.episodes, args.eval_seed, args.out, args.change_margin,
                            overrides=args.overrides, split=args.split)  # fmt: skip
    print(table(evaluation))
    print(f"\nevaluated in {time.time() - t0:.1f} s; report: {os.path.join(args.out or args.run_dir, 'report.md')}")
    return 0
