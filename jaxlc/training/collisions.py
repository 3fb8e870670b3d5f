"""Where a trained run's collisions come from: ``python -m jaxlc.collisions RUN_DIR``.

    result = diagnose_collisions("runs/default")

Every policy of the run (its D3QN members, BC, the expert) replays the held-out
scenarios of its ``eval.json`` (same keys, same episode count, so the collision counts
are the same), decision by decision, and each collision is classified: did it happen
during one of the ego's own lane changes, and at which decision did that change begin;
was the vehicle it hit ahead or behind, and was that vehicle changing lanes itself.

The first decision of an episode matters on its own: the observation then is one frame
repeated (nothing in it moves), so the speeds of the vehicles in the target lane cannot
be seen. Lane changes begun there are counted apart from later ones, with their
collision rates. Writes collisions.json and collisions.md into the run directory.
"""

from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc.config import write_text_atomic
from jaxlc.env import LaneChangeEnv
from jaxlc.policies import Policy, make_policy
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EGO
from jaxlc.training import evaluation as ev


@struct.dataclass
class Trace:
    """Per decision of ``num_episodes`` episodes (one per env), frozen once finished."""

    live: jax.Array  # (T, E) bool, the episode was still running at this decision
    collision: jax.Array  # (T, E) bool, this decision ended in a collision
    ego_changing: jax.Array  # (T, E) bool, the ego is in a lane change after this decision
    dx: jax.Array  # (T, E, N) m, traffic x minus ego x after this decision
    dy: jax.Array  # (T, E, N) m, traffic y minus ego y
    traffic_changing: jax.Array  # (T, E, N) bool


def trace_episodes(env: LaneChangeEnv, policy: Policy, key: jax.Array, params: EnvParams, num_episodes: int,
                   num_steps: int) -> Trace:  # fmt: skip
    """``num_steps`` decisions (at least params.max_steps) of one episode per env; the
    scenarios are those of ``rollout.episode_outcomes`` for the same key."""
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(k_reset, num_episodes), params)
    step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    act = jax.vmap(policy, in_axes=(0, 0, 0, None))

    def body(carry, k):
        obs, state, done = carry
        keys = jax.random.split(k, num_episodes)
        action = act(keys, obs, state, params)
        obs2, state2, _, terminated, truncated, info = step(keys, state, action, params)
        v = state2.vehicles
        live = ~done
        record = Trace(
            live=live, collision=live & info["collision"], ego_changing=v.changing[:, EGO],
            dx=v.x[:, 1:] - v.x[:, EGO, None], dy=v.y[:, 1:] - v.y[:, EGO, None], traffic_changing=v.changing[:, 1:],
        )  # fmt: skip
        keep = lambda n, o: jnp.where(live.reshape((-1,) + (1,) * (n.ndim - 1)), n, o)
        return (keep(obs2, obs), jax.tree.map(keep, state2, state), done | terminated | truncated), record

    init = (obs, state, jnp.zeros(num_episodes, bool))
    _, trace = jax.lax.scan(body, init, jax.random.split(k_run, num_steps))
    return trace


@functools.partial(jax.jit, static_argnames=("env", "agent_config", "episodes", "num_steps"))
def trace_networks(env, params, agent_config, stacked_params, keys, episodes: int, num_steps: int) -> Trace:
    """Traces of M greedy networks, network i on ``keys[i]``'s scenarios: (M, T, E, ...)."""
    one = lambda p, k: trace_episodes(env, ev.greedy_policy(p, agent_config), k, params, episodes, num_steps)
    return jax.vmap(one)(stacked_params, keys)


@functools.partial(jax.jit, static_argnames=("env", "name", "episodes", "num_steps"))
def trace_baseline(env, params, name: str, keys, episodes: int, num_steps: int) -> Trace:
    policy = make_policy(name, env)
    return jax.vmap(lambda k: trace_episodes(env, policy, k, params, episodes, num_steps))(keys)


