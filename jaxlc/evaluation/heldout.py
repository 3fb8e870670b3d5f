"""Held-out evaluation of trained greedy policies (the paper's Table 3, with more episodes).

Seed s of every method (and every baseline) plays the same held-out scenarios, drawn
from ``fold_in(PRNGKey(scenario seed), s)`` (the seed of ``eval.split``, ``SPLITS``): a paired comparison between methods, and
independent episodes across seeds, so rates pooled over seeds have honest intervals.
Training scenarios come from ``PRNGKey(seed)`` streams, independent of these.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc.agent import d3qn
from jaxlc.demos.expert import ExpertParams
from jaxlc.demos.planner import PlannerConfig
from jaxlc.env import LaneChangeEnv
from jaxlc.evaluation.decisions import cautious_argmax, ensemble_argmax
from jaxlc.evaluation.policies import TEACHER, Policy, make_policy, scripted_policy
from jaxlc.evaluation.rollout import SPEED_BIN, EpisodeOutcomes, episode_outcomes
from jaxlc.evaluation.stats import seed_interval, wilson
from jaxlc.sim.params import EnvParams

# eval.split's scenario streams, each with one role: settings are chosen on "tuning", checked on
# "validation", and "test" is reported.
SPLITS = {"tuning": 9_000_000, "validation": 8_000_000, "test": 10_000_000}


def eval_key(eval_seed: int, seed: int) -> jax.Array:
    return jax.random.fold_in(jax.random.PRNGKey(eval_seed), seed)


@struct.dataclass
class GreedyPolicy:
    """The trained network's argmax as a ``policy(key, obs, state, params)``; with a
    ``change_margin`` (Q-networks: eval.change_margin) its cautious argmax. A pytree whose
    leaves are the weights and the margin: a jitted function that takes it as an argument
    compiles once for every network of one config."""

    net_params: Any
    change_margin: jax.Array
    agent_config: d3qn.D3QNConfig = struct.field(pytree_node=False)

    def __call__(self, key, obs, state, params):
        del key, state, params
        return cautious_argmax(d3qn.q_values(self.net_params, obs[None], self.agent_config)[0], self.change_margin)


def greedy_policy(net_params, agent_config: d3qn.D3QNConfig, change_margin: jax.Array | float = 0.0) -> GreedyPolicy:
    return GreedyPolicy(net_params, jnp.asarray(change_margin, jnp.float32), agent_config)


def ensemble_policy(
    stacked_params, agent_config: d3qn.D3QNConfig, change_margin: jax.Array | float, rule: str
) -> Policy:
    """M networks (params stacked on a leading axis) deciding together (``ensemble_argmax``)."""

    def policy(key, obs, state, params):
        del key, state, params
        q = jax.vmap(lambda p: d3qn.q_values(p, obs[None], agent_config)[0])(stacked_params)  # (M, A)
        return ensemble_argmax(q, change_margin, rule)

    return policy


# Episodes per seed that one call of an evaluation program plays: a longer evaluation plays in
# batches of this many, with one compiled program, progress between them and memory bounded by
# the batch. Episode i of a seed's stream is the same scenario in whichever batch it plays.
EPISODES_PER_CALL = 512


def in_batches(play, episodes: int, axis: int, progress=None) -> EpisodeOutcomes:
    """``episodes`` per seed played as ``play(capacity, first, count)`` calls (outcomes with
    the episode axis ``axis`` of length ``capacity``, the first ``count`` rows played), joined
    on that axis. ``progress(n)`` after each call: n, the episodes it played over all rows."""
    capacity = min(episodes, EPISODES_PER_CALL)
    parts = []
    for first in range(0, episodes, capacity):
        count = min(capacity, episodes - first)
        out = play(capacity, np.uint32(first), np.int32(count))
        if count < capacity:
            out = jax.tree.map(lambda x, c=count: jax.lax.slice_in_dim(x, 0, c, axis=axis), out)
        parts.append(out)
        if progress is not None:
            jax.block_until_ready(out)  # the bar counts episodes played, not dispatched
            progress(count * int(np.prod(out.success.shape[:axis])))
    if len(parts) == 1:
        return parts[0]
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs], axis=axis), *parts)


@functools.partial(jax.jit, static_argnames=("env", "agent_config", "capacity"))
def networks_program(env, env_params, agent_config, stacked_params, keys, margins, capacity, first, count):
    """One batch of ``evaluate_networks``: episodes first .. first + count - 1 of every
    network's stream, fields (M, capacity)."""

    def one(net_params, key, margin):
        policy = greedy_policy(net_params, agent_config, margin)
        return episode_outcomes(env, policy, key, env_params, capacity, first=first, count=count)

    return jax.vmap(one)(stacked_params, keys, margins)


