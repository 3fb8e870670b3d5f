"""The held-out rollout's time: one environment per episode against ``rollout.default_slots``.

    python -m benchmarks.eval_rollout --run runs/default        # a trained run's first Q-network
    python -m benchmarks.eval_rollout                           # a fresh network of --config (default)
    python -m benchmarks.eval_rollout --quick                   # tiny sizes (what the tests run)

Plays ``--episodes`` test-split episodes (the scenarios seed 0 of a run plays) with the greedy
Q-network and with the maintain policy (no network), each with one environment per episode
and with ``default_slots`` environments playing the episodes in turn; every setting is
compiled first, then timed over ``--repeats`` calls (median). Prints a markdown table and
checks that both slot counts give every episode the same outcome.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import jax
import numpy as np

from jaxlc.agent import d3qn
from jaxlc.config import load_config
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation import rollout
from jaxlc.evaluation.policies import maintain_policy


def time_rollout(env, policy, key, params, episodes: int, slots: int, repeats: int) -> dict:
    run = jax.jit(lambda k: rollout.episode_outcomes(env, policy, k, params, episodes, slots))
    t0 = time.perf_counter()
    out = jax.tree.map(np.asarray, run(key))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(key))
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    decisions = int(out.length.sum())
    return {"slots": slots, "compile_s": compile_s, "s": seconds, "decisions_per_s": decisions / seconds, "out": out}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.eval_rollout", description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="a trained run directory: its first Q-network plays")
    p.add_argument("--config", default=None, help="without --run: the config whose fresh network plays")
    p.add_argument("--episodes", type=int, default=334, help="episodes per setting (334: one seed's share of 1000)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="the smoke config, 8 episodes, 1 repeat")
    args = p.parse_args(argv)
    if args.quick:
        args.config, args.episodes, args.repeats = "smoke", 8, 1
    if args.run:
        from jaxlc.harness.trained import load_trained

        trained = load_trained(args.run)
        cfg = trained.cfg
        net = jax.tree.map(lambda x: x[0], trained.rl_params)
        source = f"{args.run}, member {trained.members[0]}"
    else:
        cfg = load_config(args.config)
        net = None
        source = f"a fresh network of {args.config or 'default'}"
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    if net is None:
        net = d3qn.init(jax.random.key(0), agent, env.observation_space(params).shape).params
    key = ev.eval_key(ev.SPLITS["test"], cfg.run.first_seed)
    policies = {"greedy Q-network": ev.greedy_policy(net, agent), "maintain": maintain_policy}
    slot_counts = sorted({args.episodes, rollout.default_slots(args.episodes)}, reverse=True)
    print(f"{args.episodes} test-split episodes on {jax.devices()[0].platform}; the network: {source}", flush=True)
    lines = [
        "| policy | environments | compile s | s (median) | decisions/s | vs one per episode |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    same = True
    for name, policy in policies.items():
        rows = [time_rollout(env, policy, key, params, args.episodes, s, args.repeats) for s in slot_counts]
        for r in rows:
            lines.append(
                f"| {name} | {r['slots']} | {r['compile_s']:.1f} | {r['s']:.2f} | {r['decisions_per_s']:,.0f} "
                f"| {rows[0]['s'] / r['s']:.2f}x |"
            )
            for field in ("success", "collision", "length"):
                same &= bool(np.array_equal(getattr(r["out"], field), getattr(rows[0]["out"], field)))
    print("\n".join(lines))
    print(f"\nevery episode's outcome and length the same for every environment count: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
