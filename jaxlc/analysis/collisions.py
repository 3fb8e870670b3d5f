"""Where a trained run's collisions come from (``jaxlc analyse collisions RUN_DIR``).

    result = diagnose_collisions("runs/default")

Every policy of the run (its D3QN members, BC, the expert) replays the held-out
scenarios of its ``eval.json`` (same keys, same episode count, so the collision counts
are the same), decision by decision, and each collision is classified: did it happen
during one of the ego's own lane changes, and at which decision did that change begin;
was the vehicle it hit ahead or behind, and was that vehicle changing lanes itself (and
already when the ego's change began: then its intention was in the state the ego
decided on, and in the BEV only as its turn signal, ``EnvParams.bev_signal_width``).
Each lane change is also checked against the scripted expert's gap acceptance in the
state it began in (on the simulator's exact positions and speeds): would the expert have
begun a change there, and if not, which of its checks failed (``GAP_CHECKS``: the gap
ahead or behind too small now, too small over the change at constant speeds, or a TTC
too short)? A collision in a change the expert would have refused is a decision the
learner got wrong, not a situation no driver could have handled.

The first decision of an episode matters on its own: the observation then is one frame
repeated (nothing in it moves), so the speeds of the vehicles in the target lane cannot
be seen. Lane changes begun there are counted apart from later ones, with their
collision rates. Writes collisions.json and collisions.md into the run directory, or into
``out_dir`` (a new or empty directory).
"""

from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc import actions
from jaxlc.demos.expert import GAP_CHECKS, ExpertParams, expert_action, gap_checks
from jaxlc.env import LaneChangeEnv
from jaxlc.errors import RunError
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation.policies import Policy, make_policy
from jaxlc.files import write_text
from jaxlc.harness.report import margin_note
from jaxlc.harness.rundir import check_out_dir
from jaxlc.harness.trained import arms, bc_agent, load_trained
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EGO


@struct.dataclass
class Trace:
    """Per decision of ``num_episodes`` episodes (one per env), frozen once finished."""

    live: jax.Array  # (T, E) bool, the episode was still running at this decision
    collision: jax.Array  # (T, E) bool, this decision ended in a collision
    ego_changing: jax.Array  # (T, E) bool, the ego is in a lane change after this decision
    dx: jax.Array  # (T, E, N) m, traffic x minus ego x after this decision
    dy: jax.Array  # (T, E, N) m, traffic y minus ego y
    traffic_changing: jax.Array  # (T, E, N) bool
    expert_go: jax.Array  # (T, E) bool, the expert would command a lane change in this decision's state
    expert_fails: jax.Array  # (T, E, 6) bool, which of its GAP_CHECKS fail in that state


def trace_episodes(
    env: LaneChangeEnv,
    policy: Policy,
    key: jax.Array,
    params: EnvParams,
    num_episodes: int,
    num_steps: int,
    expert: ExpertParams,
) -> Trace:
    """``num_steps`` decisions (at least params.max_steps) of one episode per env; the
    scenarios are those of ``rollout.episode_outcomes`` for the same key. ``expert`` is
    the demonstrator whose verdict on each state is recorded."""
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(k_reset, num_episodes), params)
    step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    act = jax.vmap(policy, in_axes=(0, 0, 0, None))
    expert_go = jax.vmap(lambda s: expert_action(s, env.config, expert) == actions.LANE_RIGHT)
    expert_fails = jax.vmap(lambda s: gap_checks(s, env.config, expert))

    def body(carry, k):
        obs, state, done = carry
        keys = jax.random.split(k, num_episodes)
        action = act(keys, obs, state, params)
        obs2, state2, _, terminated, truncated, info = step(keys, state, action, params)
        v = state2.vehicles
        live = ~done
        record = Trace(
            live=live,
            collision=live & info["collision"],
            ego_changing=v.changing[:, EGO],
            dx=v.x[:, 1:] - v.x[:, EGO, None],
            dy=v.y[:, 1:] - v.y[:, EGO, None],
            traffic_changing=v.changing[:, 1:],
            expert_go=expert_go(state),
            expert_fails=expert_fails(state),
        )
        keep = lambda n, o: jnp.where(live.reshape((-1,) + (1,) * (n.ndim - 1)), n, o)
        return (keep(obs2, obs), jax.tree.map(keep, state2, state), done | terminated | truncated), record

    init = (obs, state, jnp.zeros(num_episodes, bool))
    _, trace = jax.lax.scan(body, init, jax.random.split(k_run, num_steps))
    return trace


@functools.partial(jax.jit, static_argnames=("env", "agent_config", "episodes", "num_steps"))
def trace_networks(
    env,
    params,
    agent_config,
    stacked_params,
    keys,
    episodes: int,
    num_steps: int,
    expert: ExpertParams,
    change_margin: jax.Array | float = 0.0,
) -> Trace:
    """Traces of M greedy networks (cautious by ``change_margin``), network i on ``keys[i]``'s
    scenarios: (M, T, E, ...)."""

    def one(p, k):
        policy = ev.greedy_policy(p, agent_config, change_margin)
        return trace_episodes(env, policy, k, params, episodes, num_steps, expert)

    return jax.vmap(one)(stacked_params, keys)


