"""Where a training step's time goes: the sweep's vector step taken apart.

    python -m benchmarks.step_parts                   # the default config's sweep
    python -m benchmarks.step_parts --config quick --set train.batch_size=16
    python -m benchmarks.step_parts --quick           # the smoke config (figures meaningless)

Every part is the config's own code as the training program runs it: vmapped over the
sweep's members, scanned over ``train.chunk_steps`` vector steps, compiled first, then
the median of ``--repeats`` calls, timed in rounds of one call of every part (a machine's
speed can drift within minutes: in rounds the drift slows every part alike, and the
differences below stay meaningful). The buffers are first filled past ``learning_starts``
(a few chunks of the program itself), and a part that changes the state gets it
donated, as the training program does (a copy of every member's replay buffer per call
would otherwise be timed too). Parts, per vector step of all members:

    step     act + env + store + learn: the training program's chunk
    collect  act + env + store (no update)
    act      the epsilon-greedy forward pass over each member's environments
    env      env.step of each member's environments (the agent's last actions held)
    learn    sample + update + priorities, as many as the step does
    sample   replay.sample: the batch, its frames gathered
    update   d3qn.update on one fixed batch
    sample+update   both, a new batch for every update (no priorities)
    priorities      replay.update_priorities of one batch, new TD errors each time

and by difference: store = collect - act - env; new batches = sample+update - sample -
update (what an update costs more on new data than on a batch in cache); the rest of
learn = learn - sample+update - priorities; the rest = step - collect - learn (the step's
bookkeeping, and noise).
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
from benchmarks.suite import _fake_demos
from jaxlc import replay
from jaxlc.agent import d3qn
from jaxlc.config import load_config
from jaxlc.core import train_d3qn as prog
from jaxlc.files import write_text
from jaxlc.harness.sweep import build_sweep, run_members

MEASURED = ("step", "collect", "act", "env", "learn", "sample", "update", "sample+update", "priorities")


def _members(fn):
    """``fn(member_state, member_hyper, demos, env_params, program)`` over the stacked members."""
    return lambda state, hyper, demos, env_params, program: jax.vmap(lambda s, h: fn(s, h, demos, env_params, program))(
        state, hyper
    )


def _learn_only(s, h, demos, env_params, program):
    def body(s, _):
        for _ in range(program.updates_per_step):
            key, k = jax.random.split(s.key)
            s, metrics = prog._learn(s.replace(key=key), h, program, demos, k)
        return s, metrics["loss"]

    return jax.lax.scan(body, s, None, length=program.chunk_steps)


def _sample_only(s, h, demos, env_params, program):
    def body(total, key):
        b = prog.sample_batch(s, h, program, demos, key)
        return total + jnp.sum(b.obs[..., -1], dtype=jnp.float32) + jnp.sum(
            b.next_obs[..., -1], dtype=jnp.float32
        ), None

    keys = jax.random.split(s.key, program.chunk_steps * program.updates_per_step)
    return jax.lax.scan(body, jnp.zeros((), jnp.float32), keys)[0]


def _update_only(s, h, demos, env_params, program):
    batch = prog.sample_batch(s, h, program, demos, s.key)

    def body(agent, _):
        agent, _, metrics = d3qn.update(agent, batch, h.d3qn, program.agent)
        return agent, metrics["loss"]

    return jax.lax.scan(body, s.agent, None, length=program.chunk_steps * program.updates_per_step)


def _sample_and_update(s, h, demos, env_params, program):
    """A new batch for every update, as learning draws them, but no priorities."""

    def body(agent, key):
        batch = prog.sample_batch(s.replace(agent=agent), h, program, demos, key)
        agent, _, metrics = d3qn.update(agent, batch, h.d3qn, program.agent)
        return agent, metrics["loss"]

    keys = jax.random.split(s.key, program.chunk_steps * program.updates_per_step)
    return jax.lax.scan(body, s.agent, keys)


def _priorities_only(s, h, demos, env_params, program):
    """replay.update_priorities of one fixed batch with new TD errors each time; only the
    sum trees are carried (the frames are not copied)."""
    if program.mode != "prioritized":  # no sum trees: nothing to time
        return jnp.zeros(())
    batch = prog.sample_batch(s, h, program, demos, s.key)
    trees = (s.buffer.agent_tree, s.buffer.demo_tree, s.buffer.max_priority)

    def body(trees, key):
        td = jax.random.normal(key, batch.action.shape)
        buffer = s.buffer.replace(agent_tree=trees[0], demo_tree=trees[1], max_priority=trees[2])
        buffer = replay.update_priorities(
            buffer, batch.is_demo, batch.env, batch.index, td, h.alpha, h.eps_agent, h.eps_demo
        )
        return (buffer.agent_tree, buffer.demo_tree, buffer.max_priority), None

    keys = jax.random.split(s.key, program.chunk_steps * program.updates_per_step)
    return jax.lax.scan(body, trees, keys)[0]


def _act_only(s, h, demos, env_params, program):
    eps = d3qn.epsilon(s.env_steps.astype(jnp.float32), h.d3qn)

    def body(obs, key):
        action = d3qn.epsilon_greedy(key, s.agent.params, obs, eps, program.agent)
        # obs depends on the last action (never in fact changed), so the forward pass stays in the loop
        return jnp.where(jnp.sum(action) < 0, obs + 1, obs), action

    return jax.lax.scan(body, s.obs, jax.random.split(s.key, program.chunk_steps))[1]


def _env_only(s, h, demos, env_params, program):
    action = jnp.zeros((program.num_envs,), jnp.int32)
    step = jax.vmap(program.env.step, in_axes=(0, 0, 0, None))

    def body(env_state, key):
        obs, env_state, *_ = step(jax.random.split(key, program.num_envs), env_state, action, env_params)
        return env_state, obs[..., -1].sum(dtype=jnp.float32)

    return jax.lax.scan(body, s.env_state, jax.random.split(s.key, program.chunk_steps))


_jit = functools.partial(jax.jit, static_argnames=("program",))
PARTS = {
    "learn": _jit(_members(_learn_only), donate_argnums=0),
    "sample": _jit(_members(_sample_only)),
    "update": _jit(_members(_update_only)),
    "sample+update": _jit(_members(_sample_and_update)),
    "priorities": _jit(_members(_priorities_only)),
    "act": _jit(_members(_act_only)),
    "env": _jit(_members(_env_only)),
}


def _timed(fn) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def timed_rounds(calls: dict, repeats: int) -> tuple[dict, dict]:
    """Seconds of each of ``calls`` (name -> a function of no arguments): its first call
    (compiling), then ``repeats`` rounds of one call of every one (a machine's drift slows
    every part alike). Returns (first call s, the rounds' s per name)."""
    first = {name: _timed(fn) for name, fn in calls.items()}
    samples = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            samples[name].append(_timed(fn))
    return first, samples


def step_parts(cfg, repeats: int = 5, fill_chunks: int | None = None) -> dict:
    """Each part's ms per vector step of all members (``MEASURED``), the derived ones, and
    the member count. ``fill_chunks``: chunks run first (default: past learning_starts)."""
    sweep = build_sweep(cfg, _fake_demos(cfg))
    p, t = sweep.program, cfg.train
    per_chunk = t.chunk_steps * t.num_envs
    fill = fill_chunks if fill_chunks is not None else -(-t.learning_starts // per_chunk) + 1
    state = sweep.init()
    for _ in range(fill):
        state, _ = sweep.chunk(state)
    holder = {"state": state}  # the donating parts take the state and hand back the new one

    def run(learn: bool):
        holder["state"], logs = run_members(
            holder["state"], sweep.hyper, sweep.env_params, sweep.demos, p, learn, t.chunk_steps
        )
        return logs

    def learn_part():
        holder["state"], losses = PARTS["learn"](holder["state"], sweep.hyper, sweep.demos, sweep.env_params, p)
        return losses

    args = lambda: (holder["state"], sweep.hyper, sweep.demos, sweep.env_params, p)
    calls = {
        "step": lambda: run(True),
        "collect": lambda: run(False),
        "act": lambda: PARTS["act"](*args()),
        "env": lambda: PARTS["env"](*args()),
        "learn": learn_part,
        "sample": lambda: PARTS["sample"](*args()),
        "update": lambda: PARTS["update"](*args())[1],
        "sample+update": lambda: PARTS["sample+update"](*args())[1],
        "priorities": lambda: PARTS["priorities"](*args()),
    }
    compile_s, samples = timed_rounds({name: calls[name] for name in MEASURED}, repeats)
    ms = {name: 1000 * statistics.median(v) / t.chunk_steps for name, v in samples.items()}
    derived = {
        "store": ms["collect"] - ms["act"] - ms["env"],
        "new batches": ms["sample+update"] - ms["sample"] - ms["update"],
        "rest of learn": ms["learn"] - ms["sample+update"] - ms["priorities"],
        "rest": ms["step"] - ms["collect"] - ms["learn"],
    }
    return {
        "members": sweep.size,
        "ms_per_step": ms,
        "derived_ms_per_step": derived,
        "compile_s": compile_s,
        "samples_s": samples,  # per part, each round's call (chunk_steps vector steps)
    }


ROWS = (
    ("act", "act: epsilon-greedy forward pass"),
    ("env", "env: env.step of every environment"),
    ("store", "store: replay.add (collect - act - env)"),
    ("sample", "sample: the batch and its frames"),
    ("update", "update: d3qn.update on one fixed batch"),
    ("new batches", "an update's extra cost on a new batch each time (sample+update - sample - update)"),
    ("priorities", "priorities: replay.update_priorities (prioritized replay only)"),
    ("rest of learn", "the rest of learn (learn - sample+update - priorities)"),
    ("rest", "the rest (step - collect - learn)"),
)


def markdown(name: str, r: dict) -> str:
    ms = r["ms_per_step"] | r["derived_ms_per_step"]
    step, m = ms["step"], r["members"]
    lines = [
        f"## One vector step of `{name}`'s sweep ({m} members), taken apart",
        "",
        "| part | ms per step | ms per member | share of the step |",
        "| --- | ---: | ---: | ---: |",
    ]
    lines += [f"| {label} | {ms[k]:,.2f} | {ms[k] / m:,.2f} | {100 * ms[k] / step:.0f} % |" for k, label in ROWS]
    lines.append(f"| **the step (measured)** | {step:,.2f} | {step / m:,.2f} | 100 % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.step_parts", description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="a built-in config or a TOML file (default: default)")
    p.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value (repeatable)"
    )
    p.add_argument("--repeats", type=int, default=5, metavar="N", help="timed calls per part (default 5)")
    p.add_argument("--quick", action="store_true", help="the smoke config, 2 calls per part (figures meaningless)")
    p.add_argument("--out", default=None, help="folder for step_parts_<backend>.json (default benchmarks/results)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    name = "smoke" if args.quick else (args.config or "default")
    cfg = load_config(name, args.set)
    result = step_parts(cfg, repeats=2 if args.quick else args.repeats)
    result |= {"config": name, "overrides": args.set, "machine": machine_info()}
    print(markdown(name, result))
    tag = result["machine"]["backend"] + ("_quick" if args.quick else "")
    write_text(os.path.join(args.out or RESULTS_DIR, f"step_parts_{tag}.json"), json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
