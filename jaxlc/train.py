"""Train, evaluate and report a sweep: ``python -m jaxlc.train [--config configs/default.toml]``.

    python -m jaxlc.train                                  # the default config (~61 min on 2 CPU cores)
    python -m jaxlc.train --config configs/quick.toml      # a third of its env steps (~23 min)
    python -m jaxlc.train --config configs/paper.toml      # the paper's protocol
    python -m jaxlc.train --seeds 5 --methods d3qn_demo,d3qn --set train.env_steps=60000
    python -m jaxlc.train --demos my_demos.npz             # human (or expert) demonstration files
    python -m jaxlc.train --resume runs/default            # continue a killed run
    python -m jaxlc.train --out /shared/run --coordinator host0:1234 --num-processes 2 --process-id 0  # (and 1)

Writes config.toml, train_metrics.csv, eval.json, report.md, curves.png, trace.png,
episode.gif and checkpoints/ into the run directory (``--out``, default
``runs/<config name>``, or ``runs/<config name>-2``... if that holds a run already).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

DEFAULT_CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "default.toml")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m jaxlc.train", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2])  # fmt: skip
    p.add_argument("--config", default=None, help="TOML config (default: configs/default.toml)")
    p.add_argument("--seeds", type=int, default=None, help="number of seeds (run.seeds)")
    p.add_argument("--methods", default=None, help="comma-separated, from d3qn_demo,d3qn,bc,d3qn_dagger (run.methods)")
    p.add_argument("--demos", default=None, help="comma-separated demo files (demos.files); default: generated")
    p.add_argument("--out", default=None, help="run directory (default: runs/<run.name>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value (repeatable), e.g. --set train.env_steps=4000")  # fmt: skip
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    multi = p.add_argument_group("several processes (jax.distributed; see jaxlc/training/hosts.py)")
    multi.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address")
    multi.add_argument("--num-processes", type=int, default=None)
    multi.add_argument("--process-id", type=int, default=None)
    return p


def fresh_run_dir(base: str) -> str:
    """``base``, or ``base-2``, ``base-3``... : the first that holds no run (for runs
    without --out, so the main command can be run again; an explicit --out never is)."""
    candidate, n = base, 1
    while os.path.exists(os.path.join(candidate, "config.toml")):
        n += 1
        candidate = f"{base}-{n}"
    return candidate


def resolve_config(args):
    from jaxlc.config import load_config

    overrides = list(args.overrides)
    if args.seeds is not None:
        overrides.append(f"run.seeds={args.seeds}")
    if args.methods is not None:
        names = [m.strip() for m in args.methods.split(",") if m.strip()]
        overrides.append("run.methods=[" + ", ".join(f'"{m}"' for m in names) + "]")
    if args.demos is not None:
        files = [os.path.abspath(f.strip()) for f in args.demos.split(",") if f.strip()]
        overrides.append("demos.files=[" + ", ".join(f'"{f}"' for f in files) + "]")
    return load_config(args.config or DEFAULT_CONFIG, overrides)


def start_processes(args) -> None:
    """Join a multi-process job when --coordinator is given (before any JAX work)."""
    multi = (args.coordinator, args.num_processes, args.process_id)
    if all(v is None for v in multi):
        return
    from jaxlc.training.run import RunError

    if any(v is None for v in multi):
        raise RunError("several processes need all of --coordinator, --num-processes and --process-id")
    if args.out is None and args.resume is None:
        raise RunError("several processes need --out (or --resume): one run directory every process can see")
    from jaxlc.training import hosts

    try:
        hosts.initialize(args.coordinator, args.num_processes, args.process_id)
    except ValueError as err:
        raise RunError(str(err)) from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from jaxlc.config import ConfigError
    from jaxlc.training.run import NonFiniteError, RunError, run_experiment

    try:
        start_processes(args)
        given = args.config is not None or args.overrides or args.seeds or args.methods or args.demos
        if args.resume is not None:
            cfg = resolve_config(args) if given else None
            run_dir = args.resume
        else:
            cfg = resolve_config(args)
            run_dir = args.out or fresh_run_dir(os.path.join("runs", cfg.run.name))
        import jax

        where = f", process {jax.process_index()} of {jax.process_count()}" if jax.process_count() > 1 else ""
        print(f"jaxlc.train: run directory {run_dir}; JAX {jax.__version__} on {jax.default_backend()} "
              f"({', '.join(str(d) for d in jax.devices())}){where}", flush=True)  # fmt: skip
        t0 = time.time()
        evaluation = run_experiment(cfg, run_dir, resume=args.resume is not None)
    except (ConfigError, RunError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except NonFiniteError as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    from jaxlc.training import hosts
    from jaxlc.training.report import table

    if not hosts.is_primary():
        print(f"done in {(time.time() - t0) / 60:.1f} min (process 0 evaluates and writes the report)")
        return 0
    print("\n" + table(evaluation))
    print(f"\ndone in {(time.time() - t0) / 60:.1f} min; report: {os.path.join(run_dir, 'report.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
