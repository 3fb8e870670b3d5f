"""The least time a config's D3QN updates can take on this machine, and where a run's time went.

    python -m benchmarks.floor                       # the default config
    python -m benchmarks.floor --config quick --run runs/quick   # and that run's stages
    python -m benchmarks.floor --quick               # tiny sizes (what the tests run)
    python -m benchmarks.floor --cheaper             # smaller networks / batches, one process
    python -m benchmarks.floor --update-parts        # the update's network passes against the matmul

The floor: the FLOPs XLA counts for one jitted update (``cost_analysis`` of the compiled
program, at the config's batch size and network), times the run's member-updates, divided
by the FLOP/s this machine reaches on a large f32 matmul (the best case: the update's
convolutions and small matmuls run slower). The training program's measured
member-updates/s (``--measure``: a few compiled chunks of the config's sweep) as a fraction
of that floor's speed says how much of the time is the update's arithmetic and how much
everything around it (acting, the environments, the buffer, small-op overheads). ``--run DIR`` adds the stages of a finished
run (its eval.json's ``timings_s``) beside the floor of its config.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from benchmarks.env_throughput import RESULTS_DIR, machine_info
from benchmarks.step_parts import timed_rounds
from benchmarks.update_in_scan import random_batch
from jaxlc.agent import d3qn
from jaxlc.config import apply_overrides, load_config
from jaxlc.files import write_text


def _flops(compiled) -> float:
    analysis = compiled.cost_analysis()
    if isinstance(analysis, list):  # older jax: one dict per computation
        analysis = analysis[0] if analysis else {}
    return float((analysis or {}).get("flops", 0.0))


def _median_seconds(fn, args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))  # compiled and warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def update_flops(cfg) -> dict:
    """FLOPs of one update of one member at the config's batch, and of one acting step
    (the greedy forward pass over the member's environments)."""
    agent, hyper = cfg.agent_config(), cfg.hyper_params()
    obs_shape = cfg.make_env().observation_shape
    state = d3qn.init(jax.random.key(0), agent, obs_shape)
    batch = random_batch(jax.random.key(1), cfg.train.batch_size, obs_shape)
    update = jax.jit(lambda s, b: d3qn.update(s, b, hyper, agent)[0]).lower(state, batch).compile()
    obs = jnp.zeros((cfg.train.num_envs, *obs_shape), jnp.uint8)
    act = jax.jit(lambda p, o: d3qn.greedy(p, o, agent)).lower(state.params, obs).compile()
    return {"update": _flops(update), "act": _flops(act)}


def matmul_flops_per_s(repeats: int, n: int) -> float:
    """FLOP/s of a compiled square f32 matmul of size ``n``."""
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float32)
    return 2 * n**3 / _median_seconds(jax.jit(jnp.dot), (a, a), repeats)


def measured_updates_per_s(cfg, chunks: int) -> float:
    """Member-updates/s of the config's training program over ``chunks`` compiled chunks
    (its environments stepping and its buffer filling included), after one to compile."""
    from benchmarks.suite import _fake_demos, _time_chunks
    from jaxlc.harness.sweep import build_sweep

    sweep = build_sweep(cfg, _fake_demos(cfg))
    _, times, _ = _time_chunks(sweep, sweep.init(), chunks)
    t = cfg.train
    return sweep.size * t.chunk_steps * t.updates_per_step / statistics.median(times)


def floor(cfg, repeats: int = 5, matmul_n: int = 1024, measure_chunks: int = 0) -> dict:
    flops = update_flops(cfg)
    peak = matmul_flops_per_s(repeats, matmul_n)
    members = len(cfg.rl_methods) * len(cfg.seeds)
    updates = cfg.num_updates * members
    result = {
        "members": members,
        "member_updates": updates,
        "batch_size": cfg.train.batch_size,
        "flops_per_update": flops["update"],
        "flops_per_act_step": flops["act"],
        "matmul_flops_per_s": peak,
        "matmul_n": matmul_n,
        "floor_s": updates * flops["update"] / peak,
    }
    if measure_chunks:
        rate = measured_updates_per_s(cfg, measure_chunks)
        result["measured_member_updates_per_s"] = rate
        result["measured_sweep_s"] = updates / rate
        result["fraction_of_floor"] = result["floor_s"] / result["measured_sweep_s"]
    return result


