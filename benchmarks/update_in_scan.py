"""The CPU convolution trap: a jitted D3QN update alone vs the same update inside lax.scan.

    python -m benchmarks.update_in_scan [--batch 64] [--updates 20] [--repeats 5] [--quick]

For each convolution implementation (``xla`` = lax.conv, ``im2col`` = nine strided
slices and one matmul) it times (a) the jitted update called from Python ``updates``
times and (b) one jitted ``lax.scan`` over ``updates`` updates, on the paper's network
with batch 64, and prints updates/s (medians of ``repeats``) and the scan/alone ratio.
Target on CPU: the scanned update of the implementation "auto" picks at least 0.8x as
fast as the standalone one.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from jaxlc.agent import d3qn
from jaxlc.agent.networks import resolve_conv_impl
from jaxlc.config import load_config

RESULTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def random_batch(key, batch: int, obs_shape=(45, 80, 4)) -> d3qn.Batch:
    k1, k2, k3, k4 = jax.random.split(key, 4)
    obs = jax.random.randint(k1, (batch,) + obs_shape, 0, 256).astype(jnp.uint8)
    return d3qn.Batch(
        obs=obs,
        action=jax.random.randint(k2, (batch,), 0, 5),
        reward=jax.random.normal(k3, (batch,)),
        discount=jnp.full((batch,), 0.9),
        next_obs=jax.random.randint(k4, (batch,) + obs_shape, 0, 256).astype(jnp.uint8),
        is_demo=jnp.arange(batch) < batch // 4,
        weight=jnp.ones((batch,)),
    )


def measure(impl: str, batch: int, updates: int, repeats: int) -> dict:
    paper = load_config("paper")
    config, hyper = paper.agent_config(conv_impl=impl), paper.hyper_params()
    state = d3qn.init(jax.random.key(0), config, (45, 80, 4))
    batches = jax.vmap(lambda k: random_batch(k, batch))(jax.random.split(jax.random.key(1), updates))
    one = jax.jit(lambda s, b: d3qn.update(s, b, hyper, config)[0])

    def scanned(s, bs):
        return jax.lax.scan(lambda s, b: (d3qn.update(s, b, hyper, config)[0], None), s, bs)[0]

    many = jax.jit(scanned)
    first = jax.tree.map(lambda x: x[0], batches)
    jax.block_until_ready(one(state, first))
    jax.block_until_ready(many(state, batches))

    def time_alone():
        s = state
        t0 = time.perf_counter()
        for i in range(updates):
            s = one(s, jax.tree.map(lambda x, i=i: x[i], batches))
        jax.block_until_ready(s)
        return updates / (time.perf_counter() - t0)

    def time_scan():
        t0 = time.perf_counter()
        jax.block_until_ready(many(state, batches))
        return updates / (time.perf_counter() - t0)

    alone = [time_alone() for _ in range(repeats)]
    scan = [time_scan() for _ in range(repeats)]
    return {
        "impl": impl,
        "batch": batch,
        "updates": updates,
        "alone_updates_per_s": statistics.median(alone),
        "scan_updates_per_s": statistics.median(scan),
        "alone_samples": alone,
        "scan_samples": scan,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.update_in_scan", description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--impls", default="xla,im2col")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.quick:
        args.batch, args.updates, args.repeats = 4, 2, 1
    results = {
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "auto_picks": resolve_conv_impl("auto"),
        "runs": [],
    }
    print(f"D3QN update, batch {args.batch}, paper network, {results['device']} ({results['backend']})\n")
    print("| conv | alone (updates/s) | in lax.scan (updates/s) | scan / alone |")
    print("| --- | ---: | ---: | ---: |")
    for impl in args.impls.split(","):
        r = measure(impl, args.batch, args.updates, args.repeats)
        results["runs"].append(r)
        mark = " (auto)" if impl == results["auto_picks"] else ""
        print(
            f"| {impl}{mark} | {r['alone_updates_per_s']:.1f} | {r['scan_updates_per_s']:.1f} | "
            f"{r['scan_updates_per_s'] / r['alone_updates_per_s']:.2f}x |",
            flush=True,
        )
    out = args.out or os.path.join(RESULTS_DIR, f"update_in_scan_{results['backend']}.json")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out + ".tmp", "w") as f:
        json.dump(results, f, indent=2)
    os.replace(out + ".tmp", out)
    print(f"\nwritten {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