@functools.partial(jax.jit, static_argnames=("env", "name", "episodes", "num_steps"))
def trace_baseline(env, params, name: str, keys, episodes: int, num_steps: int, expert: ExpertParams) -> Trace:
    policy = make_policy(name, env)
    return jax.vmap(lambda k: trace_episodes(env, policy, k, params, episodes, num_steps, expert))(keys)


def classify(trace: Trace) -> dict:
    """Counts over the leading (member or seed) axis and the episodes of ``trace``."""
    t = jax.tree.map(np.asarray, trace)
    live, coll, changing, expert_go = t.live, t.collision, t.ego_changing, t.expert_go  # (S, T, E)
    before = np.concatenate([np.zeros_like(changing[:, :1]), changing[:, :-1]], axis=1)
    starts = live & changing & ~before  # a lane change began at this decision
    start_step = np.where(starts, np.arange(live.shape[1])[None, :, None], -1)
    # The change under way at each decision began at the latest start so far.
    current_start = np.maximum.accumulate(start_step, axis=1)
    first = {"changes": 0, "collisions": 0}
    later = {"changes": 0, "collisions": 0}
    kinds = {
        "during own lane change": 0,
        "hit a vehicle ahead": 0,
        "hit by / into a vehicle behind": 0,
        "other vehicle changing lanes": 0,
        "other vehicle already changing lanes when the ego began": 0,
    }
    fatal_start, fatal_refused = [], 0
    failed_checks = {name: {"changes": 0, "collisions": 0} for name in GAP_CHECKS}
    refused_starts = starts & ~expert_go
    for j, name in enumerate(GAP_CHECKS):  # a refused change may fail several checks
        failed_checks[name]["changes"] = int((refused_starts & t.expert_fails[..., j]).sum())
    s_idx, t_idx, e_idx = np.nonzero(coll)
    for s, i, e in zip(s_idx, t_idx, e_idx):
        d = np.hypot(t.dx[s, i, e], t.dy[s, i, e])
        j = int(np.argmin(d))  # the vehicle hit: the nearest one
        own_change = bool(changing[s, i, e] or before[s, i, e])
        kinds["during own lane change"] += own_change
        kinds["hit a vehicle ahead" if t.dx[s, i, e, j] > 0 else "hit by / into a vehicle behind"] += 1
        kinds["other vehicle changing lanes"] += bool(t.traffic_changing[s, i, e, j])
        if own_change:
            start = int(current_start[s, i, e])
            # The state the ego's change was decided on is the record before its start (a
            # fresh scene at decision 1, where nobody is changing lanes).
            kinds["other vehicle already changing lanes when the ego began"] += bool(
                start >= 1 and t.traffic_changing[s, start - 1, e, j]
            )
            fatal_start.append(start)
            refused = start >= 0 and not expert_go[s, start, e]
            fatal_refused += int(refused)
            for j, name in enumerate(GAP_CHECKS):
                failed_checks[name]["collisions"] += int(refused and t.expert_fails[s, start, e, j])
    n_starts_first = int(starts[:, 0].sum())
    first["changes"], later["changes"] = n_starts_first, int(starts.sum()) - n_starts_first
    first["collisions"] = sum(1 for u in fatal_start if u == 0)
    later["collisions"] = len(fatal_start) - first["collisions"]
    refused = {"changes": int((starts & ~expert_go).sum()), "collisions": fatal_refused}
    accepted = {"changes": int((starts & expert_go).sum()), "collisions": len(fatal_start) - fatal_refused}
    for part in (first, later, refused, accepted):
        part["collision_rate"] = part["collisions"] / part["changes"] if part["changes"] else 0.0
    episodes = int(live[:, 0].sum())
    return {
        "episodes": episodes,
        "collisions": int(coll.sum()),
        "kinds": kinds,
        "changes_begun_at_first_decision": first,
        "changes_begun_later": later,
        "changes_the_expert_would_refuse": refused,
        "changes_the_expert_would_begin": accepted,
        "refused_changes_by_failed_check": failed_checks,
        "episodes_changing_at_first_decision": n_starts_first / max(episodes, 1),
        "fatal_change_start_decisions": sorted(fatal_start),
    }