def update_parts(cfg, members: int, steps: int, repeats: int, matmul_n: int = 1024) -> dict:
    """The update and the network passes it is made of, each as the training program runs
    it: ``members`` vmapped, ``steps`` of them scanned (parameters changed at every step, so
    nothing is hoisted out of the loop), on one batch of the config's size. For each, XLA's
    FLOPs and the measured time per member, hence its FLOP/s against a matmul's, timed in
    rounds of one call of every part (median of ``repeats``). XLA counts the FLOPs of one
    member's single step."""
    agent, hyper = cfg.agent_config(), cfg.hyper_params()
    obs_shape = cfg.make_env().observation_shape
    net = agent.network()
    keys = jax.random.split(jax.random.key(0), members)
    states = jax.vmap(lambda k: d3qn.init(k, agent, obs_shape))(keys)
    batches = jax.vmap(lambda k: random_batch(k, cfg.train.batch_size, obs_shape))(keys)

    def nudged(params, step):  # new parameters at every step: a pass cannot be hoisted
        return jax.tree.map(lambda w: w + 1e-9 * step.astype(w.dtype), params)

    def update(s, b):
        s, _, metrics = d3qn.update(s, b, hyper, agent)
        return s, metrics["loss"]

    def squared_error(params, b):  # a TD-like loss: the taken action's Q against the reward
        q = jnp.take_along_axis(net.apply(params, b.obs), b.action[:, None], axis=-1)[:, 0]
        return jnp.mean((q - b.reward) ** 2)

    def forward_backward(s, b):  # the online network on s, with its gradient
        value, grads = jax.value_and_grad(squared_error)(nudged(s.params, s.step), b)
        return s.replace(params=jax.tree.map(lambda w, g: w - 1e-9 * g, s.params, grads), step=s.step + 1), value

    def forward(s, b):  # one network on s' (the double-Q target takes two)
        return s.replace(step=s.step + 1), jnp.sum(net.apply(nudged(s.params, s.step), b.next_obs))

    parts = {"update": update, "forward and backward (s)": forward_backward, "forward (s')": forward}

    def program(part):
        def member(state, batch):
            return jax.lax.scan(lambda s, _: part(s, batch), state, None, length=steps)

        return jax.jit(jax.vmap(member)).lower(states, batches).compile()

    compiled = {name: program(fn) for name, fn in parts.items()}
    _, times = timed_rounds({name: functools.partial(fn, states, batches) for name, fn in compiled.items()}, repeats)
    peak = matmul_flops_per_s(repeats, matmul_n)
    rows = []
    one = jax.tree.map(lambda x: x[0], (states, batches))  # FLOPs of one member's step, outside a loop
    for name, part in parts.items():
        seconds = statistics.median(times[name]) / (members * steps)
        flops = _flops(jax.jit(part).lower(*one).compile())
        rows.append({"part": name, "flops": flops, "seconds": seconds, "flops_per_s": flops / seconds})
    return {
        "members": members,
        "batch_size": cfg.train.batch_size,
        "matmul_flops_per_s": peak,
        "matmul_n": matmul_n,
        "parts": rows,
    }