def evaluate_networks(
    env: LaneChangeEnv,
    env_params: EnvParams,
    agent_config: d3qn.D3QNConfig,
    stacked_params,
    keys: jax.Array,
    episodes: int,
    change_margin: jax.Array | float = 0.0,
    progress=None,
) -> EpisodeOutcomes:
    """Greedy outcomes of M networks (params stacked on a leading axis), network i on
    ``keys[i]``'s scenarios: fields (M, episodes). One compiled program, shared by
    every call with the same env, network and batch size (``in_batches``); ``change_margin``
    (a scalar, or one per network) is traced, so a sweep over margins compiles once."""
    margins = jnp.broadcast_to(jnp.asarray(change_margin, jnp.float32), keys.shape[:1])

    play = functools.partial(networks_program, env, env_params, agent_config, stacked_params, keys, margins)
    return in_batches(play, episodes, axis=1, progress=progress)


def evaluate_policies(
    env: LaneChangeEnv,
    env_params: EnvParams,
    keys: jax.Array,
    episodes: int,
    names: tuple[str, ...] = (),
    teacher: ExpertParams | None = None,
    *,
    ensembles=None,
    agent_config: d3qn.D3QNConfig | None = None,
    change_margin: jax.Array | float = 0.0,
    rules: tuple[str, ...] = (),
    plan_config: PlannerConfig = PlannerConfig(),
    progress=None,
) -> EpisodeOutcomes:
    """Policies that each play every one of ``keys``' S scenario sets, one after another in
    one compiled program (the environment, most of the compile, is compiled once, not once
    per policy): fields (P, S, episodes).

    The P policies, in this order: the reference policies ``names`` (``policies.POLICIES``
    names, "planner" searching with ``plan_config``, or ``TEACHER`` for the noiseless rule-based
    driver with ``teacher``'s parameters, traced: a run's labelling expert, one program for any
    values); then, for each of the E ensembles in ``ensembles`` (network params stacked
    (E, M, ...): E methods' M seed networks, of ``agent_config``), each of ``rules``
    (``ensemble_argmax``) at ``change_margin``. With a method's seed networks and their own S
    keys, an ensemble plays exactly the scenarios its networks play in ``evaluate_networks``,
    pooled. In batches of one compiled program (``in_batches``), ``progress`` as there."""
    names, rules = tuple(names), tuple(rules)
    if TEACHER in names and teacher is None:
        raise ValueError(f"the {TEACHER!r} reference policy needs its ExpertParams (teacher=)")
    if rules and (ensembles is None or agent_config is None):
        raise ValueError("ensemble rules need the ensembles' stacked networks and their agent_config")
    if not names and not rules:
        raise ValueError("evaluate_policies needs reference policy names or ensembles to play")
    margin = jnp.asarray(change_margin, jnp.float32)

    play = functools.partial(
        policies_program, env, env_params, keys, names, teacher, ensembles, agent_config, margin, rules, plan_config
    )
    return in_batches(play, episodes, axis=2, progress=progress)


@functools.partial(jax.jit, static_argnames=("env", "names", "agent_config", "rules", "plan_config", "capacity"))
def policies_program(
    env,
    env_params,
    keys,
    names,
    teacher,
    ensembles,
    agent_config,
    change_margin,
    rules,
    plan_config,
    capacity,
    first,
    count,
):
    """One batch of ``evaluate_policies``: fields (P, S, capacity)."""
    num_ensembles = jax.tree.leaves(ensembles)[0].shape[0] if rules else 0
    references = [
        scripted_policy(env, teacher) if name == TEACHER else make_policy(name, env, plan_config) for name in names
    ]

    def reference_branch(policy):
        return lambda nets, key, obs, state, params: policy(key, obs, state, params)

    def ensemble_branch(rule):
        return lambda nets, *args: ensemble_policy(nets, agent_config, change_margin, rule)(*args)

    branches = [reference_branch(p) for p in references] + [ensemble_branch(rule) for rule in rules]
    plays = [(i, 0) for i in range(len(names))] + [
        (len(names) + r, e) for e in range(num_ensembles) for r in range(len(rules))
    ]

    def play(row):  # (branch, ensemble index)
        branch, e = row[0], row[1]
        nets = None if ensembles is None else jax.tree.map(lambda x: x[e], ensembles)

        def policy(key, obs, state, params):  # the branch is not batched: a branch, not a select
            return jax.lax.switch(branch, branches, nets, key, obs, state, params)

        play_one = lambda k: episode_outcomes(env, policy, k, env_params, capacity, first=first, count=count)
        return jax.vmap(play_one)(keys)

    return jax.lax.map(play, jnp.asarray(plays, jnp.int32))


