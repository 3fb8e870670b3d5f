"""Re-evaluate a saved run: ``python -m jaxlc.evaluate RUN_DIR [--episodes N]``.

Loads the run's config.toml, its newest checkpoint and the BC networks, plays the
greedy policies on held-out scenarios, and rewrites eval.json, report.md and the
figures in RUN_DIR (training metrics are read from train_metrics.csv, not recomputed),
or writes them to ``--out DIR`` and leaves RUN_DIR as it was: a validation evaluation,

    python -m jaxlc.evaluate runs/default --seed 8000000 --out runs/default-validation

keeps the held-out ``eval.json`` that ``python -m jaxlc.collisions`` replays.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jaxlc.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=None, help="held-out episodes per method, split over its seeds (default: eval.episodes)")
    p.add_argument("--seed", type=int, default=None, help="held-out scenario seed (default: eval.seed)")
    p.add_argument("--out", default=None, help="write eval.json, report.md and the figures here (a new or empty "
                   "directory) instead of rewriting RUN_DIR's")  # fmt: skip
    p.add_argument("--change-margin", type=float, default=None, help="decision-time caution of the Q-network "
                   "methods (default: the run's eval.change_margin; python -m jaxlc.caution sweeps it)")  # fmt: skip
    args = p.parse_args(argv)
    from jaxlc.training.run import RunError, reevaluate

    try:
        t0 = time.time()
        evaluation = reevaluate(args.run_dir, args.episodes, args.seed, args.out, args.change_margin)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from jaxlc.training.report import table

    print(table(evaluation))
    print(f"\nevaluated in {time.time() - t0:.1f} s; report: {os.path.join(args.out or args.run_dir, 'report.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
