"""``jaxlc demos``: generate, summarise and record demonstration files."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc.cli.common import CliError, add_config_flags, add_episodes_flag, add_out_flag, config_from_args

HELP = "demonstration files: generate, info, record"
EXAMPLES = """examples:
  jaxlc demos generate --episodes 50                 # demos/expert.npz
  jaxlc demos info demos/expert.npz demos/human.npz
  jaxlc demos record --turn-based                    # demos/human.npz
"""
GENERATE = """Scripted demonstrations as a training run of the config generates them: the [demos] section's
demonstrator (plan: the planner, or the one-decision rule with its speed plan cruise_time,
deadline_margin), source, seed, observe_steps, watch_far_lane, hesitation, speed_noise and
episodes, on the config's scenario. Writes DIR/<demos.source>.npz
(all episodes: training drops the collided ones itself, with demos.drop_collisions)."""
GENERATE_EXAMPLES = """examples:
  jaxlc demos generate --episodes 50
  jaxlc demos generate --config paper --set demos.seed=1 --out my_demos   # my_demos/expert.npz
"""
INFO_EXAMPLES = """examples:
  jaxlc demos info demos/expert.npz
  jaxlc demos info demos/expert.npz demos/human.npz     # and the two merged
"""
RECORD = """Drive yourself with the keyboard (pygame): W/S speed, A/D lane change, space maintain, Esc
stops and saves. Writes DIR/human.npz; --append adds to it."""
RECORD_EXAMPLES = """examples:
  jaxlc demos record                       # real time, 2 decisions/s
  jaxlc demos record --turn-based --append # one decision per key press, added to demos/human.npz
"""


def add_parser(sub) -> None:
    p = sub.add_parser("demos", help=HELP, description=HELP, epilog=EXAMPLES)
    commands = p.add_subparsers(dest="demos_command", required=True, metavar="COMMAND")
    gen = commands.add_parser(
        "generate", help="scripted demonstrations of a config's [demos]", description=GENERATE, epilog=GENERATE_EXAMPLES
    )
    add_config_flags(gen, example="demos.seed=1")
    add_episodes_flag(gen, "episodes to generate (demos.episodes)")
    add_out_flag(gen, "<demos.source>.npz", default="demos")
    gen.set_defaults(func=generate)
    info = commands.add_parser(
        "info",
        help="summarise demo files (and their merge)",
        description="Summarise demo files, and with several, their merge.",
        epilog=INFO_EXAMPLES,
    )
    info.add_argument("files", nargs="+", metavar="FILE")
    info.set_defaults(func=show_info)
    rec = commands.add_parser(
        "record", help="drive yourself with the keyboard", description=RECORD, epilog=RECORD_EXAMPLES
    )
    add_out_flag(rec, "human.npz", default="demos")
    rec.add_argument("--append", action="store_true", help="add to DIR/human.npz instead of replacing it")
    rec.add_argument("--turn-based", action="store_true", help="wait for a key at each decision")
    rec.add_argument(
        "--scenario-seed",
        type=int,
        default=None,
        metavar="S",
        help="the first episode's scenario seed (default: time-based)",
    )
    rec.add_argument("--scale", type=int, default=4, metavar="K", help="BEV zoom in the window (default: 4)")
    rec.set_defaults(func=record)


def summary(demos, name: str) -> str:
    """A few lines on a DemoSet: source, format, episodes, outcomes, action histogram."""
    import numpy as np

    from jaxlc import actions

    counts = np.bincount(demos.actions, minlength=actions.NUM_ACTIONS)
    total = max(int(counts.sum()), 1)
    hist = "  ".join(f"{actions.ACTION_NAMES[a]} {c} ({100 * c / total:.0f} %)" for a, c in enumerate(counts))
    meta = demos.metadata
    lines = [
        (
            f"{name}: {meta['source']} demos, format v{meta['format_version']}, jaxlc {meta.get('jaxlc_version')}, "
            f"created {meta.get('created')}"
        ),
        (
            f"  episodes {demos.num_episodes}, transitions {demos.num_transitions}, frames {demos.frames.shape[0]} "
            f"of {demos.frames.shape[1]}x{demos.frames.shape[2]}"
        ),
        (
            f"  success {int(demos.success.sum())}, collisions {int(demos.collision.sum())}, "
            f"mean length {demos.lengths.mean():.1f} decisions"
        ),
        f"  actions: {hist}",
    ]
    return "\n".join(lines)


def generate(args: argparse.Namespace) -> int:
    from jaxlc.demos import format as demo_format
    from jaxlc.harness.experiment import generate_config_demos

    cfg = config_from_args(args, [f"demos.episodes={args.episodes}"] if args.episodes is not None else [])
    path = os.path.join(args.out, f"{cfg.demos.source}.npz")
    t0 = time.perf_counter()

    def progress(done):
        print(f"  {done}/{cfg.demos.episodes} episodes ({time.perf_counter() - t0:.1f} s)", flush=True)

    demos = generate_config_demos(cfg, progress)  # as a run generates them
    demo_format.save(demos, path)
    print(summary(demos, path))
    return 0


def show_info(args: argparse.Namespace) -> int:
    from jaxlc.demos import format as demo_format

    sets = [demo_format.load(path) for path in args.files]
    for path, demos in zip(args.files, sets):
        print(summary(demos, path))
    if len(sets) > 1:
        print(summary(demo_format.merge(sets), f"all {len(sets)} files merged"))
    return 0


def record(args: argparse.Namespace) -> int:
    from jaxlc.demos.recorder import record as record_demos

    if args.scale < 1:
        raise CliError(f"--scale must be >= 1, got {args.scale}")
    path = os.path.join(args.out, "human.npz")  # the recorder says what it saved there
    record_demos(path, turn_based=args.turn_based, append=args.append, seed=args.scenario_seed, scale=args.scale)
    return 0
