"""Compare trained settings on the safety / success plane: ``python -m jaxlc.tradeoff SPEC ...``.

    python -m jaxlc.tradeoff "far-lane demos=runs/farlane-demo,runs/farlane-demo-val" \\
        "DAgger=runs/farlane-dagger:d3qn_dagger,runs/farlane-dagger-val:d3qn_dagger" --out tradeoff.png

Each SPEC is LABEL=DIR[:KEY][,DIR[:KEY]...]: the eval.json (or a study's ablation.json) of
each DIR, for the method or arm KEY (default d3qn_demo, or the directory's only one),
pooled. Prints a markdown table and writes the figure.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jaxlc.tradeoff", description=__doc__.splitlines()[0])
    p.add_argument("settings", nargs="+", metavar="SPEC", help="LABEL=DIR[:KEY][,DIR[:KEY]...]")
    p.add_argument("--out", default="tradeoff.png", help="figure path (default: tradeoff.png)")
    p.add_argument("--title", default="held-out collision and success rates")
    args = p.parse_args(argv)
    from jaxlc.training.report import plot_tradeoff
    from jaxlc.training.tradeoff import TradeoffError, read_setting, table

    try:
        settings = [read_setting(spec) for spec in args.settings]
    except (TradeoffError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table(settings))
    plot_tradeoff(settings, args.out, args.title)
    print(f"\nfigure: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
