"""Environment throughput: jaxlc decision steps/s against highway-env in the same run.

    python -m benchmarks.env_throughput                # 1, 64, 1024, 4096 envs + peer
    python -m benchmarks.env_throughput --quick        # small and fast (what the tests run)

A decision step is 0.5 s of simulated time: 25 low-level substeps of IDM, MOBIL, lane-
change tracking and collision checks for 16 vehicles, one rendered 45 x 80 BEV frame,
reward, termination and the automatic reset. jaxlc runs ``steps`` decisions of
``num_envs`` environments with random actions inside one jitted ``lax.scan`` (how a
training loop uses it); each setting is compiled first and timed ``repeats`` times.
The renderer is also timed alone. highway-env's ``exit-v0`` (80 x 45 x 4 grayscale,
random actions, one env and two async workers) is timed when the ``bench`` extra is
installed, and the ratio is printed. Results go to ``benchmarks/results/`` as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from datetime import datetime, timezone

import jax
import jax.numpy as jnp

from jaxlc import LaneChangeEnv, __version__
from jaxlc.render import render_bev

RESULTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def machine_info() -> dict:
    device = jax.devices()[0]
    return {
        "backend": jax.default_backend(),
        "device": getattr(device, "device_kind", str(device)),
        "device_count": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "jaxlc": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def summary(samples: list[float]) -> dict:
    """Median, min, max and every sample of a list of timings or rates."""
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples), "samples": samples}


def time_compiled(fn, *args, repeats: int) -> tuple[float, list[float]]:
    """Compile (first call), then wall-clock ``repeats`` calls; returns (compile_s, [s])."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return compile_s, times


def make_rollout(env: LaneChangeEnv, num_envs: int, steps: int):
    """Jitted: reset num_envs envs, then ``steps`` random decisions with auto-reset. The
    params are an argument, as in the training program: captured, XLA would fold whatever
    depends on them alone (lane markings, sizes) into constants, and time a different program."""
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def rollout(key, state, params):
        def body(state, k):
            k_act, k_step = jax.random.split(k)
            action = jax.random.randint(k_act, (num_envs,), 0, env.num_actions)
            _, state, _reward, terminated, truncated, _ = step(
                jax.random.split(k_step, num_envs), state, action, params
            )
            return state, jnp.sum(terminated | truncated)

        state, episodes = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, jnp.sum(episodes)

    reset = jax.vmap(env.reset, in_axes=(0, None))
    init = jax.jit(lambda key, params: reset(jax.random.split(key, num_envs), params)[1])
    return init, jax.jit(rollout, donate_argnums=1)


def bench_env(env: LaneChangeEnv, num_envs: int, steps: int, repeats: int) -> dict:
    init, rollout = make_rollout(env, num_envs, steps)
    params = env.default_params
    state = init(jax.random.key(0), params)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(rollout(jax.random.key(1), state, params))
    compile_s = time.perf_counter() - t0
    rates, episodes = [], 0
    for r in range(repeats):
        t0 = time.perf_counter()
        state, done = jax.block_until_ready(rollout(jax.random.key(2 + r), state, params))
        rates.append(num_envs * steps / (time.perf_counter() - t0))
        episodes += int(done)
    return {
        "num_envs": num_envs,
        "steps": steps,
        "compile_s": compile_s,
        "episodes_ended": episodes,
        "steps_per_s": summary(rates),
    }


def bench_render(env: LaneChangeEnv, num_envs: int, repeats: int) -> dict:
    params = env.default_params
    keys = jax.random.split(jax.random.key(0), num_envs)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    render = jax.jit(jax.vmap(lambda v, p: render_bev(v, p, env.config), in_axes=(0, None)))
    compile_s, times = time_compiled(render, state.vehicles, params, repeats=repeats)
    return {"num_envs": num_envs, "compile_s": compile_s, "frames_per_s": summary([num_envs / t for t in times])}


def bench_peer(steps: int, repeats: int) -> list[dict]:
    from benchmarks.highway_peer import highway_env_available, measure_highway_env

    if not highway_env_available():
        return []
    return [measure_highway_env(steps=steps, repeats=repeats, num_workers=w) for w in (1, 2)]


def markdown(results: dict) -> str:
    peer = {p["num_workers"]: p["steps_per_s_median"] for p in results["peer"]}
    base = peer.get(1)
    lines = [
        (
            f"jaxlc env throughput on {results['machine']['device']} ({results['machine']['backend']}, "
            f"{results['machine']['cpu_count']} CPUs, jax {results['machine']['jax']})"
        ),
        "",
        "| setting | decision steps/s (median) | min | max | vs highway-env (1 env) |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for r in results["env"]:
        s = r["steps_per_s"]
        ratio = f"{s['median'] / base:,.0f}x" if base else "n/a"
        lines.append(
            f"| jaxlc, {r['num_envs']} envs | {s['median']:,.0f} | {s['min']:,.0f} | {s['max']:,.0f} | {ratio} |"
        )
    for w, rate in sorted(peer.items()):
        p = next(p for p in results["peer"] if p["num_workers"] == w)
        label = "1 env" if w == 1 else f"{w} async workers"
        ratio = f"{rate / base:.2f}x" if base else "n/a"
        lines.append(
            f"| highway-env exit-v0, {label} | {rate:,.1f} | {p['steps_per_s_min']:,.1f} | {p['steps_per_s_max']:,.1f} | {ratio} |"
        )
    r = results["render"]
    lines += ["", f"BEV renderer alone, {r['num_envs']} envs: {r['frames_per_s']['median']:,.0f} frames/s (median)"]
    if not results["peer"]:
        lines.append("no highway-env figures: --no-peer, or highway-env not installed (pip install -e '.[bench]')")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.env_throughput", description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="1,64,1024,4096", help="comma-separated environment counts")
    parser.add_argument("--steps", type=int, default=50, help="decisions per timed call")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peer-steps", type=int, default=200)
    parser.add_argument("--no-peer", action="store_true", help="skip highway-env")
    parser.add_argument("--quick", action="store_true", help="tiny settings, for smoke tests")
    parser.add_argument(
        "--out", default=None, help="JSON path (default benchmarks/results/env_throughput_<backend>.json)"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.envs, args.steps, args.repeats, args.peer_steps = "1,8", 3, 2, 10
    counts = [int(n) for n in args.envs.split(",") if n]
    if not counts or min(counts) < 1:
        parser.error(f"--envs must list positive integers, got {args.envs!r}")

    env = LaneChangeEnv()
    results = {"machine": machine_info(), "env": [], "render": None, "peer": []}
    for n in counts:
        results["env"].append(bench_env(env, n, args.steps, args.repeats))
        print(f"  jaxlc {n:6d} envs: {results['env'][-1]['steps_per_s']['median']:12,.0f} steps/s", flush=True)
    results["render"] = bench_render(env, max(counts), args.repeats)
    if not args.no_peer:
        results["peer"] = bench_peer(args.peer_steps, max(2, min(args.repeats, 3)))

    out = args.out or os.path.join(RESULTS_DIR, f"env_throughput_{results['machine']['backend']}.json")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=2)
    os.replace(tmp, out)
    print()
    print(markdown(results))
    print(f"\nwritten {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