def update_parts_markdown(r: dict) -> str:
    peak = r["matmul_flops_per_s"]
    head = f"| part ({r['members']} members vmapped, batch {r['batch_size']}) | MFLOP per member | ms per member"
    lines = [
        head + " | GFLOP/s | of the matmul's |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for p in r["parts"]:
        lines.append(
            f"| {p['part']} | {p['flops'] / 1e6:,.1f} | {1e3 * p['seconds']:.2f} | {p['flops_per_s'] / 1e9:,.1f} "
            f"| {100 * p['flops_per_s'] / peak:.0f} % |"
        )
    lines.append(f"| a {r['matmul_n']}^2 f32 matmul | | | {peak / 1e9:,.1f} | 100 % |")
    return "\n".join(lines)


# Cheaper updates than the config's: (name, overrides). Measured in one process, so their
# member-updates/s compare as ratios; what each does to the results is docs/results.md's.
CHEAPER = (
    ("the config's", ()),
    ("conv 16-32-32, dense 128", ("agent.conv_features=[16, 32, 32]", "agent.hidden=[128]")),
    ("conv 8-16-32, dense 128", ("agent.conv_features=[8, 16, 32]", "agent.hidden=[128]")),
    ("batch 16", ("train.batch_size=16",)),
    (
        "conv 8-16-32, dense 128, batch 16",
        ("agent.conv_features=[8, 16, 32]", "agent.hidden=[128]", "train.batch_size=16"),
    ),
)


def cheaper(cfg, chunks: int, variants=CHEAPER) -> list[dict]:
    """FLOPs per update and member-updates/s over ``chunks`` chunks (0: not measured) of
    each variant of ``cfg``."""
    rows = []
    for name, overrides in variants:
        c = apply_overrides(cfg, list(overrides))
        flops = update_flops(c)["update"]
        rate = measured_updates_per_s(c, chunks) if chunks else float("nan")
        rows.append(
            {"variant": name, "overrides": list(overrides), "flops_per_update": flops, "member_updates_per_s": rate}
        )
        print(
            f"  {name}: {flops / 1e6:,.1f} MFLOP per update, {rate:,.1f} member-updates/s", file=sys.stderr, flush=True
        )
    return rows


def cheaper_markdown(rows: list[dict], members: int, batch: int) -> str:
    base = rows[0]["member_updates_per_s"]
    lines = [
        f"| update ({members} members, batch {batch} unless named) | MFLOP per update | member-updates/s | vs the config's |",
        "| --- | ---: | ---: | ---: |",
    ]
    for r in rows:
        rate = r["member_updates_per_s"]
        lines.append(f"| {r['variant']} | {r['flops_per_update'] / 1e6:,.1f} | {rate:,.1f} | {rate / base:.2f}x |")
    return "\n".join(lines)


def run_stages(run_dir: str) -> dict:
    """The stages of a finished run, in seconds (its eval.json's timings_s)."""
    path = os.path.join(run_dir, "eval.json")
    try:
        with open(path) as f:
            timings = json.load(f).get("timings_s")
    except (OSError, json.JSONDecodeError) as err:
        raise SystemExit(f"error: --run {run_dir}: cannot read {path} ({err})") from None
    if not timings:
        raise SystemExit(f"error: --run {run_dir}: {path} has no timings_s")
    return timings


def markdown(name: str, r: dict, stages: dict | None = None) -> str:
    mf = lambda x: f"{x / 1e6:,.1f} MFLOP"
    lines = [
        f"## The floor of `{name}`'s D3QN updates",
        "",
        f"- one update (batch {r['batch_size']}): {mf(r['flops_per_update'])}; one acting step: {mf(r['flops_per_act_step'])}",
        f"- {r['member_updates']:,} member-updates ({r['members']} members)",
        f"- this machine: {r['matmul_flops_per_s'] / 1e9:,.1f} GFLOP/s on a {r['matmul_n']}^2 f32 matmul",
        f"- floor: {r['floor_s']:,.1f} s of updates at that speed",
    ]
    if "measured_sweep_s" in r:
        lines.append(
            f"- the training program: {r['measured_member_updates_per_s']:,.1f} member-updates/s, so "
            f"{r['measured_sweep_s']:,.0f} s for the sweep, {100 * r['fraction_of_floor']:.0f} % of the floor's speed"
        )
    if stages:
        total = sum(stages.values())
        lines += ["", "| stage | s | share |", "| --- | ---: | ---: |"]
        lines += [f"| {k} | {v:,.1f} | {100 * v / total:.0f} % |" for k, v in stages.items()]
        lines.append(f"| total | {total:,.1f} | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.floor", description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="a built-in config or a TOML file (default: default)")
    p.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value (repeatable)"
    )
    p.add_argument("--run", default=None, metavar="DIR", help="a finished run: its stages beside the floor")
    p.add_argument(
        "--measure", type=int, default=3, metavar="N", help="time N chunks of the training program (0: skip; default 3)"
    )
    p.add_argument("--quick", action="store_true", help="the smoke config, tiny matmul (figures meaningless)")
    p.add_argument(
        "--cheaper", action="store_true", help="also time smaller networks and batches of the config (CHEAPER)"
    )
    p.add_argument(
        "--update-parts",
        action="store_true",
        help="also time the update and its network passes (forward and backward, forward) against the matmul",
    )
    p.add_argument("--out", default=None, help="folder for floor_<backend>.json (default benchmarks/results)")
    args = p.parse_args(argv)
    name = "smoke" if args.quick else (args.config or "default")
    cfg = load_config(name, args.set)
    result = floor(
        cfg,
        repeats=2 if args.quick else 5,
        matmul_n=128 if args.quick else 1024,
        measure_chunks=1 if args.quick and args.measure else args.measure,
    )
    stages = run_stages(args.run) if args.run else None
    result |= {"config": name, "overrides": args.set, "machine": machine_info(), "stages_s": stages}
    print(markdown(name, result, stages))
    if args.cheaper:
        variants = CHEAPER[:2] if args.quick else CHEAPER
        result["cheaper"] = cheaper(cfg, max(args.measure, 1), variants)
        print("\n" + cheaper_markdown(result["cheaper"], result["members"], cfg.train.batch_size))
    if args.update_parts:
        members, repeats = (2, 3) if args.quick else (result["members"], 7)
        result["update_parts"] = update_parts(cfg, members, cfg.train.chunk_steps, repeats, result["matmul_n"])
        print("\n" + update_parts_markdown(result["update_parts"]))
    tag = result["machine"]["backend"] + ("_quick" if args.quick else "")
    write_text(os.path.join(args.out or RESULTS_DIR, f"floor_{tag}.json"), json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
