"""Reference policies with one signature: ``policy(key, obs, state, params) -> action``.

They may read the privileged simulator state as well as the observation, and are
jittable and vmappable. ``make_policy(name, env)`` builds one by name (the expert needs
the env's static config); they serve as baselines, demonstrators and viewer drivers.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxlc import actions
from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.demos.planner import PlannerConfig, PlannerParams, planner_action
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EnvState

Policy = Callable[[jax.Array, jax.Array, EnvState, EnvParams], jax.Array]


def maintain_policy(key, obs, state, params):
    """Never changes anything: drives on in lane 0 and always fails."""
    del key, obs, params
    return jnp.full(state.step.shape, actions.MAINTAIN, jnp.int32)


def random_policy(key, obs, state, params):
    """Uniform over the five decisions."""
    del obs, params
    return jax.random.randint(key, state.step.shape, 0, actions.NUM_ACTIONS, dtype=jnp.int32)


def always_right_policy(key, obs, state, params):
    """Commands a right lane change at every decision: the careless driver."""
    del key, obs, params
    return jnp.full(state.step.shape, actions.LANE_RIGHT, jnp.int32)


def expert_policy(
    env: LaneChangeEnv, human_like: bool = False, watch_far_lane: bool = False, reads_intent: bool = True
) -> Policy:
    """The rule-based expert of ``jaxlc.demos.expert`` as a policy."""
    preset = ExpertParams.human_like if human_like else ExpertParams.default
    return scripted_policy(env, preset(watch_far_lane=watch_far_lane, reads_intent=reads_intent), human_like)


def scripted_policy(env: LaneChangeEnv, expert: ExpertParams, noisy: bool = False) -> Policy:
    """The rule-based driver with ``expert``'s parameters (traced: one program for any
    values); ``noisy`` passes it the key that hesitation and speed noise draw from."""

    def policy(key, obs, state, params):
        del obs, params
        return expert_action(state, env.config, expert, key if noisy else None)

    return policy


def planning_policy(
    env: LaneChangeEnv,
    expert: ExpertParams,
    plan_config: PlannerConfig = PlannerConfig(),
    planner: PlannerParams | None = None,
) -> Policy:
    """The demonstrator that plans with the simulator (``jaxlc.demos.planner``), noiseless."""

    def policy(key, obs, state, params):
        del key, obs, params
        return planner_action(state, env.config, expert, plan_config, planner)

    return policy


# Each built from the env and the demonstrator's search (the run's [planner], which only
# "planner" reads), so that the "planner" baseline is the run's own demonstrator, noiseless.
POLICIES: dict[str, Callable[[LaneChangeEnv, PlannerConfig], Policy]] = {
    "maintain": lambda env, plan: maintain_policy,
    "random": lambda env, plan: random_policy,
    "right": lambda env, plan: always_right_policy,
    "expert": lambda env, plan: expert_policy(env),
    "human_like": lambda env, plan: expert_policy(env, human_like=True),
    # The planning demonstrator (demos.plan), leaving a gap to the lane beyond its target lane.
    "planner": lambda env, plan: planning_policy(env, ExpertParams.default(watch_far_lane=True), plan),
    # The expert that also leaves a gap to the lane beyond its target lane (demos.watch_far_lane),
    # and, as diagnostics, both without reading the traffic's lane reservations (the image's view).
    "expert_far_lane": lambda env, plan: expert_policy(env, watch_far_lane=True),
    "expert_no_intent": lambda env, plan: expert_policy(env, reads_intent=False),
    "expert_far_lane_no_intent": lambda env, plan: expert_policy(env, watch_far_lane=True, reads_intent=False),
}


# The baseline that is a run's own labelling expert (``Config.teacher_params``: the noiseless
# demonstrator with [teacher]'s gaps), built from the run's config rather than by name.
TEACHER = "teacher"


def make_policy(name: str, env: LaneChangeEnv, plan_config: PlannerConfig = PlannerConfig()) -> Policy:
    """The reference policy ``name``; "planner" searches with ``plan_config``."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; expected one of {sorted(POLICIES)}")
    return POLICIES[name](env, plan_config)
