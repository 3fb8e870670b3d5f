"""Where a trained run's collisions come from: ``python -m jaxlc.collisions RUN_DIR``.

    python -m jaxlc.collisions runs/default

Replays the held-out scenarios of the run's eval.json for every policy and classifies
each collision (during the ego's own lane change or not, the decision that change began
at, the vehicle hit ahead or behind, whether the scripted expert would have begun that
change); writes collisions.json and collisions.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jaxlc.collisions", description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=None,
                   help="held-out episodes per policy, split over its seeds (default: those of eval.json)")  # fmt: skip
    args = p.parse_args(argv)
    from jaxlc.training.collisions import collision_table, diagnose_collisions, expert_table, failed_check_table
    from jaxlc.training.run import RunError

    try:
        t0 = time.time()
        result = diagnose_collisions(args.run_dir, args.episodes)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(collision_table(result))
    print()
    print(expert_table(result))
    print()
    print(failed_check_table(result))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.run_dir, 'collisions.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
