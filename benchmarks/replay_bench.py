"""Replay buffer: bytes per stored transition, add and sample throughput.

    python -m benchmarks.replay_bench            # 45 x 80 x 4, 16 envs, 100k transitions
    python -m benchmarks.replay_bench --quick    # small and fast

add: ``steps`` adds of all 16 environments inside one jitted ``lax.scan`` (how a
training loop calls it), the state donated, episodes ending with probability 1/40 per
step, timed once the buffer is full (steady state, wrapping around); transitions/s =
steps * 16 / time. sample: ``steps`` batches of 64 inside one
jitted scan from a full buffer plus a demo store (each batch reduced to a scalar so
that nothing is optimised away); batches/s per mode and n-step. update: prioritized
``update_priorities`` of a batch of 64. Every setting is compiled first, then timed
``repeats`` times; medians (min, max). Bytes per transition count frames, fields and the
priority tree of the agent store (``jaxlc.replay.bytes_per_transition``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.env_throughput import machine_info, summary
from jaxlc import replay as R
from jaxlc.demos import format as demo_format


def synthetic_demos(episodes: int, length: int, h: int, w: int, k: int, seed: int = 0) -> demo_format.DemoSet:
    rng = np.random.default_rng(seed)
    ends = np.arange(length) == length - 1
    episode = lambda: demo_format.Episode(
        frames=rng.integers(0, 256, (length + 1, h, w), dtype=np.uint8),
        actions=rng.integers(0, 5, length),
        rewards=rng.normal(size=length),
        terminated=ends,
        truncated=np.zeros(length, bool),
        success=True,
        collision=False,
    )
    metadata = {
        "format_version": 1,
        "source": "expert",
        "frame_stack": k,
        "env_config": {"obs_height": h, "obs_width": w},
    }
    return demo_format.DemoSet.from_episodes([episode() for _ in range(episodes)], metadata)


def make_adder(num_envs: int, steps: int, obs_shape):
    obs = jnp.asarray(np.random.default_rng(1).integers(0, 256, (num_envs,) + obs_shape, dtype=np.uint8))

    def run(state, key):
        def body(state, k):
            k_done, k_act = jax.random.split(k)
            done = jax.random.uniform(k_done, (num_envs,)) < 1 / 40
            action = jax.random.randint(k_act, (num_envs,), 0, 5)
            reward = jnp.zeros((num_envs,), jnp.float32)
            return R.add(state, action, reward, done, jnp.zeros_like(done), obs, obs), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    return jax.jit(run, donate_argnums=0)


def make_sampler(demos, batch_size: int, steps: int, mode: str, n_step: int):
    def run(state, key):
        def body(acc, k):
            b = R.sample(k, state, demos, batch_size, mode, 0.25, 0.99, n_step, 0.4)
            pixels = jnp.sum(b.obs[:, 0, 0, :].astype(jnp.int32)) + jnp.sum(b.next_obs[:, -1, -1, :].astype(jnp.int32))
            return acc + pixels + jnp.sum(b.reward * b.weight).astype(jnp.int32), None

        return jax.lax.scan(body, jnp.zeros((), jnp.int32), jax.random.split(key, steps))[0]

    return jax.jit(run)


def make_updater(batch_size: int, steps: int):
    def run(state, key):
        def body(state, k):
            k1, k2, k3 = jax.random.split(k, 3)
            n = state.config.num_envs
            env = jax.random.randint(k1, (batch_size,), 0, n)
            stored = state.count - state.valid_from[env]
            index = state.valid_from[env] + jax.random.randint(k2, (batch_size,), 0, stored)
            td = jax.random.normal(k3, (batch_size,))
            return R.update_priorities(state, jnp.zeros((batch_size,), bool), env, index, td, 0.6), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    return jax.jit(run, donate_argnums=0)


def _timed(fn, state, key, repeats: int, donate: bool):
    """Compile (first call), then ``repeats`` timed calls; returns (compile_s, [s], state)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(state, key))
    compile_s = time.perf_counter() - t0
    state = out if donate else state
    times = []
    for i in range(repeats):
        key = jax.random.fold_in(key, i)
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(state, key))
        times.append(time.perf_counter() - t0)
        state = out if donate else state
    return compile_s, times, state


