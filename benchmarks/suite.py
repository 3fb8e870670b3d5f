"""The benchmark suite: everything that makes jaxlc worth using, on whatever backend runs it.

    python -m benchmarks                 # the full suite
    python -m benchmarks --quick         # tiny settings: what the tests run (figures meaningless)
    python -m benchmarks --only env,train,scaling

Sections (each compiled first, then timed over several repetitions: median, min, max):

env       decision steps/s for 1 .. 16384 envs (25 substeps and a rendered frame each),
          and the BEV renderer alone
peer      highway-env exit-v0 (80x45x4 grayscale, 1 env and 2 async workers) in the same
          run, when the ``bench`` extra is installed; jaxlc / highway-env as a ratio
replay    add and sample throughput, bytes per stored transition
update    the jitted D3QN update alone and inside lax.scan (the CPU convolution trap)
train     end-to-end env steps/s and updates/s of the training program (default config)
scaling   wall time of one training chunk for 1, 2, 4, 8 seeds in one vmapped program
ttr       time to result: wall time (compiling included) until d3qn_demo first reaches
          80 % success on held-out scenarios
memory    the training program's device memory for the default and paper configs
          (compiled memory analysis: arguments, outputs, temporaries)

Results: ``benchmarks/results/suite_<backend>.json`` (backend, device, jax version, CPU
count), a markdown table on stdout and in ``suite_<backend>.md``, and
``sweep_scaling_<backend>.png``. There are no timing assertions in the tests.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import env_throughput, replay_bench, update_in_scan
from benchmarks.env_throughput import RESULTS_DIR, machine_info, summary
from jaxlc import LaneChangeEnv
from jaxlc.agent.networks import resolve_conv_impl
from jaxlc.config import Config, load_config
from jaxlc.evaluation import heldout as ev
from jaxlc.files import write_text
from jaxlc.harness.memory import tree_bytes
from jaxlc.harness.sweep import build_sweep, init_members, run_members

SECTIONS = ("env", "peer", "replay", "update", "train", "scaling", "ttr", "memory")
CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


def _config(name: str, quick: bool, overrides: tuple[str, ...] = ()) -> Config:
    """``name`` (a built-in config or a TOML file) with ``overrides``; with ``quick`` the smoke config."""
    if quick:  # the smoke network and sizes: runs in seconds, measures nothing useful
        return load_config(os.path.join(CONFIGS, "smoke.toml"), list(overrides))
    return load_config(name, list(overrides))


def _demo_set(cfg: Config):
    from jaxlc.demos.generate import generate_demos

    return generate_demos(cfg.make_env(), cfg.env_params(), jax.random.PRNGKey(cfg.demos.seed), cfg.demos.episodes)


# --- sections --------------------------------------------------------------------------------
def bench_env(quick: bool) -> dict:
    env = LaneChangeEnv()
    counts, steps, repeats = ((1, 8), 3, 2) if quick else ((1, 64, 1024, 4096, 16384), 50, 5)
    rows = []
    for n in counts:
        rows.append(env_throughput.bench_env(env, n, steps, repeats))
        print(f"  env {n:6d} envs: {rows[-1]['steps_per_s']['median']:12,.0f} steps/s", flush=True)
    return {"env": rows, "render": env_throughput.bench_render(env, max(counts), repeats)}


def bench_peer(quick: bool) -> list[dict]:
    return env_throughput.bench_peer(*((10, 2) if quick else (200, 3)))


def bench_update(quick: bool) -> dict:
    impl = resolve_conv_impl("auto")
    batch, updates, repeats = (4, 2, 1) if quick else (64, 20, 5)
    return update_in_scan.measure(impl, batch, updates, repeats)


def _time_chunks(sweep, state, repeats: int):
    """Compile + first chunk, then ``repeats`` timed chunks; returns (compile_s, [s], state)."""
    t0 = time.perf_counter()
    state, logs = sweep.chunk(state)
    jax.block_until_ready(logs)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, logs = sweep.chunk(state)
        jax.block_until_ready(logs)
        times.append(time.perf_counter() - t0)
    return compile_s, times, state


def bench_train(quick: bool, demos, base: str = "default") -> dict:
    """The training program of the ``base`` config: one member, and a 2-method sweep."""
    rows = []
    settings = [
        ("1 member (d3qn_demo, 1 seed)", ('run.methods=["d3qn_demo"]', "run.seeds=1")),
        ("sweep (2 methods x 3 seeds)", ('run.methods=["d3qn_demo", "d3qn"]',)),
    ]
    for label, overrides in settings[:1] if quick else settings:
        cfg = _config(base, quick, overrides)
        sweep = build_sweep(cfg, demos)
        compile_s, times, _ = _time_chunks(sweep, sweep.init(), 2 if quick else 5)
        t = cfg.train
        steps = sweep.size * t.num_envs * t.chunk_steps
        rows.append(
            {
                "setting": label,
                "members": sweep.size,
                "num_envs": t.num_envs,
                "chunk_steps": t.chunk_steps,
                "batch_size": t.batch_size,
                "compile_s": compile_s,
                "env_steps_per_s": summary([steps / x for x in times]),
                "updates_per_s": summary([sweep.size * t.chunk_steps * t.updates_per_step / x for x in times]),
            }
        )
        print(
            f"  train {label}: {rows[-1]['env_steps_per_s']['median']:,.0f} env steps/s, "
            f"{rows[-1]['updates_per_s']['median']:,.1f} member-updates/s",
            flush=True,
        )
    return {"runs": rows}


def bench_scaling(quick: bool, demos, seeds=(1, 2, 4, 8), base: str = "default") -> dict:
    rows = []
    for n in seeds[:2] if quick else seeds:
        cfg = _config(base, quick, ('run.methods=["d3qn_demo"]', f"run.seeds={n}"))
        sweep = build_sweep(cfg, demos)
        compile_s, times, _ = _time_chunks(sweep, sweep.init(), 2 if quick else 3)
        rows.append(
            {
                "seeds": n,
                "compile_s": compile_s,
                "chunk_s": summary(times),
                "vector_steps_per_chunk": cfg.train.chunk_steps,
            }
        )
        print(f"  scaling {n} seeds: {rows[-1]['chunk_s']['median']:.2f} s per chunk", flush=True)
    base = rows[0]["chunk_s"]["median"]
    for r in rows:
        r["cost_vs_1_seed"] = r["chunk_s"]["median"] / base
        r["seeds_per_cost"] = r["seeds"] / r["cost_vs_1_seed"]
    return {"runs": rows}


def bench_time_to_result(quick: bool, demos, target: float = 0.8, base: str = "default") -> dict:
    """Train one d3qn_demo seed of the ``base`` config; evaluate the greedy policy on held-out
    scenarios every few chunks; wall time (everything: compiling, training, evaluating)
    until the success rate first reaches ``target``."""
    cfg = _config(base, quick, ('run.methods=["d3qn_demo"]', "run.seeds=1"))
    episodes, every = (4, 1) if quick else (200, 10)
    sweep = build_sweep(cfg, demos)
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    keys = ev.stack_keys(cfg.eval.scenario_seed, [cfg.run.first_seed])
    t0 = time.perf_counter()
    state = sweep.init()
    if cfg.warmup_steps:
        state, _ = sweep.warmup(state)
    history = []
    reached = None
    for c in range(cfg.num_chunks):
        state, _ = sweep.chunk(state)
        if (c + 1) % every and c + 1 != cfg.num_chunks:
            continue
        out = ev.evaluate_networks(env, params, agent, state.agent.params, keys, episodes)
        success = float(np.asarray(out.success).mean())
        env_steps = int(np.asarray(state.env_steps)[0])
        history.append(
            {
                "chunk": c + 1,
                "env_steps": env_steps,
                "wall_s": time.perf_counter() - t0,
                "success": success,
                "collision": float(np.asarray(out.collision).mean()),
            }
        )
        print(f"  ttr: {env_steps} env steps, {history[-1]['wall_s']:.0f} s: success {success:.2f}", flush=True)
        if success >= target:
            reached = history[-1]
            break
    return {
        "target_success": target,
        "eval_episodes": episodes,
        "reached": reached,
        "history": history,
        "max_env_steps": cfg.train.env_steps,
    }


def bench_memory(quick: bool, base: str = "default") -> dict:
    """Device memory of the compiled training chunk of ``base`` and the paper's config (no
    buffers are allocated: shapes only)."""
    rows = []
    for name in ("smoke",) if quick else (base, "paper"):
        cfg = _config(name, quick)
        sweep = build_sweep(cfg, _fake_demos(cfg))
        keys = jnp.stack([jax.random.PRNGKey(s) for _, s in sweep.members])
        state = jax.eval_shape(lambda k, sw=sweep: init_members(k, sw.env_params, sw.demos, sw.program), keys)
        compiled = run_members.lower(
            state, sweep.hyper, sweep.env_params, sweep.demos, sweep.program, True, sweep.program.chunk_steps
        ).compile()
        analysis = compiled.memory_analysis()
        row = {
            "config": name,
            "members": sweep.size,
            "state_bytes": tree_bytes(state),
            "replay_bytes": tree_bytes(state.buffer),
            "demo_bytes": tree_bytes(sweep.demos),
        }
        if analysis is not None:
            for field in (
                "argument_size_in_bytes",
                "output_size_in_bytes",
                "temp_size_in_bytes",
                "alias_size_in_bytes",
                "generated_code_size_in_bytes",
            ):
                row[field] = int(getattr(analysis, field, 0) or 0)
            # donated inputs alias outputs: peak ~ arguments + outputs - aliased + temporaries
            row["peak_estimate_bytes"] = (
                row["argument_size_in_bytes"]
                + row["output_size_in_bytes"]
                - row["alias_size_in_bytes"]
                + row["temp_size_in_bytes"]
            )
        rows.append(row)
        print(
            f"  memory {name}: state {row['state_bytes'] / 2**30:.2f} GiB, peak estimate "
            f"{row.get('peak_estimate_bytes', 0) / 2**30:.2f} GiB",
            flush=True,
        )
    return {"runs": rows}


def _fake_demos(cfg: Config):
    """A demo set of the size cfg would generate (memory depends only on shapes)."""
    from benchmarks.replay_bench import synthetic_demos

    h, w, k = cfg.make_env().observation_shape
    return synthetic_demos(cfg.demos.episodes, 64, h, w, k)


# --- report ----------------------------------------------------------------------------------
def markdown(results: dict) -> str:
    m = results["machine"]
    lines = [
        (
            f"# jaxlc benchmark suite: {m['device']} ({m['backend']}), {m['cpu_count']} CPUs, jax {m['jax']}, "
            f"{m['date']}"
        ),
        "",
    ]
    fmt = lambda s, d=0: f"{s['median']:,.{d}f} | {s['min']:,.{d}f} | {s['max']:,.{d}f}"
    peer = {p["num_workers"]: p["steps_per_s_median"] for p in results.get("peer") or []}
    if "env" in results:
        lines += [
            "## Environment",
            "",
            "| setting | decision steps/s (median) | min | max | vs highway-env (1 env) |",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        for r in results["env"]["env"]:
            ratio = f"{r['steps_per_s']['median'] / peer[1]:,.0f}x" if 1 in peer else "n/a"
            lines.append(f"| jaxlc, {r['num_envs']} envs | {fmt(r['steps_per_s'])} | {ratio} |")
        for p in results.get("peer") or []:
            label = "1 env" if p["num_workers"] == 1 else f"{p['num_workers']} async workers"
            lines.append(
                f"| highway-env exit-v0, {label} | {p['steps_per_s_median']:,.1f} | {p['steps_per_s_min']:,.1f} "
                f"| {p['steps_per_s_max']:,.1f} | {p['steps_per_s_median'] / peer[1]:.2f}x |"
            )
        r = results["env"]["render"]
        lines += [
            "",
            f"BEV renderer alone, {r['num_envs']} envs: {fmt(r['frames_per_s'])} frames/s (median | min | max)",
            "",
        ]
        if not peer:
            lines += ["highway-env not measured (install the `bench` extra): no ratio.", ""]
    if "replay" in results:
        lines += ["## Replay", "", replay_bench.markdown(results["replay"]), ""]
    if "update" in results:
        u = results["update"]
        lines += [
            "## D3QN update (the CPU convolution trap)",
            "",
            (
                f"conv `{u['impl']}` (what `auto` picks here), batch {u['batch']}: alone "
                f"{u['alone_updates_per_s']:.1f} updates/s, inside lax.scan {u['scan_updates_per_s']:.1f} "
                f"({u['scan_updates_per_s'] / u['alone_updates_per_s']:.2f}x)"
            ),
            "",
        ]
    if "train" in results:
        lines += [
            f"## Training program ({results.get('config', 'default')} config)",
            "",
            "| setting | env steps/s (median) | min | max | member-updates/s (median) | compile s |",
            "| --- | ---: | ---: | ---: | ---: | ---: |",
        ]
        for r in results["train"]["runs"]:
            lines.append(
                f"| {r['setting']}, {r['num_envs']} envs, batch {r['batch_size']} | {fmt(r['env_steps_per_s'])} "
                f"| {r['updates_per_s']['median']:,.1f} | {r['compile_s']:.1f} |"
            )
        lines.append("")
    if "scaling" in results:
        lines += [
            "## Sweep scaling (one vmapped program)",
            "",
            "| seeds | s per chunk (median) | min | max | cost vs 1 seed | seeds per unit cost |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for r in results["scaling"]["runs"]:
            lines.append(
                f"| {r['seeds']} | {fmt(r['chunk_s'], 2)} | {r['cost_vs_1_seed']:.2f}x | {r['seeds_per_cost']:.2f} |"
            )
        lines.append("")
    if "ttr" in results:
        t = results["ttr"]
        if t["reached"]:
            r = t["reached"]
            lines += [
                "## Time to result",
                "",
                (
                    f"d3qn_demo (1 seed, {results.get('config', 'default')} config) first reached {100 * t['target_success']:.0f} % "
                    f"success on {t['eval_episodes']} held-out episodes after {r['wall_s']:.0f} s "
                    f"({r['env_steps']:,} env steps, compiling and evaluations included)."
                ),
                "",
            ]
        else:
            lines += [
                "## Time to result",
                "",
                (
                    f"d3qn_demo did not reach {100 * t['target_success']:.0f} % within "
                    f"{t['max_env_steps']:,} env steps (best {max([h['success'] for h in t['history']] or [0]):.2f})."
                ),
                "",
            ]
    if "memory" in results:
        lines += [
            "## Training program memory",
            "",
            "| config | members | state GiB | replay GiB | peak estimate GiB |",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        g = lambda b: f"{b / 2**30:.2f}"
        for r in results["memory"]["runs"]:
            lines.append(
                f"| {r['config']} | {r['members']} | {g(r['state_bytes'])} | {g(r['replay_bytes'])} "
                f"| {g(r.get('peak_estimate_bytes', 0))} |"
            )
        lines.append("")
    return "\n".join(lines)


def plot_scaling(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["scaling"]["runs"]
    seeds = [r["seeds"] for r in runs]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(seeds, [r["chunk_s"]["median"] for r in runs], marker="o", label="measured (median)")
    ax.plot(
        seeds, [runs[0]["chunk_s"]["median"] * s for s in seeds], ls="--", color="grey", label="one program per seed"
    )
    ax.set_xlabel("seeds in one vmapped program")
    ax.set_ylabel("wall time of one training chunk (s)")
    ax.set_xticks(seeds)
    ax.grid(alpha=0.3)
    ax.legend()
    m = results["machine"]
    ax.set_title(f"sweep scaling on {m['device']} ({m['backend']})")
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny settings (what the tests run; figures meaningless)")
    p.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections of {SECTIONS}")
    p.add_argument("--no-peer", action="store_true", help="skip highway-env even if installed")
    p.add_argument("--out", default=None, help="folder for the results (default benchmarks/results)")
    p.add_argument(
        "--config",
        default="default",
        help="config of the train, scaling, ttr and memory sections (a name or TOML file)",
    )
    args = p.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in only if s not in SECTIONS]
    if unknown:
        p.error(f"unknown section(s) {unknown}; choose from {SECTIONS}")
    if args.no_peer and "peer" in only:
        only.remove("peer")
    results = {"machine": machine_info(), "quick": args.quick, "sections": only, "config": args.config}
    print(
        f"jaxlc benchmark suite on {results['machine']['device']} ({results['machine']['backend']}), "
        f"sections {', '.join(only)}{' (quick)' if args.quick else ''}",
        flush=True,
    )
    demos = None
    t_all = time.perf_counter()
    for section in only:
        t0 = time.perf_counter()
        if section in ("train", "scaling", "ttr") and demos is None:
            demos = _demo_set(_config(args.config, args.quick))
        if section == "env":
            results["env"] = bench_env(args.quick)
        elif section == "peer":
            results["peer"] = bench_peer(args.quick)
        elif section == "replay":
            results["replay"] = replay_bench.measure(quick=args.quick)
        elif section == "update":
            results["update"] = bench_update(args.quick)
        elif section == "train":
            results["train"] = bench_train(args.quick, demos, base=args.config)
        elif section == "scaling":
            results["scaling"] = bench_scaling(args.quick, demos, base=args.config)
        elif section == "ttr":
            results["ttr"] = bench_time_to_result(args.quick, demos, base=args.config)
        elif section == "memory":
            results["memory"] = bench_memory(args.quick, base=args.config)
        results.setdefault("seconds", {})[section] = time.perf_counter() - t0
    results["seconds"]["total"] = time.perf_counter() - t_all
    folder = args.out or RESULTS_DIR
    tag = results["machine"]["backend"] + ("_quick" if args.quick else "")
    table = markdown(results)
    print("\n" + table)
    write_text(os.path.join(folder, f"suite_{tag}.json"), json.dumps(results, indent=2) + "\n")
    write_text(os.path.join(folder, f"suite_{tag}.md"), table + "\n")
    if "scaling" in results:
        plot_scaling(results, os.path.join(folder, f"sweep_scaling_{tag}.png"))
    print(f"\nwritten {os.path.join(folder, f'suite_{tag}.json')} ({results['seconds']['total']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
