"""``jaxlc ablate``: an ablation of d3qn_demo, all arms x seeds in one vmapped sweep."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc.cli.common import (
    CliError,
    add_config_flags,
    add_out_flag,
    add_print_config_flag,
    config_from_args,
    fresh_run_dir,
    print_config,
    saved_config,
    stopped,
)

HELP = "an ablation study of d3qn_demo, as one vmapped sweep"
DESCRIPTION = """Ablations of d3qn_demo, each study's arms x seeds as one vmapped sweep (jaxlc/analysis/ablation.py):
demo_share (0, 0.1, 0.25, 0.5), demo_episodes (5, 20, 50) and sampling (uniform, ratio,
prioritized) take --values; hyper takes its arms as --arm, each one or more [hyper] / [teacher]
overrides in the --set syntax (--arm config: the config's own values). Writes config.toml,
study.json, train_metrics.csv, curves.png, ablation.json, ablation.png and report.md into the
run directory (--out DIR, default runs/ablate-<study>, or -2, -3 ... if that holds a run)."""
EXAMPLES = """examples:
  jaxlc ablate demo_episodes --values 5,20,50 --seeds 2
  jaxlc ablate hyper --arm config --arm hyper.gamma=0.9 --arm hyper.gamma=0.95 hyper.lr_final_fraction=0.1
  jaxlc ablate --resume runs/ablate-demo_episodes     # continue a killed study
  jaxlc ablate --report runs/ablate-demo_episodes     # rewrite a finished study's report and figures
"""


def add_parser(sub) -> None:
    p = sub.add_parser("ablate", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("study", nargs="?", metavar="STUDY", help="demo_share, demo_episodes, sampling or hyper")
    p.add_argument(
        "--values",
        default=None,
        metavar="V1,V2,...",
        help="comma-separated arm values of demo_share, demo_episodes or sampling (default: the study's)",
    )
    p.add_argument(
        "--arm",
        action="append",
        nargs="+",
        default=None,
        metavar="SECTION.KEY=VALUE",
        help="one arm of the hyper study: [hyper] and [teacher] overrides (repeatable; "
        "--arm config: the config's own values)",
    )
    add_config_flags(p)
    p.add_argument("--seeds", type=int, default=None, metavar="N", help="training seeds per arm (run.seeds)")
    add_out_flag(p, "the study", default_text="runs/ablate-<study>")
    add_print_config_flag(p, "the config the study runs (its config.toml; with --resume or --report, DIR's)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the study in DIR")
    p.add_argument("--report", default=None, metavar="DIR", help="rewrite DIR's outputs from its saved results")
    p.set_defaults(func=main)


def study_and_values(args: argparse.Namespace) -> tuple[str, tuple]:
    """The study and its arms' values: --values for every study but hyper, --arm for hyper."""
    from jaxlc.analysis.ablation import check_study, parse_arms, parse_values

    if not args.study:
        raise CliError("name a study (demo_share, demo_episodes, sampling or hyper), or --resume DIR / --report DIR")
    study = check_study(args.study)
    if study == "hyper":
        if args.values is not None:
            raise CliError("--values is not for the hyper study: give each arm with --arm SECTION.KEY=VALUE [...]")
        return study, parse_arms(args.arm)
    if args.arm:
        raise CliError(f"--arm is for the hyper study only; give the {study} study's values with --values")
    return study, parse_values(study, args.values)


def saved_study(args: argparse.Namespace) -> str:
    """The directory of --resume or --report, which take nothing else (DIR holds the study)."""
    if args.resume and args.report:
        raise CliError("--resume and --report: give one of them")
    flag = "--resume" if args.resume else "--report"
    given = [
        name
        for name, value in (
            ("STUDY", args.study),
            ("--values", args.values),
            ("--arm", args.arm),
            ("--config", args.config),
            ("--set", args.overrides),
            ("--seeds", args.seeds),
            ("--out", args.out),
        )
        if value not in (None, [])
    ]
    if given:
        raise CliError(f"{flag} DIR takes no {', '.join(given)}: the study and its config are read from DIR")
    return args.resume or args.report


def _continuable(study, run_dir: str):
    """``study()``'s result, or the exit status after Ctrl-C or a full disk (with how to continue)."""
    try:
        return study()
    except (KeyboardInterrupt, OSError) as err:
        code = stopped(err, f"jaxlc ablate --resume {run_dir}")
        if code is None:
            raise
        return code


def main(args: argparse.Namespace) -> int:
    from jaxlc.analysis.ablation import check_arms, rewrite_outputs, run_ablation, study_config
    from jaxlc.harness.report import table

    t0 = time.time()
    if args.resume or args.report:
        run_dir = saved_study(args)
        if args.print_config:
            return print_config(saved_config(run_dir, "--resume" if args.resume else "--report"))
        if args.report:
            result = rewrite_outputs(run_dir)
        else:
            result = _continuable(lambda: run_ablation(None, None, run_dir, resume=True), run_dir)
    else:
        study, values = study_and_values(args)
        cfg = config_from_args(args, [f"run.seeds={args.seeds}"] if args.seeds is not None else [])
        if args.print_config:
            cfg = study_config(cfg, study, values)
            if study == "hyper":
                check_arms(cfg, values)
            return print_config(cfg)
        run_dir = args.out or fresh_run_dir(os.path.join("runs", f"ablate-{study}"))
        result = _continuable(lambda: run_ablation(cfg, study, run_dir, values), run_dir)
    if isinstance(result, int):
        return result
    print(table({"methods": result["arms"]}))
    print(
        f"\n{result['study']}: success spread {100 * result['spread_success']:.1f} points, collision spread "
        f"{100 * result['spread_collision']:.1f} points; {time.time() - t0:.0f} s; report: "
        f"{os.path.join(run_dir, 'report.md')}"
    )
    return 0