def measure(
    quick: bool = False,
    num_envs: int = 16,
    capacity: int | None = None,
    batch_size: int = 64,
    repeats: int | None = None,
) -> dict:
    """Every replay figure (a full buffer, steady state) as a dict."""
    n, b = num_envs, batch_size
    capacity = capacity or (4_000 if quick else 100_000)
    repeats = repeats or (3 if quick else 7)
    add_steps, sample_steps = (20, 10) if quick else (200, 100)
    h, w, k = 45, 80, 4
    config = R.ReplayConfig(capacity=capacity, num_envs=n, obs_height=h, obs_width=w, frame_stack=k)
    demoset = synthetic_demos(*((4, 20) if quick else (50, 60)), h, w, k)
    demos = R.demo_store_from(demoset, config)
    results = {
        "machine": machine_info(),
        "config": {"capacity": capacity, "num_envs": n, "obs": [h, w, k], "batch_size": b},
    }

    sizes = []
    for cap, prio in ((1_000_000, True), (1_000_000, False), (capacity, True)):
        c = R.ReplayConfig(capacity=cap, num_envs=n, obs_height=h, obs_width=w, frame_stack=k, prioritized=prio)
        sizes.append({"capacity": cap, "num_envs": n, "prioritized": prio, "bytes": R.bytes_per_transition(c)})
    results["bytes_per_transition"] = sizes

    key = jax.random.key(0)
    state = R.init(config, jnp.zeros((n, h, w, k), jnp.uint8), demos)
    adder = make_adder(n, add_steps, (h, w, k))
    t0 = time.perf_counter()
    state = jax.block_until_ready(adder(state, key))
    add_compile_s = time.perf_counter() - t0
    # fill the buffer completely first: adds are timed in the steady state (wrapping around)
    while int(state.count) < config.transitions_per_env:
        state = adder(state, jax.random.fold_in(key, int(state.count)))
    _, times, state = _timed(adder, state, key, repeats, donate=True)
    per_s = [add_steps * n / t for t in times]
    results["add"] = {"steps": add_steps, "compile_s": add_compile_s, "transitions_per_s": summary(per_s)}
    results["filled"] = {"valid": int(R.num_valid(state)), "demos": demos.size}

    rows = []
    for mode in R.MODES:
        for n_step in (1,) if quick else (1, 3):
            sampler = make_sampler(demos, b, sample_steps, mode, n_step)
            compile_s, times, _ = _timed(sampler, state, key, repeats, donate=False)
            rows.append(
                {
                    "mode": mode,
                    "n_step": n_step,
                    "compile_s": compile_s,
                    "batches_per_s": summary([sample_steps / t for t in times]),
                }
            )
    results["sample"] = rows
    updater = make_updater(b, sample_steps)
    compile_s, times, state = _timed(updater, state, key, repeats, donate=True)
    results["update"] = {"compile_s": compile_s, "batches_per_s": summary([sample_steps / t for t in times])}
    return results


def markdown(results: dict) -> str:
    m, c = results["machine"], results["config"]
    n, b, (h, w, k) = c["num_envs"], c["batch_size"], c["obs"]
    lines = [
        (
            f"jaxlc replay buffer on {m['backend']} ({m['device']}, {m['cpu_count']} CPUs, jax {m['jax']}); "
            f"45x80x4 frames, {n} envs, {c['capacity']:,} agent transitions (full), "
            f"{results['filled']['demos']:,} demo transitions"
        ),
        "",
        "| stored transition (45x80x4) | bytes |",
        "| --- | ---: |",
    ]
    for s in results["bytes_per_transition"]:
        tree = "with" if s["prioritized"] else "no"
        lines.append(f"| capacity {s['capacity']:,}, {s['num_envs']} envs, {tree} sum tree | {s['bytes']:,.0f} |")
    lines += ["", f"(a 45x80x4 stack is {h * w * k:,} bytes; an obs + next_obs pair {2 * h * w * k:,})", ""]
    fmt = lambda s: f"{s['median']:,.0f} | {s['min']:,.0f} | {s['max']:,.0f}"
    lines += [
        "| operation | per second (median) | min | max |",
        "| --- | ---: | ---: | ---: |",
        f"| add, {n} envs (transitions/s) | {fmt(results['add']['transitions_per_s'])} |",
    ]
    for r in results["sample"]:
        lines.append(f"| sample {r['mode']}, batch {b}, n_step {r['n_step']} (batches/s) | {fmt(r['batches_per_s'])} |")
    lines.append(f"| update_priorities, batch {b} (batches/s) | {fmt(results['update']['batches_per_s'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small buffer, few steps (what a smoke test runs)")
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--capacity", type=int, default=None, help="agent transitions (default 100k, 4k with --quick)")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--out", default=None, help="also write the results as JSON here")
    args = ap.parse_args(argv)
    results = measure(args.quick, args.num_envs, args.capacity, args.batch_size, args.repeats)
    print(markdown(results))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
