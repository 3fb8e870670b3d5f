"""The demonstrators on the paper's task, the ceiling a larger search reaches, and their cost.

    python -m benchmarks.demonstrator                      # the main job's test scenarios
    python -m benchmarks.demonstrator --split tuning --seeds 1 --episodes 400 --no-ceiling

Plays the planning demonstrator (``jaxlc.demos.planner``, noiseless, as the ``planner``
baseline) and the scripted rule (``expert_far_lane``) on the held-out scenarios the main job
evaluates its reference policies on: ``--seeds`` seeds of ``--split``, ``--episodes`` each
(the default: 3 x 334 of the test split). The ceiling: a scenario counts as solvable when
any of ``VARIANTS`` (the planner with other margins, checks, more plans and longer
horizons) reaches the shoulder lane within the goal distance without a collision; it is a
lower bound on the share that can be solved, and no setting is chosen on it. Prints a
markdown table with 95 % Wilson intervals and each policy's seconds (compile included);
``--time-decision`` adds the planner's cost per decision, vmapped over 256 states.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxlc import LaneChangeEnv
from jaxlc.demos.expert import ExpertParams
from jaxlc.demos.planner import PlannerConfig, PlannerParams, planner_action
from jaxlc.evaluation.heldout import SPLITS, driving, eval_key
from jaxlc.evaluation.policies import make_policy, planning_policy
from jaxlc.evaluation.rollout import episode_outcomes
from jaxlc.evaluation.stats import wilson

# The larger search of the ceiling: (name, PlannerConfig, PlannerParams) beside the default.
VARIANTS = (
    ("margins 0.5 m, 0.5 s", PlannerConfig(), PlannerParams.default(min_gap=0.5, min_ttc=0.5)),
    ("margins 0.25 m, 0.25 s", PlannerConfig(), PlannerParams.default(min_gap=0.25, min_ttc=0.25)),
    ("margins 1 m, 1 s, present gaps ahead", PlannerConfig(ahead_checks=(0, 3)), PlannerParams.default(min_ttc=1.0)),
    ("every rule check ahead", PlannerConfig(ahead_checks=(0, 1, 2, 3, 4, 5)), PlannerParams.default()),
    ("the rule's checks for a change now", PlannerConfig(now_checks=(0, 1, 2, 3, 4, 5)), PlannerParams.default()),
    ("no rear TTC check for a change now", PlannerConfig(now_checks=(0, 3)), PlannerParams.default()),
    ("12 decisions", PlannerConfig(horizon=12), PlannerParams.default()),
    ("9 speeds, 24 decisions", PlannerConfig(num_speeds=9, horizon=24), PlannerParams.default()),
    ("11 speeds, 30 decisions", PlannerConfig(num_speeds=11, horizon=30), PlannerParams.default(min_gap=0.5)),
)
WATCHING = ExpertParams.default(watch_far_lane=True)


def rate(flags: np.ndarray) -> str:
    k, n = int(flags.sum()), flags.size
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def play(env, policy, keys, episodes):
    run = jax.jit(lambda k, p: episode_outcomes(env, policy, k, p, episodes))
    t0 = time.perf_counter()
    outs = [jax.tree.map(np.asarray, run(k, env.default_params)) for k in keys]
    return jax.tree.map(lambda *x: np.concatenate(x), *outs), time.perf_counter() - t0


def row(name, out, seconds):
    d = driving(out)
    return (
        f"| {name} | {rate(out.collision)} | {rate(out.success)} | {d['ego_speed_mean']:.2f} "
        f"| {d['ego_speed_p5']:.2f} | {d['decisions_per_episode']:.1f} | {seconds:.0f} |"
    )


def time_decision(env, plan_config=PlannerConfig(), n=256, rounds=5) -> float:
    _, states = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(jax.random.key(0), n), env.default_params)
    decide = jax.jit(jax.vmap(lambda s: planner_action(s, env.config, WATCHING, plan_config)))
    jax.block_until_ready(decide(states))
    t0 = time.perf_counter()
    for _ in range(rounds):
        jax.block_until_ready(decide(states))
    return (time.perf_counter() - t0) / rounds / n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.demonstrator", description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=sorted(SPLITS), default="test")
    parser.add_argument("--seeds", type=int, default=3, help="scenario seeds 0 .. N-1 (the main job's: 3)")
    parser.add_argument("--episodes", type=int, default=334, help="episodes per seed (the main job's: 334)")
    parser.add_argument("--no-ceiling", action="store_true", help="skip the larger search")
    parser.add_argument("--time-decision", action="store_true", help="the planner's seconds per decision")
    args = parser.parse_args(argv)
    env = LaneChangeEnv()
    keys = [eval_key(SPLITS[args.split], s) for s in range(args.seeds)]
    total = args.seeds * args.episodes
    print(f"{args.split} split, seeds 0-{args.seeds - 1}, {total} episodes per policy, default scenario\n")
    print("| policy | collision % [95 % CI] | success % [95 % CI] | ego m/s, mean | 5th pct | decisions | s |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: |")
    planner, seconds = play(env, make_policy("planner", env), keys, args.episodes)
    print(row("planner (the demonstrator)", planner, seconds), flush=True)
    rule, seconds = play(env, make_policy("expert_far_lane", env), keys, args.episodes)
    print(row("scripted rule (expert_far_lane)", rule, seconds), flush=True)
    if not args.no_ceiling:
        solved = planner.success & ~planner.collision
        for name, plan_config, params in VARIANTS:
            out, seconds = play(env, planning_policy(env, WATCHING, plan_config, params), keys, args.episodes)
            print(row(f"planner, {name}", out, seconds), flush=True)
            solved |= out.success & ~out.collision
        print(f"\nceiling (any of the {len(VARIANTS) + 1} planners, no collision): {rate(solved)} % solvable")
    if args.time_decision:
        cost = time_decision(env)
        print(f"\nthe planner: {1e3 * cost:.2f} ms per decision ({jax.default_backend()}, vmapped over 256 states)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