def diagnose_collisions(run_dir: str, episodes: int | None = None, out_dir: str | None = None) -> dict:
    """Classify every policy's held-out collisions: the scenarios of the run's eval.json,
    or ``episodes`` per policy (split over the seeds) when given. The outputs go to
    ``out_dir`` (a new or empty directory) when given, else into the run directory."""
    if episodes is not None and episodes < 1:
        raise RunError(f"--episodes must be >= 1, got {episodes}")
    check_out_dir(out_dir)
    run = load_trained(run_dir)
    cfg = run.cfg
    env, params = run.env, run.env_params
    per_seed, eval_seed, margin = cfg.eval_episodes_per_seed, cfg.eval.scenario_seed, cfg.eval.change_margin
    eval_path = os.path.join(run_dir, "eval.json")
    if os.path.exists(eval_path):  # a re-evaluation may have changed them
        with open(eval_path) as f:
            saved = json.load(f)
        per_seed, eval_seed = saved.get("episodes_per_seed", per_seed), saved.get("eval_seed", eval_seed)
        margin = saved.get("change_margin", margin)
    if episodes is not None:
        per_seed = -(-episodes // len(cfg.seeds))
    num_steps = int(params.max_steps)
    expert = ExpertParams.default()  # its gap acceptance only: no observe_steps wait
    out = {"episodes_per_seed": per_seed, "eval_seed": eval_seed, "change_margin": margin, "policies": {}}
    if run.rl_params is not None:
        keys = jnp.stack([ev.eval_key(eval_seed, s) for _, s in run.members])
        agent = cfg.agent_config()
        trace = trace_networks(env, params, agent, run.rl_params, keys, per_seed, num_steps, expert, margin)
        for method in arms(run.members):
            idx = np.array([i for i, (m, _) in enumerate(run.members) if m == method])
            out["policies"][method] = classify(jax.tree.map(lambda x, idx=idx: x[idx], trace))
    seed_keys = ev.stack_keys(eval_seed, list(cfg.seeds))
    if run.bc_params is not None:
        trace = trace_networks(env, params, bc_agent(cfg), run.bc_params, seed_keys, per_seed, num_steps, expert)
        out["policies"]["bc"] = classify(trace)
    out["policies"]["expert"] = classify(trace_baseline(env, params, "expert", seed_keys, per_seed, num_steps, expert))
    out_dir = out_dir or run_dir
    write_text(os.path.join(out_dir, "collisions.json"), json.dumps(out, indent=2) + "\n")
    write_text(os.path.join(out_dir, "collisions.md"), collision_report(out) + "\n")
    return out


def collision_table(result: dict) -> str:
    pct = lambda k, n: f"{k} ({100 * k / n:.1f} %)" if n else "0"
    lines = [
        (
            "| policy | collisions / episodes | during own lane change | of those, change begun at decision 1 "
            "| changes begun at decision 1: collided | changes begun later: collided |"
        ),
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


def expert_table(result: dict) -> str:
    """Lane changes split by the expert's verdict on the state each began in."""
    pct = lambda part: f"{part['collisions']} ({100 * part['collision_rate']:.1f} %) of {part['changes']}"
    lines = [
        "| policy | changes the expert would refuse: collided | changes the expert would begin: collided |",
        "| --- | --- | --- |",
    ]
    for name, r in result["policies"].items():
        lines.append(
            f"| {name} | {pct(r['changes_the_expert_would_refuse'])} | {pct(r['changes_the_expert_would_begin'])} |"
        )
    return "\n".join(lines)


def failed_check_table(result: dict) -> str:
    """Refused lane changes by the expert's check that failed (changes, of them collided)."""
    lines = ["| policy | " + " | ".join(GAP_CHECKS) + " |", "| --- |" + " --- |" * len(GAP_CHECKS)]
    for name, r in result["policies"].items():
        by = r.get("refused_changes_by_failed_check")
        if by:
            lines.append(
                f"| {name} | " + " | ".join(f"{by[c]['changes']} ({by[c]['collisions']})" for c in GAP_CHECKS) + " |"
            )
    return "\n".join(lines)


def collision_report(result: dict) -> str:
    lines = [
        "# Where the collisions come from",
        "",
        (
            f"{result['episodes_per_seed']} held-out episodes per seed (the scenarios of eval.json). A lane change "
            "begun at decision 1 was chosen on the episode's first observation, one frame repeated: the speeds of "
            "the vehicles in the target lane cannot be seen in it." + margin_note(result.get("change_margin", 0.0))
        ),
        "",
        collision_table(result),
        "",
        (
            "| policy | hit a vehicle ahead | into / by a vehicle behind | that vehicle was changing lanes at the "
            "collision | that vehicle was changing lanes when the ego's change began |"
        ),
        "| --- | --- | --- | --- | --- |",
    ]
    for name, r in result["policies"].items():
        k = r["kinds"]
        lines.append(
            f"| {name} | {k['hit a vehicle ahead']} | {k['hit by / into a vehicle behind']} "
            f"| {k['other vehicle changing lanes']} "
            f"| {k['other vehicle already changing lanes when the ego began']} |"
        )
    lines += [
        "",
        (
            "The expert's verdict on the state each lane change began in (its gap acceptance on the simulator's "
            "exact positions and speeds; no observe wait):"
        ),
        "",
        expert_table(result),
        "",
        (
            "The checks that failed in the refused changes, changes (of them collided); a change may fail several "
            "(the gaps to the target lane's front and rear vehicles now and over the change at constant speeds, "
            "the TTCs):"
        ),
        "",
        failed_check_table(result),
    ]
    return "\n".join(lines)
