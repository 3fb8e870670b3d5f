"""Ablations of d3qn_demo as one vmapped sweep each: ``python -m jaxlc.ablate STUDY``.

    python -m jaxlc.ablate demo_share                      # 0, 0.1, 0.25, 0.5 on configs/default.toml
    python -m jaxlc.ablate demo_episodes --values 5,20,50
    python -m jaxlc.ablate sampling --seeds 2 --set train.env_steps=20000
    python -m jaxlc.ablate hyper --values "gamma=0.9;gamma=0.95,lr_final_fraction=0.1"   # tuning arms
    python -m jaxlc.ablate --resume runs/ablate-demo_share  # continue a killed study
    python -m jaxlc.ablate --report runs/ablate-demo_share  # rewrite a finished study's report and figures

Writes config.toml, study.json, train_metrics.csv, curves.png, ablation.json,
ablation.png and report.md into the run directory (``--out``, default
``runs/ablate-<study>``, or ``-2``, ``-3``... if that holds a run already).
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    from jaxlc.train import DEFAULT_CONFIG, fresh_run_dir

    p = argparse.ArgumentParser(prog="python -m jaxlc.ablate", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2])  # fmt: skip
    p.add_argument("study", nargs="?", help="demo_share, demo_episodes, sampling or hyper")
    p.add_argument("--values", default=None, help="comma-separated arm values (default: the study's)")
    p.add_argument("--config", default=None, help="TOML config (default: configs/default.toml)")
    p.add_argument("--seeds", type=int, default=None, help="number of seeds (run.seeds)")
    p.add_argument("--out", default=None, help="run directory (default: runs/ablate-<study>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value (repeatable)")  # fmt: skip
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the study in DIR")
    p.add_argument("--report", default=None, metavar="DIR", help="rewrite DIR's outputs from its saved results")
    args = p.parse_args(argv)
    from jaxlc.config import ConfigError, load_config
    from jaxlc.training.ablation import parse_values, rewrite_outputs, run_ablation
    from jaxlc.training.report import table
    from jaxlc.training.run import RunError

    try:
        t0 = time.time()
        if args.report:
            run_dir = args.report
            result = rewrite_outputs(run_dir)
        else:
            if args.resume:
                if args.study or args.values or args.config or args.seeds or args.overrides or args.out:
                    raise RunError("--resume DIR takes no other arguments: the study and config are read from DIR")
                cfg, study, values, run_dir = None, None, None, args.resume
            else:
                if not args.study:
                    raise RunError("name a study: demo_share, demo_episodes, sampling or hyper")
                study, values = args.study, parse_values(args.study, args.values)
                overrides = list(args.overrides) + ([f"run.seeds={args.seeds}"] if args.seeds is not None else [])
                cfg = load_config(args.config or DEFAULT_CONFIG, overrides)
                run_dir = args.out or fresh_run_dir(os.path.join("runs", f"ablate-{study}"))
            result = run_ablation(cfg, study, run_dir, values, resume=bool(args.resume))
    except (ConfigError, RunError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table({"methods": result["arms"]}))
    print(f"\n{result['study']}: success spread {100 * result['spread_success']:.1f} points, collision spread "
          f"{100 * result['spread_collision']:.1f} points; {time.time() - t0:.0f} s; report: "
          f"{os.path.join(run_dir, 'report.md')}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