def classify(trace: Trace) -> dict:
    """Counts over the leading (member or seed) axis and the episodes of ``trace``."""
    t = jax.tree.map(np.asarray, trace)
    live, coll, changing = t.live, t.collision, t.ego_changing  # (S, T, E)
    before = np.concatenate([np.zeros_like(changing[:, :1]), changing[:, :-1]], axis=1)
    starts = live & changing & ~before  # a lane change began at this decision
    start_step = np.where(starts, np.arange(live.shape[1])[None, :, None], -1)
    # The change under way at each decision began at the latest start so far.
    current_start = np.maximum.accumulate(start_step, axis=1)
    first = {"changes": 0, "collisions": 0}
    later = {"changes": 0, "collisions": 0}
    kinds = {"during own lane change": 0, "hit a vehicle ahead": 0, "hit by / into a vehicle behind": 0,
             "other vehicle changing lanes": 0}  # fmt: skip
    fatal_start = []
    s_idx, t_idx, e_idx = np.nonzero(coll)
    for s, i, e in zip(s_idx, t_idx, e_idx):
        d = np.hypot(t.dx[s, i, e], t.dy[s, i, e])
        j = int(np.argmin(d))  # the vehicle hit: the nearest one
        own_change = bool(changing[s, i, e] or before[s, i, e])
        kinds["during own lane change"] += own_change
        kinds["hit a vehicle ahead" if t.dx[s, i, e, j] > 0 else "hit by / into a vehicle behind"] += 1
        kinds["other vehicle changing lanes"] += bool(t.traffic_changing[s, i, e, j])
        if own_change:
            fatal_start.append(int(current_start[s, i, e]))
    n_starts_first = int(starts[:, 0].sum())
    first["changes"], later["changes"] = n_starts_first, int(starts.sum()) - n_starts_first
    first["collisions"] = sum(1 for u in fatal_start if u == 0)
    later["collisions"] = len(fatal_start) - first["collisions"]
    for part in (first, later):
        part["collision_rate"] = part["collisions"] / part["changes"] if part["changes"] else 0.0
    episodes = int(live[:, 0].sum())
    return {
        "episodes": episodes,
        "collisions": int(coll.sum()),
        "kinds": kinds,
        "changes_begun_at_first_decision": first,
        "changes_begun_later": later,
        "episodes_changing_at_first_decision": n_starts_first / max(episodes, 1),
        "fatal_change_start_decisions": sorted(fatal_start),
    }


def diagnose_collisions(run_dir: str, episodes: int | None = None) -> dict:
    """Classify every policy's held-out collisions: the scenarios of the run's eval.json,
    or ``episodes`` per policy (split over the seeds) when given."""
    from jaxlc.training.run import RunError, arms, bc_agent, load_trained

    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    run = load_trained(run_dir)
    cfg = run.cfg
    env, params = cfg.make_env(), cfg.env_params()
    per_seed, eval_seed = cfg.eval_episodes_per_seed, cfg.eval.seed
    eval_path = os.path.join(run_dir, "eval.json")
    if os.path.exists(eval_path):  # a re-evaluation may have changed them
        with open(eval_path) as f:
            saved = json.load(f)
        per_seed, eval_seed = saved.get("episodes_per_seed", per_seed), saved.get("eval_seed", eval_seed)
    if episodes is not None:
        per_seed = -(-episodes // len(cfg.seeds))
    num_steps = int(params.max_steps)
    out = {"episodes_per_seed": per_seed, "eval_seed": eval_seed, "policies": {}}
    if run.rl_params is not None:
        keys = jnp.stack([ev.eval_key(eval_seed, s) for _, s in run.members])
        trace = trace_networks(env, params, cfg.agent_config(), run.rl_params, keys, per_seed, num_steps)
        for method in arms(run.members):
            idx = np.array([i for i, (m, _) in enumerate(run.members) if m == method])
            out["policies"][method] = classify(jax.tree.map(lambda x, idx=idx: x[idx], trace))
    seed_keys = ev.stack_keys(eval_seed, list(cfg.seeds))
    if run.bc_params is not None:
        trace = trace_networks(env, params, bc_agent(cfg), run.bc_params, seed_keys, per_seed, num_steps)
        out["policies"]["bc"] = classify(trace)
    out["policies"]["expert"] = classify(trace_baseline(env, params, "expert", seed_keys, per_seed, num_steps))
    write_text_atomic(os.path.join(run_dir, "collisions.json"), json.dumps(out, indent=2) + "\n")
    write_text_atomic(os.path.join(run_dir, "collisions.md"), collision_report(out) + "\n")
    return out


def collision_table(result: dict) -> str:
    pct = lambda k, n: f"{k} ({100 * k / n:.1f} %)" if n else "0"
    lines = [
        ("| policy | collisions / episodes | during own lane change | of those, change begun at decision 1 "
         "| changes begun at decision 1: collided | changes begun later: collided |"),
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in result["policies"].items():
        first, later = r["changes_begun_at_first_decision"], r["changes_begun_later"]
        own = r["kinds"]["during own lane change"]
        lines.append(
            f"| {name} | {r['collisions']} / {r['episodes']} | {own} | {first['collisions']} "
            f"| {pct(first['collisions'], first['changes'])} of {first['changes']} "
            f"| {pct(later['collisions'], later['changes'])} of {later['changes']} |"
        )
    return "\n".join(lines)


def collision_report(result: dict) -> str:
    lines = [
        "# Where the collisions come from",
        "",
        (f"{result['episodes_per_seed']} held-out episodes per seed (the scenarios of eval.json). A lane change "
         "begun at decision 1 was chosen on the episode's first observation, one frame repeated: the speeds of "
         "the vehicles in the target lane cannot be seen in it."),
        "",
        collision_table(result),
        "",
        "| policy | hit a vehicle ahead | into / by a vehicle behind | that vehicle was changing lanes |",
        "| --- | --- | --- | --- |",
    ]
    for name, r in result["policies"].items():
        k = r["kinds"]
        lines.append(f"| {name} | {k['hit a vehicle ahead']} | {k['hit by / into a vehicle behind']} "
                     f"| {k['other vehicle changing lanes']} |")  # fmt: skip
    return "\n".join(lines)
