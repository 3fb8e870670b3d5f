"""The GPU benchmark: one script, under five minutes, for the first GPU machine jaxlc runs on.

    python -m benchmarks.gpu                  # on the GPU machine (a --budget-s of 270 by default)
    python -m benchmarks.gpu --quick          # tiny sizes on any backend (what the test runs)

(--quick: 4 environments, the smoke network with one environment per member, 1 and 2
members; seconds of timing after a minute of compiling on a CPU, figures meaningless.)

Three measurements, each compiled once, then timed over ``--repeats`` calls (median, min,
max; the compile, the first call, is reported apart):

env       decision steps/s of 4,096, 16,384 and 65,536 environments (random actions in
          one jitted ``lax.scan``, as ``benchmarks/env_throughput.py`` times them)
members   member-updates/s of the default config's training program with 1 .. 32
          d3qn_demo members vmapped in one program: whether members run side by side on
          a GPU (on a CPU they cost what they add up to)
paper     the paper's Algorithm 1 (one environment, one update of batch 64 per env step)
          as ``configs/paper.toml`` with ``train.num_envs=1``: steps/s of one member, and
          the hours its full run (every RL member, one after another) would take at that rate

Why: the CPU figures (benchmarks/README.md) say training time is the network's, and that
one member leaves a GPU mostly idle; this script measures both claims where they matter.
The replay buffers are timed from empty (their shapes, not their contents, set the cost).
A size that would not fit the device (``jaxlc.harness.memory.check_fits``), or that XLA
refuses with RESOURCE_EXHAUSTED, is recorded as "out of memory"; sizes the ``--budget-s``
cannot afford (predicted from the size before) are recorded as skipped. Results:
``benchmarks/results/gpu_<backend>.json`` (``_quick`` added with --quick) and a markdown
table on stdout; progress on stderr.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import jax

from benchmarks.env_throughput import RESULTS_DIR, bench_env, machine_info, make_rollout, summary
from benchmarks.suite import _fake_demos, _time_chunks
from jaxlc import LaneChangeEnv
from jaxlc.config import load_config
from jaxlc.files import write_text
from jaxlc.harness.memory import GiB, check_fits, device_memory_bytes, tree_bytes
from jaxlc.harness.sweep import build_sweep

ENV_COUNTS = (4096, 16384, 65536)
MEMBER_COUNTS = (1, 2, 4, 8, 16, 32)
PAPER = ("train.num_envs=1", "train.updates_per_step=1")  # Algorithm 1: one env, one update per step
ENV_HEADROOM = 2.0  # x the environments' state: the scan's temporaries


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _out_of_memory(err: Exception) -> bool:
    return isinstance(err, MemoryError) or "RESOURCE_EXHAUSTED" in str(err) or "out of memory" in str(err).lower()


class Budget:
    """Wall-clock allowance; a size runs only if the size before it predicts it fits."""

    def __init__(self, seconds: float):
        self.deadline = time.perf_counter() + seconds

    def left(self) -> float:
        return self.deadline - time.perf_counter()


def _predict(prev: dict | None, size: int) -> float:
    """Seconds the next size should take: the last size's compiling and setting up again,
    its timed calls scaled linearly with the size (an upper bound where the device has room)."""
    if prev is None or prev["status"] != "ok":
        return 0.0
    return prev["wall_s"] - prev["timed_s"] + prev["timed_s"] * size / prev["size"]


def _measure(section: str, size: int, budget: Budget, prev: dict | None, fn) -> dict:
    """Run ``fn()`` (a row's figures) unless the budget cannot afford it; record out of memory."""
    need = _predict(prev, size)
    if budget.left() <= need:
        _log(f"  {section} {size}: skipped ({budget.left():.0f} s left, needs ~{need:.0f} s)")
        return {"size": size, "status": "skipped", "reason": f"time budget: {budget.left():.0f} s left"}
    t0 = time.perf_counter()
    try:
        row = {"size": size, "status": "ok"} | fn()
    except Exception as err:  # out of memory is recorded, anything else raised
        if not _out_of_memory(err):
            raise
        _log(f"  {section} {size}: out of memory")
        row = {"size": size, "status": "out of memory", "reason": str(err).splitlines()[0][:300]}
    gc.collect()  # the size's buffers go before the next is allocated
    row["wall_s"] = time.perf_counter() - t0
    return row


# --- measurements -------------------------------------------------------------------------------
def env_row(env: LaneChangeEnv, num_envs: int, steps: int, repeats: int) -> dict:
    init, _ = make_rollout(env, num_envs, steps)
    state_bytes = tree_bytes(jax.eval_shape(init, jax.random.key(0), env.default_params))
    have, source = device_memory_bytes()
    if have and ENV_HEADROOM * state_bytes > have:
        raise MemoryError(
            f"{num_envs} environments need ~{ENV_HEADROOM * state_bytes / GiB:.2f} GiB, the device has "
            f"{have / GiB:.2f} GiB ({source})"
        )
    r = bench_env(env, num_envs, steps, repeats)
    rates = r["steps_per_s"]["samples"]
    return {
        "compile_s": r["compile_s"],
        "timed_s": sum(num_envs * steps / x for x in rates),
        "steps": steps,
        "state_bytes": state_bytes,
        "rate": r["steps_per_s"],
        "unit": "decision steps/s",
    }


def train_row(cfg, repeats: int) -> dict:
    """The training program of ``cfg``'s sweep: compile (first chunk) apart from the timed
    chunks; member-updates/s as ``benchmarks.floor.measured_updates_per_s`` counts them."""
    fits = check_fits(cfg)
    t0 = time.perf_counter()
    sweep = build_sweep(cfg, _fake_demos(cfg))
    state = jax.block_until_ready(sweep.init())
    init_s = time.perf_counter() - t0
    compile_s, times, state = _time_chunks(sweep, state, repeats)
    del state
    t = cfg.train
    updates = sweep.size * t.chunk_steps * t.updates_per_step
    env_steps = sweep.size * t.chunk_steps * t.num_envs
    return {
        "members": sweep.size,
        "num_envs": t.num_envs,
        "batch_size": t.batch_size,
        "chunk_steps": t.chunk_steps,
        "init_s": init_s,
        "compile_s": compile_s,
        "timed_s": sum(times),
        "chunk_s": summary(times),
        "state_bytes": fits["state"],
        "rate": summary([updates / x for x in times]),
        "env_steps_per_s": summary([env_steps / x for x in times]),
        "unit": "member-updates/s",
    }


def bench_envs(counts, steps: int, repeats: int, budget: Budget) -> list[dict]:
    env, rows, prev = LaneChangeEnv(), [], None
    for n in counts:
        row = _measure("env", n, budget, prev, lambda n=n: env_row(env, n, steps, repeats))
        rows.append(row)
        prev = row if row["status"] == "ok" else prev
        if row["status"] == "ok":
            _log(f"  env {n:6d} envs: {row['rate']['median']:14,.0f} steps/s (compile {row['compile_s']:.1f} s)")
    return rows


def bench_members(base: str, counts, repeats: int, budget: Budget, overrides=()) -> list[dict]:
    rows, prev = [], None
    for n in counts:
        cfg = load_config(base, ['run.methods=["d3qn_demo"]', f"run.seeds={n}", *overrides])
        row = _measure("members", n, budget, prev, lambda cfg=cfg: train_row(cfg, repeats))
        rows.append(row)
        prev = row if row["status"] == "ok" else prev
        if row["status"] == "ok":
            _log(
                f"  members {n:2d}: {row['rate']['median']:12,.1f} member-updates/s "
                f"(compile {row['compile_s']:.1f} s, {row['chunk_s']['median']:.3f} s per chunk)"
            )
    return rows


def bench_paper(base: str, repeats: int, budget: Budget) -> dict:
    """One member of Algorithm 1's protocol, and the paper run's hours at its rate."""
    cfg = load_config(base, ['run.methods=["d3qn_demo"]', "run.seeds=1", *PAPER])
    run = load_config("paper", list(PAPER))  # the full run being extrapolated
    row = _measure("paper", 1, budget, None, lambda: train_row(cfg, repeats))
    members = len(run.rl_methods) * len(run.seeds)
    row |= {
        "config": base,
        "overrides": list(PAPER),
        "run_members": members,
        "run_updates_per_member": run.num_updates,
        "run_member_updates": members * run.num_updates,
    }
    if row["status"] == "ok":
        rate = row["env_steps_per_s"]  # = updates/s: one update per env step
        hours = lambda r: members * run.num_updates / r / 3600
        row["run_hours"] = {"median": hours(rate["median"]), "min": hours(rate["max"]), "max": hours(rate["min"])}
        _log(
            f"  paper protocol: {rate['median']:,.1f} steps/s (compile {row['compile_s']:.1f} s); "
            f"the full run: {row['run_hours']['median']:,.1f} h"
        )
    return row


# --- report -------------------------------------------------------------------------------------
def markdown(results: dict) -> str:
    m = results["machine"]
    lines = [
        f"# jaxlc on {m['device']} ({m['backend']}, {m['device_count']} device(s), jax {m['jax']}), {m['date']}"
        + (" -- quick: figures meaningless" if results["quick"] else ""),
        "",
        "| measurement | size | median | min | max | unit | compile s | status |",
        "| --- | ---: | ---: | ---: | ---: | --- | ---: | --- |",
    ]
    labelled = [("env: environments", r) for r in results["env"]]
    labelled += [(f"{results['members_config']} config: d3qn_demo members", r) for r in results["members"]]
    labelled += [("paper protocol (1 env, 1 update / step): members", results["paper"])]
    for label, r in labelled:
        if r["status"] == "ok":
            s = r["rate"]
            figures = f"{s['median']:,.1f} | {s['min']:,.1f} | {s['max']:,.1f} | {r['unit']} | {r['compile_s']:.1f}"
        else:
            figures = " | ".join([""] * 5)
        lines.append(f"| {label} | {r['size']} | {figures} | {r['status']} |")
    p = results["paper"]
    lines.append("")
    if p["status"] == "ok":
        h = p["run_hours"]
        lines.append(
            f"The paper protocol ran {p['env_steps_per_s']['median']:,.1f} env steps/s (one update of batch "
            f"{p['batch_size']} each); the paper's run, {p['run_members']} members x {p['run_updates_per_member']:,} "
            f"updates one after another, would take {h['median']:,.1f} h (min {h['min']:,.1f}, max {h['max']:,.1f})."
        )
    else:
        lines.append(f"The paper protocol was not measured ({p['status']}).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.gpu", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny sizes and the smoke network (figures meaningless)")
    p.add_argument("--budget-s", type=float, default=270.0, help="seconds before remaining sizes are skipped")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per size (at least 3)")
    p.add_argument("--out", default=None, help="folder for gpu_<backend>.json (default benchmarks/results)")
    args = p.parse_args(argv)
    if args.repeats < 3:
        p.error(f"--repeats must be at least 3, got {args.repeats}")
    if args.quick:  # the smoke network, one env per member: its 1-member program is the paper protocol's
        envs, steps, members, base, extra = (4,), 2, (1, 2), "smoke", PAPER
    else:
        envs, steps, members, base, extra = ENV_COUNTS, 50, MEMBER_COUNTS, "default", ()

    budget = Budget(args.budget_s)
    t_all = time.perf_counter()
    results = {"machine": machine_info(), "quick": args.quick, "budget_s": args.budget_s, "repeats": args.repeats}
    results["members_config"] = base
    _log(f"jaxlc GPU benchmark on {results['machine']['device']} ({results['machine']['backend']})")
    # The paper's single figure runs before the six member sizes, so the budget cannot skip it.
    results["env"] = bench_envs(envs, steps, args.repeats, budget)
    results["paper"] = bench_paper("smoke" if args.quick else "paper", args.repeats, budget)
    results["members"] = bench_members(base, members, args.repeats, budget, extra)
    one = results["members"][0]
    for r in results["members"]:  # member-updates/s against one member's: how far side by side pays
        if r["status"] == "ok" and one["status"] == "ok":
            r["vs_1_member"] = r["rate"]["median"] / one["rate"]["median"]
    results["total_s"] = time.perf_counter() - t_all

    tag = results["machine"]["backend"] + ("_quick" if args.quick else "")
    path = os.path.join(args.out or RESULTS_DIR, f"gpu_{tag}.json")
    write_text(path, json.dumps(results, indent=2) + "\n")
    print(markdown(results))
    _log(f"written {path} ({results['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
