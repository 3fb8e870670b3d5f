"""Generate demonstrations in bulk: the expert drives many vmapped episodes at once."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxlc.demos.expert import DEFAULTS, ExpertParams, expert_action
from jaxlc.demos.format import DemoSet, Episode, make_metadata
from jaxlc.demos.planner import PlannerConfig, planner_action
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvParams


def demonstrator_action(state, config, expert: ExpertParams, planner: PlannerConfig | None, key=None):
    """The demonstrator's decision: the planner's (``jaxlc.demos.planner``) with a
    ``PlannerConfig``, the scripted rule's (``jaxlc.demos.expert``) with None."""
    if planner is None:
        return expert_action(state, config, expert, key)
    return planner_action(state, config, expert, planner, key=key)


@functools.partial(jax.jit, static_argnames=("env", "planner", "stochastic", "num", "steps"))
def record_chunk(
    key: jax.Array,
    params: EnvParams,
    expert: ExpertParams,
    env: LaneChangeEnv,
    planner: PlannerConfig | None,
    stochastic: bool,
    num: int,
    steps: int,
):
    """One episode per env for ``steps`` decisions (finished envs frozen), on device.

    Returns the first frames (num, H, W), per step (steps, num, ...) frames, actions,
    rewards, terminated, truncated, live flags, and per-env success / collision. The env
    and expert parameters are arguments, not constants folded into the program; module-level,
    so every call of one shape shares the compiled program.
    """
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(k_reset, num), params)
    act = jax.vmap(lambda s, k: demonstrator_action(s, env.config, expert, planner, k if stochastic else None))
    step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))

    def body(carry, k):
        state, done = carry
        action = act(state, jax.random.split(k, num))
        obs, nxt, reward, terminated, truncated, info = step(jax.random.split(k, num), state, action, params)
        live = ~done
        keep = lambda n, o: jnp.where(live.reshape((-1,) + (1,) * (n.ndim - 1)), n, o)
        state = jax.tree.map(keep, nxt, state)
        record = (obs[..., -1], action, reward, terminated, truncated, live, info["success"], info["collision"])
        return (state, done | terminated | truncated), record

    (_, done), rec = jax.lax.scan(body, (state, jnp.zeros(num, bool)), jax.random.split(k_run, steps))
    return obs[..., 0], rec, done


def generate_demos(
    env: LaneChangeEnv,
    params: EnvParams,
    key: jax.Array,
    num_episodes: int,
    expert: ExpertParams | None = None,
    human_like: bool = False,
    observe_steps: int = 0,
    watch_far_lane: bool = False,
    planner: PlannerConfig | None = None,
    chunk_size: int = 256,
    progress=None,
) -> DemoSet:
    """``num_episodes`` expert episodes as a DemoSet (source "expert").

    Episodes are run ``chunk_size`` at a time in one compiled program each; every
    episode ends within ``params.max_steps`` decisions, so nothing is cut short.
    ``expert`` defaults to ``ExpertParams.default`` (``human_like``: ``.human_like``) with ``observe_steps`` and ``watch_far_lane``
    (``human_like`` then only names it in the notes); it plans with the simulator where a
    ``planner`` is given (``demonstrator_action``). An expert with hesitation or speed
    noise gets its random key; a noiseless one none, so its demos stay as they were.
    ``progress`` (optional) is called with the number of episodes done so far.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    if expert is None:
        preset = ExpertParams.human_like if human_like else ExpertParams.default
        expert = preset(observe_steps=observe_steps, watch_far_lane=watch_far_lane)
    hesitation, speed_noise = float(expert.hesitation), float(expert.speed_noise)
    stochastic = hesitation > 0 or speed_noise > 0
    steps = int(params.max_steps)
    chunk = min(chunk_size, num_episodes)
    episodes: list[Episode] = []
    for k in jax.random.split(key, -(-num_episodes // chunk)):  # one program: the last chunk is padded, trimmed
        first, (frames, act, rew, term, trunc, live, succ, coll), done = jax.tree.map(
            np.asarray, record_chunk(k, params, expert, env, planner, stochastic, chunk, steps)
        )
        if not done.all():
            raise RuntimeError("an episode outlived params.max_steps decisions; this is a bug")
        for e in range(min(chunk, num_episodes - len(episodes))):
            n = int(live[:, e].sum())
            episodes.append(
                Episode(
                    frames=np.concatenate([first[e][None], frames[:n, e]]),
                    actions=act[:n, e],
                    rewards=rew[:n, e],
                    terminated=term[:n, e],
                    truncated=trunc[:n, e],
                    success=bool(succ[n - 1, e]),
                    collision=bool(coll[n - 1, e]),
                )
            )
        if progress is not None:
            progress(len(episodes))
    notes = "human-like expert" if human_like else "expert"
    if planner is not None:
        notes += f" planning {2 * planner.num_speeds} plans over {planner.horizon} decisions"
    if stochastic and not human_like:
        notes += f", hesitation {hesitation:g}, speed noise {speed_noise:g}"
    if int(expert.observe_steps) > 0:
        notes += f", no lane change in an episode's first {int(expert.observe_steps)} decisions"
    if float(expert.watch_far_lane) > 0:
        notes += ", gaps checked against the lane beyond the target lane too"
    cruise_time, deadline_margin = float(expert.cruise_time), float(expert.deadline_margin)
    if planner is None and (cruise_time, deadline_margin) != (DEFAULTS["cruise_time"], DEFAULTS["deadline_margin"]):
        notes += f", cruising at most goal_distance / {cruise_time:g} s, {deadline_margin:g} m kept before the goal"
    return DemoSet.from_episodes(episodes, make_metadata(env.config, params, "expert", notes=notes))
