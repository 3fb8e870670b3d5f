"""``jaxlc viz``: one episode of a policy as a GIF (jaxlc.viz)."""

from __future__ import annotations

import argparse
import os

from jaxlc.cli.common import CliError, add_out_flag

HELP = "one episode of a policy as a GIF"
DESCRIPTION = """Writes a GIF of one episode of a reference policy (jaxlc.evaluation.policies) on the default scenario:
the colour scene on top, the agent's newest BEV frame (scaled up) and a HUD below; one frame
per decision (0.5 s), played in real time at the default --fps 2. Writes
DIR/episode_<policy>_<scenario seed>.gif."""
EXAMPLES = """examples:
  jaxlc viz                                        # ./episode_random_0.gif
  jaxlc viz --policy expert --scenario-seed 3 --out gifs
"""


def add_parser(sub) -> None:
    from jaxlc.evaluation.policies import POLICIES

    p = sub.add_parser("viz", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("--policy", default="random", choices=sorted(POLICIES), metavar="P",
                   help=f"one of {', '.join(sorted(POLICIES))} (default: random)")  # fmt: skip
    p.add_argument("--scenario-seed", type=int, default=0, metavar="S", help="the episode's scenario seed (default: 0)")
    p.add_argument("--fps", type=float, default=2.0, metavar="F", help="frames per second (default: 2, real time)")
    add_out_flag(p, "the GIF", default=".")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from jaxlc import viz
    from jaxlc.env import LaneChangeEnv

    if not args.fps > 0:
        raise CliError(f"--fps must be > 0, got {args.fps}")
    path = os.path.join(args.out, f"episode_{args.policy}_{args.scenario_seed}.gif")
    frames = viz.run_episode(LaneChangeEnv(), args.policy, args.scenario_seed)
    viz.write_gif(frames, path, args.fps)
    print(f"{args.policy} policy, scenario seed {args.scenario_seed}: {frames.outcome} after "
          f"{len(frames.scenes) - 1} decisions -> {path}")  # fmt: skip
    return 0
