"""The planning demonstrator, and the paper's task it is built for: the ego's target speed
within 20-50 km/h, success only within the goal distance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import clear_traffic, jit_long_running, place_vehicle
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxlc import actions
from jaxlc.demos.expert import ExpertParams
from jaxlc.demos.planner import PlannerConfig, acceptable_gap, planner_action, toward
from jaxlc.evaluation.policies import make_policy
from jaxlc.evaluation.rollout import episode_outcomes
from jaxlc.sim.params import KMH, EnvParams

EXPERT = ExpertParams.default(watch_far_lane=True)


def test_the_default_task_is_the_papers_speed_range(params):
    assert float(params.ego_speed_min) == pytest.approx(20 * KMH)
    assert float(params.ego_speed_max) == pytest.approx(50 * KMH)


def test_the_target_speed_never_leaves_20_to_50_kmh(env, params):
    """Random decisions, mostly accelerate or brake, for 60 decisions in 32 environments."""
    keys = jax.random.split(jax.random.key(3), 32)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

    def body(state, k):
        a = jax.random.choice(k, jnp.asarray([actions.ACCELERATE, actions.BRAKE, actions.MAINTAIN]), (32,))
        _, state, _, _, _, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k, 32), state, a, params)
        return state, info["target_speed"]

    _, target = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.key(4), 60)))(state)
    target = np.asarray(target)
    assert target.min() >= 20 * KMH - 1e-4 and target.max() <= 50 * KMH + 1e-4
    assert target.min() < 21 * KMH and target.max() > 49 * KMH  # both bounds were reached


def test_no_success_is_counted_past_the_goal_distance(env, params):
    """The ego finishing its last lane change in the shoulder lane: success just before
    the goal distance, failure when that decision crosses it."""
    _, state = env.reset(jax.random.key(0), params)
    state = clear_traffic(state)
    shoulder = 3 * float(params.lane_width)
    v = state.vehicles
    speed = float(v.speed[0])
    finishing = v.replace(
        y=v.y.at[0].set(shoulder),
        lane=v.lane.at[0].set(3),
        target_lane=v.target_lane.at[0].set(3),
        lateral_speed=v.lateral_speed.at[0].set(0.0),
    )
    travel = speed * 0.5  # metres of one decision
    for start, success in ((240.0 - 3 * travel, True), (240.0 - 0.5 * travel, False)):
        at = state.replace(vehicles=finishing.replace(x=finishing.x.at[0].set(start)))
        _, _, _, terminated, _, info = env.step_env(jax.random.key(1), at, actions.MAINTAIN, params)
        assert bool(terminated)
        assert bool(info["success"]) is success and bool(info["failure"]) is not success
        assert (float(info["distance"]) < 240.0) is success


def test_toward_steps_the_target_speed_to_a_goal():
    step = jnp.float32(2 * KMH)
    assert int(toward(jnp.float32(6.0), jnp.float32(8.0), step)) == actions.ACCELERATE
    assert int(toward(jnp.float32(8.0), jnp.float32(6.0), step)) == actions.BRAKE
    assert int(toward(jnp.float32(6.0), jnp.float32(6.2), step)) == actions.MAINTAIN


@pytest.fixture(scope="module")
def plan():
    return jax.jit(lambda s, e: planner_action(s, expert=e))


def test_the_planner_changes_lanes_on_an_empty_road_after_looking(env, params, plan):
    _, state = env.reset(jax.random.key(5), params)
    state = clear_traffic(state)
    looking = ExpertParams.default(observe_steps=1)
    assert not bool(acceptable_gap(state, env.config, looking))
    assert int(plan(state, looking)) != actions.LANE_RIGHT
    later = state.replace(step=jnp.asarray(1, jnp.int32))
    assert int(plan(later, looking)) == actions.LANE_RIGHT


def test_the_planner_waits_for_a_car_alongside_and_finds_a_gap(env, params, plan):
    """A car alongside in the target lane at the ego's speed blocks the change; the planner
    changes its speed to open a gap instead (accelerate or brake, not maintain)."""
    _, state = env.reset(jax.random.key(5), params)
    state = clear_traffic(state).replace(step=jnp.asarray(3, jnp.int32))
    speed = float(state.vehicles.speed[0])
    blocked = place_vehicle(state, 1, x=1.0, lane=1, speed=speed)
    assert not bool(acceptable_gap(blocked, env.config, EXPERT))
    assert int(plan(blocked, EXPERT)) in (actions.ACCELERATE, actions.BRAKE)


def test_the_planner_is_vmappable(env, params):
    keys = jax.random.split(jax.random.key(2), 4)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    decided = jax.jit(jax.vmap(lambda s: planner_action(s, env.config, EXPERT, PlannerConfig(num_speeds=3))))(states)
    assert decided.shape == (4,) and decided.dtype == jnp.int32
    assert np.all((np.asarray(decided) >= 0) & (np.asarray(decided) < actions.NUM_ACTIONS))


@pytest.fixture(scope="module")
def play(env):
    """Both demonstrators, 16 episodes each on scenarios a test draws (traced, one compile)."""

    def compiled(name):
        policy = make_policy(name, env)
        return jit_long_running(lambda k, p: episode_outcomes(env, policy, k, p, 16))

    runs = {name: compiled(name) for name in ("planner", "expert_far_lane")}
    return lambda name, key, p: jax.tree.map(np.asarray, runs[name](key, p))


@pytest.mark.slow
def test_the_planner_reaches_the_shoulder_lane_safely(play, params):
    """On the default task; the tests' 6 demonstrations (test_demo_files) are the fast tier's."""
    outs = [play("planner", jax.random.key(seed), params) for seed in range(4)]
    success = np.concatenate([o.success for o in outs])
    assert not any(o.collision.any() for o in outs)
    assert success.mean() >= 0.9  # 1002 test episodes: docs/results.md


@pytest.mark.slow
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**20),
    slowest=st.floats(20.0, 35.0),
    spread=st.floats(0.0, 15.0),
    headway=st.floats(1.0, 2.0),
)
def test_both_demonstrators_never_collide_in_the_papers_speed_range(play, seed, slowest, spread, headway):
    """Traffic desired speeds drawn within 20-50 km/h, the traffic's IDM headway varied. Their
    success is not asserted: platoons at the ego's lowest speed leave no gap to drop back into."""
    p = EnvParams.default(traffic_speed_min=slowest * KMH, traffic_speed_max=(slowest + spread) * KMH)
    p = p.replace(traffic_idm=p.traffic_idm.replace(time_headway=jnp.float32(headway)))
    key = jax.random.key(seed)
    planner, rule = play("planner", key, p), play("expert_far_lane", key, p)
    assert not planner.collision.any() and not rule.collision.any()
    assert not planner.traffic_collision.any()