def split_policies(outcomes: EpisodeOutcomes, names=(), methods=(), rules=()) -> tuple[dict, dict]:
    """``evaluate_policies``' (P, ...) outcomes by policy, in the order it plays them:
    ``{name: outcomes}`` of the reference policies ``names``, and ``{method: {rule:
    outcomes}}`` of the ensembles, one per method of ``methods``."""
    take = lambda i: jax.tree.map(lambda x: x[i], outcomes)
    references = {name: take(i) for i, name in enumerate(names)}
    ensembles = {
        method: {rule: take(len(names) + e * len(rules) + r) for r, rule in enumerate(rules)}
        for e, method in enumerate(methods)
    }
    return references, ensembles


def seed_ensembles(stacked_params, members, methods) -> tuple[object, list[int]]:
    """Each of ``methods``' seed networks as one ensemble: the params stacked (E, M, ...) for
    ``evaluate_policies``, and the M seeds. The methods must share their seeds, in order (a
    sweep's members: every method on every seed)."""
    rows, seeds = [], None
    for method in methods:
        idx = [i for i, (m, _) in enumerate(members) if m == method]
        own = [members[i][1] for i in idx]
        if not idx or (seeds is not None and own != seeds):
            raise ValueError(f"seed ensembles need every method on the same seeds: {method!r} has {own}, not {seeds}")
        seeds = own
        rows.append(idx)
    rows = np.asarray(rows)
    return jax.tree.map(lambda x: jnp.asarray(x)[rows], stacked_params), seeds


def summarize(outcomes: EpisodeOutcomes, seeds: list[int], seed_ci: bool = True) -> dict:
    """Rates pooled over seeds (with 95 % Wilson intervals) and per seed, with their range
    over seeds; fields (S, E). With ``seed_ci`` also the success and collision rates' seed
    bootstrap intervals (``stats.seed_interval``); an ensemble, one policy, has none."""
    o = jax.tree.map(np.asarray, outcomes)
    n = int(o.success.size)

    def rate(flags):
        k = int(flags.sum())
        lo, hi = wilson(k, n)
        return k / n, [lo, hi]

    success, success_ci = rate(o.success)
    collision, collision_ci = rate(o.collision)
    failure, _ = rate(o.failure)
    truncated, _ = rate(o.truncated)
    speed = o.traffic_speed.ravel()
    per_seed = {
        str(s): {
            "success_rate": float(o.success[i].mean()),
            "collision_rate": float(o.collision[i].mean()),
            "return_mean": float(o.episode_return[i].mean()),
        }
        for i, s in enumerate(seeds)
    }
    seed_success = np.array([v["success_rate"] for v in per_seed.values()])
    seed_collision = np.array([v["collision_rate"] for v in per_seed.values()])
    seed_cis = {}
    if seed_ci:
        seed_cis = {
            "success_ci_seeds": list(seed_interval(o.success)),
            "collision_ci_seeds": list(seed_interval(o.collision)),
        }
    return {
        "episodes": n,
        "seeds": list(seeds),
        "success_rate": success,
        "success_ci95": success_ci,
        "collision_rate": collision,
        "collision_ci95": collision_ci,
        **seed_cis,
        "failure_rate": failure,
        "truncated_rate": truncated,
        "success_rate_seed_std": float(seed_success.std(ddof=1)) if len(seeds) > 1 else 0.0,
        "success_rate_seed_range": [float(seed_success.min()), float(seed_success.max())],
        "collision_rate_seed_range": [float(seed_collision.min()), float(seed_collision.max())],
        "traffic_speed_mean": float(speed.mean()),
        "traffic_speed_std": float(speed.std()),
        "return_mean": float(o.episode_return.mean()),
        "length_mean": float(o.length.mean()),
        "lateral_mean": float(o.lateral_position.mean()),
        **driving(o),
        "per_seed": per_seed,
    }


def driving(o: EpisodeOutcomes) -> dict:
    """How the ego drives, over all decisions of all episodes: its speed after a decision (mean,
    and the 5th percentile to within half a SPEED_BIN: the middle of its histogram bin), the share
    of decisions it is slower than the traffic's minimum desired speed, and decisions per episode."""
    decisions = max(int(o.length.sum()), 1)
    hist = np.asarray(o.ego_speed_hist).reshape(-1, o.ego_speed_hist.shape[-1]).sum(axis=0)
    p5_bin = int(np.searchsorted(np.cumsum(hist), 0.05 * hist.sum()))
    return {
        "ego_speed_mean": float((o.ego_speed * o.length).sum() / decisions),
        "ego_speed_p5": (p5_bin + 0.5) * SPEED_BIN,
        "ego_slow_share": float(o.ego_slow.sum() / decisions),
        "decisions_per_episode": float(o.length.mean()),
    }


def stack_keys(eval_seed: int, seeds: list[int]) -> jax.Array:
    return jnp.stack([eval_key(eval_seed, s) for s in seeds])
