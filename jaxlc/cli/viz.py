"""``jaxlc viz``: one episode of a policy as a GIF (jaxlc.viz)."""

from __future__ import annotations

import argparse
import os

from jaxlc.cli.common import CliError, add_out_flag

HELP = "one episode of a policy as a GIF"
DESCRIPTION = """Writes a GIF of one episode of a reference policy (jaxlc.evaluation.policies) on the default scenario,
or of an exported policy file (a trained network: RUN/policies/<method>_seed<seed>.msgpack) on
its run's scenario: the colour scene on top, the agent's newest BEV frame (scaled up) and a
HUD below; one frame per decision (0.5 s), played in real time at the default --fps 2. Writes
DIR/episode_<policy>_<scenario seed>.gif."""
EXAMPLES = """examples:
  jaxlc viz                                        # ./episode_random_0.gif
  jaxlc viz --policy expert --scenario-seed 3 --out gifs
  jaxlc viz --policy runs/default/policies/d3qn_demo_seed0.msgpack   # ./episode_d3qn_demo_seed0_0.gif
"""


def add_parser(sub) -> None:
    from jaxlc.evaluation.policies import POLICIES

    p = sub.add_parser("viz", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument(
        "--policy",
        default="random",
        metavar="P|PATH",
        help=f"one of {', '.join(sorted(POLICIES))}, or an exported policy file (default: random)",
    )
    p.add_argument("--scenario-seed", type=int, default=0, metavar="S", help="the episode's scenario seed (default: 0)")
    p.add_argument("--fps", type=float, default=2.0, metavar="F", help="frames per second (default: 2, real time)")
    add_out_flag(p, "the GIF", default=".")
    p.set_defaults(func=main)


def load_policy_arg(text: str, flag: str = "--policy"):
    """An exported policy file named on the command line; a bad one is a CliError naming it."""
    from jaxlc.harness.policy_file import PolicyFileError, load_policy

    try:
        return load_policy(text)
    except PolicyFileError as err:
        raise CliError(f"{flag}: {err}") from None


def main(args: argparse.Namespace) -> int:
    from jaxlc import viz
    from jaxlc.env import LaneChangeEnv
    from jaxlc.evaluation.policies import POLICIES

    if not args.fps > 0:
        raise CliError(f"--fps must be > 0, got {args.fps}")
    if args.policy in POLICIES:
        name, env, policy, params = args.policy, LaneChangeEnv(), args.policy, None
    elif os.path.exists(args.policy) or args.policy.endswith(".msgpack"):
        loaded = load_policy_arg(args.policy)
        name, env, policy, params = f"{loaded.method}_seed{loaded.seed}", loaded.env, loaded.policy, loaded.env_params
    else:
        raise CliError(
            f"--policy {args.policy}: expected one of {', '.join(sorted(POLICIES))} or an exported "
            f"policy file (RUN/policies/<method>_seed<seed>.msgpack)"
        )
    path = os.path.join(args.out, f"episode_{name}_{args.scenario_seed}.gif")
    frames = viz.run_episode(env, policy, args.scenario_seed, params)
    viz.write_gif(frames, path, args.fps)
    print(
        f"{name} policy, scenario seed {args.scenario_seed}: {frames.outcome} after "
        f"{len(frames.scenes) - 1} decisions -> {path}"
    )
    return 0