def test_a_bad_search_is_refused_by_field():
    with pytest.raises(ValueError, match="PlannerConfig.horizon"):
        PlannerConfig(horizon=0).validate()
    with pytest.raises(ValueError, match="PlannerConfig.ahead_checks"):
        PlannerConfig(ahead_checks=(0, 6)).validate()


def test_the_planner_baseline_searches_with_the_runs_planner_section(env, monkeypatch):
    """The "planner" reference policy is the run's demonstrator: make_policy hands it the
    search, and a run's reference evaluation passes its [planner] (no compile: both traced
    pieces are stand-ins)."""
    from jaxlc.config import load_config
    from jaxlc.evaluation import heldout, policies
    from jaxlc.evaluation.rollout import EpisodeOutcomes
    from jaxlc.harness import results

    searched = []
    monkeypatch.setattr(policies, "planning_policy", lambda env, expert, plan: searched.append(plan))
    make_policy("planner", env, PlannerConfig(horizon=3))
    assert searched == [PlannerConfig(horizon=3)]

    cfg = load_config("smoke", ["planner.horizon=7"])
    passed = []

    def evaluate_policies(env, env_params, keys, episodes, names, plan_config):
        passed.append((names, plan_config))
        flags = np.zeros((1, 1, episodes), bool)
        return EpisodeOutcomes(*([flags] * 4), *([np.zeros((1, 1, episodes))] * 8))

    monkeypatch.setattr(heldout, "evaluate_policies", evaluate_policies)
    results.evaluate_reference("planner", cfg, 4, 9_000_000)
    assert passed == [(("planner",), PlannerConfig(horizon=7))]
