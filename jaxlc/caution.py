"""Decision-time caution on a trained run: ``python -m jaxlc.caution RUN_DIR --margins 0,0.05,0.1``.

    python -m jaxlc.caution runs/default --margins 0,0.05,0.1,0.2 --seeds 6000000,7000000 --methods d3qn_demo

The run's Q-networks, without retraining, take a lane-change action only where its
Q-value beats the best decision in lane by the margin (and that decision otherwise);
every margin plays the same scenarios.
Pick a margin on scenario seeds other than the held-out eval.seed (9000000 by default),
then confirm it there (``--seeds 9000000``) or with ``python -m jaxlc.evaluate RUN_DIR
--change-margin M --out DIR``. Writes caution.json, caution.md and caution.png into
RUN_DIR, or into ``--out DIR``.

``--ensemble mean,unanimous`` adds each method's seed networks deciding together, as one
policy on the same scenarios: the argmax of their mean Q, with the margin on the mean
("mean") or a lane change only where every network leads with it by the margin
("unanimous").
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _numbers(text: str, kind, flag: str) -> list:
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{flag} {text!r}: expected comma-separated numbers") from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jaxlc.caution", description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--margins", required=True, type=lambda t: _numbers(t, float, "--margins"),
                   help="comma-separated change margins (Q-value units; 0 is the plain argmax)")  # fmt: skip
    p.add_argument("--seeds", default=None, type=lambda t: _numbers(t, int, "--seeds"),
                   help="comma-separated scenario seeds, pooled (default: the run's held-out eval.seed)")  # fmt: skip
    p.add_argument("--methods", default=None, help="comma-separated Q-network methods (default: all of the run's)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per method and scenario seed (default: eval.episodes)")  # fmt: skip
    p.add_argument("--ensemble", default="",
                   help="comma-separated rules (mean, unanimous): also each method's seed networks deciding "
                        "together, on the same scenarios")  # fmt: skip
    p.add_argument("--out", default=None, help="write caution.json, .md and .png here instead of into RUN_DIR")
    args = p.parse_args(argv)
    from jaxlc.training.caution import caution_curve, table
    from jaxlc.training.run import RunError

    methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        t0 = time.time()
        rules = [r.strip() for r in args.ensemble.split(",") if r.strip()]
        result = caution_curve(args.run_dir, args.margins, args.seeds, methods, args.episodes, args.out, rules)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table(result))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.out or args.run_dir, 'caution.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
