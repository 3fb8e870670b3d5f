"""Outcomes of the reference policies on seeded episodes of the default scenario.

    python -m benchmarks.policy_baselines --episodes 1000 --seed 0

One episode per environment, all vmapped; prints a markdown table of success,
collision, failure (240 m passed) and truncation rates with 95 % Wilson intervals.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxlc import LaneChangeEnv
from jaxlc.evaluation.policies import POLICIES, make_policy
from jaxlc.evaluation.rollout import episode_outcomes
from jaxlc.evaluation.stats import wilson


def rate(flags: np.ndarray) -> str:
    k, n = int(flags.sum()), flags.size
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.policy_baselines", description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policies", default=",".join(POLICIES))
    args = parser.parse_args(argv)
    env = LaneChangeEnv()
    params = env.default_params
    print(f"{args.episodes} episodes per policy, seed {args.seed}, default scenario\n")
    print("| policy | success | collision | failure (240 m) | truncated | return | traffic speed m/s |")
    print("| --- | --- | --- | --- | --- | ---: | ---: |")
    for name in args.policies.split(","):
        policy = make_policy(name, env)
        run = jax.jit(lambda key, p, policy=policy: episode_outcomes(env, policy, key, p, args.episodes))
        t0 = time.perf_counter()
        out = jax.tree.map(np.asarray, run(jax.random.key(args.seed), params))
        assert not out.traffic_collision.any(), "surrounding vehicles collided: simulator bug"
        print(
            f"| {name} | {rate(out.success)} | {rate(out.collision)} | {rate(out.failure)} | {rate(out.truncated)} "
            f"| {out.episode_return.mean():.2f} | {out.traffic_speed.mean():.2f} +- {out.traffic_speed.std():.2f} |",
            flush=True,
        )
        print(f"  ({time.perf_counter() - t0:.1f} s incl. compile)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
