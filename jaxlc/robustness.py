"""Evaluate a trained run on unseen scenarios: ``python -m jaxlc.robustness RUN_DIR``.

    python -m jaxlc.robustness runs/default --episodes 600

Denser traffic (25 vehicles) and slower / faster traffic than in training, without
retraining; writes robustness.json, robustness.png and robustness.md into RUN_DIR.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jaxlc.robustness", description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=None,
                   help="held-out episodes per policy and condition, split over its seeds (default: eval.episodes)")  # fmt: skip
    args = p.parse_args(argv)
    from jaxlc.training.report import robustness_table
    from jaxlc.training.robustness import evaluate_robustness
    from jaxlc.training.run import RunError

    try:
        t0 = time.time()
        result = evaluate_robustness(args.run_dir, args.episodes)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(robustness_table(result))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.run_dir, 'robustness.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
