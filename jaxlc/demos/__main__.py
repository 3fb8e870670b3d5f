"""Demonstrations from the command line.

    python -m jaxlc.demos generate --episodes 50 --seed 0 --out demos/expert.npz [--human-like] [--observe-steps 1]
                                   [--watch-far-lane] [--speed-noise 0.3] [--hesitation 0.2]
    python -m jaxlc.demos info demos/expert.npz [more.npz ...]
    python -m jaxlc.demos record --out demos/me.npz [--turn-based] [--append]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxlc import actions
from jaxlc.demos import format as demo_format


def cmd_generate(args) -> int:
    from jaxlc.demos.expert import ExpertParams
    from jaxlc.demos.generate import generate_demos
    from jaxlc.env import LaneChangeEnv

    if args.observe_steps < 0:
        print(f"error: --observe-steps must be >= 0, got {args.observe_steps}", file=sys.stderr)
        return 2
    for flag, p in (("--hesitation", args.hesitation), ("--speed-noise", args.speed_noise)):
        if p is not None and not 0.0 <= p <= 1.0:
            print(f"error: {flag} must be a probability in [0, 1], got {p}", file=sys.stderr)
            return 2
        if p is not None and args.human_like:
            print(f"error: {flag} cannot be combined with --human-like, which fixes hesitation 0.5 and speed noise 0.1",
                  file=sys.stderr)  # fmt: skip
            return 2
    expert = ExpertParams.of(args.human_like, args.observe_steps, args.watch_far_lane, hesitation=args.hesitation,
                             speed_noise=args.speed_noise)  # fmt: skip
    env = LaneChangeEnv()
    t0 = time.perf_counter()

    def progress(done):
        print(f"  {done}/{args.episodes} episodes ({time.perf_counter() - t0:.1f} s)", flush=True)

    demos = generate_demos(
        env, env.default_params, jax.random.key(args.seed), args.episodes, expert=expert, human_like=args.human_like,
        progress=progress,
    )
    demo_format.save(demos, args.out)
    print(summary(demos, args.out))
    return 0


def summary(demos: demo_format.DemoSet, name: str) -> str:
    counts = np.bincount(demos.actions, minlength=actions.NUM_ACTIONS)
    total = max(int(counts.sum()), 1)
    hist = "  ".join(f"{actions.ACTION_NAMES[a]} {c} ({100 * c / total:.0f} %)" for a, c in enumerate(counts))
    meta = demos.metadata
    return "\n".join(
        [
            f"{name}: {meta['source']} demos, format v{meta['format_version']}, jaxlc {meta.get('jaxlc_version')}, "
            f"created {meta.get('created')}",
            f"  episodes {demos.num_episodes}, transitions {demos.num_transitions}, frames {demos.frames.shape[0]} "
            f"of {demos.frames.shape[1]}x{demos.frames.shape[2]}",
            f"  success {int(demos.success.sum())}, collisions {int(demos.collision.sum())}, "
            f"mean length {demos.lengths.mean():.1f} decisions",
            f"  actions: {hist}",
        ]
    )


def cmd_info(args) -> int:
    sets = [demo_format.load(path) for path in args.files]
    for path, demos in zip(args.files, sets):
        print(summary(demos, path))
    if len(sets) > 1:
        print(summary(demo_format.merge(sets), f"all {len(sets)} files merged"))
    return 0


def cmd_record(args) -> int:
    from jaxlc.demos.recorder import record

    record(args.out, turn_based=args.turn_based, append=args.append, seed=args.seed, scale=args.scale)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jaxlc.demos", description="Demonstrations for jaxlc.")
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="expert demonstrations, vmapped")
    gen.add_argument("--episodes", type=int, default=50)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--out", default="demos/expert.npz")
    gen.add_argument("--human-like", action="store_true", help="reaction delay and occasional suboptimal choices")
    gen.add_argument("--observe-steps", type=int, default=0,
                     help="decisions the expert watches before its first lane change (the default config's demos: 1)")  # fmt: skip
    gen.add_argument("--watch-far-lane", action="store_true",
                     help="the expert also checks the gap against the lane beyond its target lane")  # fmt: skip
    gen.add_argument("--hesitation", type=float, default=None,
                     help="probability of postponing an acceptable lane change, per decision (default 0)")  # fmt: skip
    gen.add_argument("--speed-noise", type=float, default=None,
                     help="probability of a random speed command in place of maintain (default 0)")  # fmt: skip
    info = sub.add_parser("info", help="summarise demo files (and their merge)")
    info.add_argument("files", nargs="+")
    rec = sub.add_parser("record", help="drive yourself with the keyboard (W/S/A/D, space; Esc stops)")
    rec.add_argument("--out", default="demos/me.npz")
    rec.add_argument("--turn-based", action="store_true", help="wait for a key at each decision")
    rec.add_argument("--append", action="store_true", help="add to an existing file")
    rec.add_argument("--seed", type=int, default=None, help="first scenario seed (default: time-based)")
    rec.add_argument("--scale", type=int, default=4, help="BEV zoom in the window")
    args = parser.parse_args(argv)
    if args.command == "generate" and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        return {"generate": cmd_generate, "info": cmd_info, "record": cmd_record}[args.command](args)
    except (demo_format.DemoFormatError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
