"""``jaxlc train``: train, evaluate and report a sweep (the main job)."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc import compile_cache
from jaxlc.cli.common import (
    CliError,
    add_config_flags,
    add_out_flag,
    add_print_config_flag,
    comma_list,
    config_from_args,
    fresh_run_dir,
    print_config,
    saved_config,
    stopped,
)

HELP = "train, evaluate and report a sweep (the main job)"
DESCRIPTION = """Train, evaluate and report a sweep: demonstrations, behaviour cloning, every D3QN method x seed
as one compiled program, the held-out evaluation and the report. The run directory (--out DIR,
default runs/<run.name>, or runs/<run.name>-2 ... if that holds a run already) gets:
  config.toml           the resolved config (--resume refuses a directory holding another)
  demos.npz             the demonstrations used
  checkpoints/          the whole sweep state (orbax); checkpoints/bc/ the BC networks
  bc_training.json      BC's steps and held-out losses
  train_metrics.csv     one row per training episode
  learning_metrics.csv  per member and chunk: loss, TD error, Q, epsilon, step size (and
                        tensorboard/ when tensorboardX is installed)
  policies/             every trained network as a small file (jaxlc.load_policy)
  eval.json, report.md  the held-out evaluation: rates, intervals, speeds, times
  curves.png, trace.png, episode.gif  training curves, one held-out episode and its GIF
Several processes (jax.distributed, jaxlc/harness/hosts.py) run one
job with --out on a shared directory and --coordinator HOST:PORT --num-processes N --process-id I."""
EXAMPLES = """examples:
  jaxlc train                                    # the default config (the README says how long)
  jaxlc train --config quick                     # a first look: fewer env steps
  jaxlc train --seeds 5 --methods d3qn_demo,d3qn --set train.env_steps=60000
  jaxlc train --resume runs/default              # continue a killed run
"""


def add_parser(sub) -> None:
    p = sub.add_parser("train", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    add_config_flags(p)
    p.add_argument("--seeds", type=int, default=None, metavar="N", help="training seeds per method (run.seeds)")
    p.add_argument(
        "--methods",
        default=None,
        metavar="a,b",
        help="comma-separated, from d3qn_demo,d3qn,bc,d3qn_dagger (run.methods)",
    )
    p.add_argument(
        "--demos",
        default=None,
        metavar="F1,F2",
        help="comma-separated demonstration files, human or expert (demos.files; default: generated)",
    )
    add_out_flag(p, "the run", default_text="runs/<run.name>")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    add_print_config_flag(p, "the resolved config (with --resume, the run's)")
    multi = p.add_argument_group("several processes (jax.distributed)")
    multi.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address")
    multi.add_argument("--num-processes", type=int, default=None, metavar="N")
    multi.add_argument("--process-id", type=int, default=None, metavar="I")
    p.set_defaults(func=main)


def resolve_config(args: argparse.Namespace):
    """--config and --set, then the shortcuts --seeds, --methods and --demos."""
    extra = []
    if args.seeds is not None:
        extra.append(f"run.seeds={args.seeds}")
    if args.methods is not None:
        extra.append("run.methods=[" + ", ".join(f'"{m}"' for m in comma_list(args.methods)) + "]")
    if args.demos is not None:
        files = [os.path.abspath(f) for f in comma_list(args.demos)]
        extra.append("demos.files=[" + ", ".join(f'"{f}"' for f in files) + "]")
    return config_from_args(args, extra)


def resumed_config(args: argparse.Namespace):
    """With --resume: the run's saved config, with --set applied on top (run_experiment
    refuses a change of what it trains); None when nothing is given."""
    if args.config is not None or args.seeds is not None or args.methods or args.demos:
        raise CliError(
            "--resume DIR continues the run with its own config: --config, --seeds, --methods and "
            "--demos are for a new run (--set may change eval.* and the checkpoint keys)"
        )
    if not args.overrides and not args.print_config:
        return None
    from jaxlc.config import apply_overrides

    return apply_overrides(saved_config(args.resume, "--resume"), args.overrides)


def start_processes(args: argparse.Namespace) -> None:
    """Join a multi-process job when --coordinator is given (before any JAX work)."""
    multi = (args.coordinator, args.num_processes, args.process_id)
    if all(v is None for v in multi):
        return
    if any(v is None for v in multi):
        raise CliError("several processes need all of --coordinator, --num-processes and --process-id")
    if args.out is None and args.resume is None:
        raise CliError("several processes need --out (or --resume): one run directory every process can see")
    from jaxlc.harness import hosts

    try:
        hosts.initialize(args.coordinator, args.num_processes, args.process_id)
    except ValueError as err:
        raise CliError(str(err)) from None


def main(args: argparse.Namespace) -> int:
    if args.print_config:
        return print_config(resumed_config(args) if args.resume else resolve_config(args))
    from jaxlc.harness.experiment import run_experiment

    start_processes(args)
    if args.resume is not None:
        cfg, run_dir = resumed_config(args), args.resume
    else:
        cfg = resolve_config(args)
        run_dir = args.out or fresh_run_dir(os.path.join("runs", cfg.run.name))
    import jax

    where = f", process {jax.process_index()} of {jax.process_count()}" if jax.process_count() > 1 else ""
    cache = compile_cache.cache_dir()
    print(
        f"jaxlc train: run directory {run_dir}; JAX {jax.__version__} on {jax.default_backend()} "
        f"({', '.join(str(d) for d in jax.devices())}){where}; "
        + (f"compiled programs cached in {cache}" if cache else "no compilation cache"),
        flush=True,
    )
    t0 = time.time()
    try:
        evaluation = run_experiment(cfg, run_dir, resume=args.resume is not None)  # a NonFiniteError exits with 3
    except (KeyboardInterrupt, OSError) as err:  # checkpoints are written aside and renamed: the last one is intact
        code = stopped(err, f"jaxlc train --resume {run_dir}")
        if code is None:
            raise
        return code
    from jaxlc.harness import hosts
    from jaxlc.harness.report import table

    if not hosts.is_primary():
        print(f"done in {(time.time() - t0) / 60:.1f} min (process 0 evaluates and writes the report)")
        return 0
    print("\n" + table(evaluation))
    print(f"\ndone in {(time.time() - t0) / 60:.1f} min; report: {os.path.join(run_dir, 'report.md')}")
    return 0
