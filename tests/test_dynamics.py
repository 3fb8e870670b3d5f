"""Ego commands, lane-change trajectories, collisions and TTC."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import clear_traffic, place_vehicle

from jaxlc import EnvConfig, LaneChangeEnv, actions
from jaxlc.sim.params import KMH
from jaxlc.sim.ttc import ttc_front_rear


@pytest.fixture(scope="module")
def fine_env():
    """One 0.02 s substep per decision, so a rollout records the whole trajectory."""
    return LaneChangeEnv(EnvConfig(substeps=1))


def trajectory(env, params, state, first_action, num_steps):
    def body(state, a):
        _, state, _r, te, _tr, info = env.step_env(jax.random.key(0), state, a, params)
        return state, (info["lateral_position"], info["ego_lateral_speed"], state.vehicles.lane[0], te)

    acts = jnp.zeros(num_steps, jnp.int32).at[0].set(first_action)
    return jax.lax.scan(body, state, acts)


@pytest.fixture(scope="module")
def fine_trajectory(fine_env):
    return jax.jit(lambda p, s, a: trajectory(fine_env, p, s, a, 400))


def test_lane_change_reaches_next_centre_in_time_with_bounded_lateral_speed(fine_env, fine_trajectory):
    p = fine_env.default_params.replace(max_steps=jnp.int32(1000))
    _, state = fine_env.reset(jax.random.key(0), p)
    _, (y, vy, lane, done) = fine_trajectory(p, clear_traffic(state), actions.LANE_RIGHT)
    y, vy, lane = map(np.asarray, (y, vy, lane))
    duration_steps = round(5.5 / 0.02)
    assert not np.any(np.asarray(done))
    assert abs(y[duration_steps - 1] - 3.5) < 0.05  # at the centre of lane 1 when the change ends
    assert np.max(np.abs(y[duration_steps:] - 3.5)) < 0.05  # and stays there
    assert np.max(np.abs(vy)) < 1.3  # the paper's Fig. 4 bound
    assert np.max(np.abs(vy)) > 1.0  # (a real lane change, not a crawl)
    assert np.all(np.diff(y[:duration_steps]) > -1e-4)  # monotone toward the target lane
    assert lane[duration_steps - 2] == 0 and lane[duration_steps] == 1


def test_left_in_lane_0_is_ignored(env, params, reset, step_env):
    _, state = reset(jax.random.key(1), params)
    state = clear_traffic(state)
    _, after, *_ = step_env(jax.random.key(0), state, actions.LANE_LEFT, params)
    v = after.vehicles
    assert int(v.lane[0]) == 0 and int(v.target_lane[0]) == 0
    assert abs(float(v.y[0])) < 1e-4
    assert float(v.desired_speed[0]) == float(state.vehicles.desired_speed[0])


def test_right_in_shoulder_lane_is_ignored(env, params, reset, step_env):
    _, state = reset(jax.random.key(2), params)
    state = clear_traffic(state)
    v = state.vehicles
    shoulder = v.replace(y=v.y.at[0].set(10.5), lane=v.lane.at[0].set(3), target_lane=v.target_lane.at[0].set(3))
    state = state.replace(vehicles=shoulder, ego_lane_index=jnp.int32(3))
    _, after, reward, *_ = step_env(jax.random.key(0), state, actions.LANE_RIGHT, params)
    assert int(after.vehicles.target_lane[0]) == 3 and abs(float(after.vehicles.y[0]) - 10.5) < 1e-4
    assert float(reward) == 0.0  # no lane gained, nobody near


def test_lane_change_command_during_a_change_is_ignored(env, params, reset, step_env):
    _, state = reset(jax.random.key(3), params)
    state = clear_traffic(state)
    _, state, *_ = step_env(jax.random.key(0), state, actions.LANE_RIGHT, params)
    elapsed = float(state.vehicles.lane_change_elapsed[0])
    _, state, *_ = step_env(jax.random.key(0), state, actions.LANE_LEFT, params)
    assert int(state.vehicles.target_lane[0]) == 1
    assert float(state.vehicles.lane_change_elapsed[0]) == pytest.approx(elapsed + 0.5, abs=1e-4)
    _, state, *_ = step_env(jax.random.key(0), state, actions.LANE_RIGHT, params)
    assert int(state.vehicles.target_lane[0]) == 1


def test_accelerate_and_brake_step_the_target_speed_within_bounds(env, params, reset, step_env):
    _, state = reset(jax.random.key(4), params)
    state = clear_traffic(state)
    start = float(state.vehicles.desired_speed[0])
    _, s1, *_ = step_env(jax.random.key(0), state, actions.ACCELERATE, params)
    assert float(s1.vehicles.desired_speed[0]) == pytest.approx(start + 2 * KMH, abs=1e-5)
    _, s2, *_ = step_env(jax.random.key(0), s1, actions.BRAKE, params)
    _, s2, *_ = step_env(jax.random.key(0), s2, actions.BRAKE, params)
    assert float(s2.vehicles.desired_speed[0]) == pytest.approx(start - 2 * KMH, abs=1e-5)
    v = state.vehicles
    at_max = state.replace(vehicles=v.replace(desired_speed=v.desired_speed.at[0].set(params.ego_speed_max)))
    _, s3, *_ = step_env(jax.random.key(0), at_max, actions.ACCELERATE, params)
    assert float(s3.vehicles.desired_speed[0]) == pytest.approx(float(params.ego_speed_max))


def test_cutting_into_an_occupied_lane_collides(env, params, reset, step_env):
    _, state = reset(jax.random.key(5), params)
    speed = float(state.vehicles.speed[0])
    state = place_vehicle(clear_traffic(state), 1, x=0.5, lane=1, speed=speed)  # alongside, lane 1
    total, collided = 0.0, False
    for i in range(12):
        _, state, reward, terminated, _, info = step_env(jax.random.key(i), state, actions.LANE_RIGHT, params)
        total += float(reward)
        if bool(info["collision"]):
            collided = True
            assert bool(terminated)
            break
    assert collided
    assert total <= float(params.reward_collision)  # the penalty dominates the episode


def test_waiting_for_the_gap_does_not_collide(env, params, reset, step_env):
    _, state = reset(jax.random.key(5), params)
    state = place_vehicle(clear_traffic(state), 1, x=60.0, lane=1, speed=float(state.vehicles.speed[0]))
    for i in range(12):
        _, state, _, _terminated, _, info = step_env(jax.random.key(i), state, actions.LANE_RIGHT, params)
        assert not bool(info["collision"])


def test_ttc_front_rear(env, params, reset):
    _, state = reset(jax.random.key(6), params)
    state = clear_traffic(state)
    ego_speed = float(state.vehicles.speed[0])
    cfg = env.config
    # Slower vehicle 24.5 m ahead in the ego's lane: TTC = (24.5 - 4.5) / (v_ego - 5).
    s = place_vehicle(state, 1, x=24.5, lane=0, speed=5.0)
    front, rear = ttc_front_rear(s.vehicles, params, cfg)
    assert float(front) == pytest.approx(20.0 / (ego_speed - 5.0), rel=1e-5)
    assert np.isinf(float(rear))
    # Faster vehicle ahead (not closing): infinite. Faster one behind: finite.
    s = place_vehicle(
        place_vehicle(state, 1, x=24.5, lane=0, speed=ego_speed + 3), 2, x=-14.5, lane=0, speed=ego_speed + 2
    )
    front, rear = ttc_front_rear(s.vehicles, params, cfg)
    assert np.isinf(float(front)) and float(rear) == pytest.approx(10.0 / 2.0, rel=1e-4)
    # A slower vehicle in lane 1 counts only while the ego changes into lane 1.
    s = place_vehicle(state, 1, x=24.5, lane=1, speed=5.0)
    assert np.isinf(float(ttc_front_rear(s.vehicles, params, cfg)[0]))
    v = s.vehicles
    changing = s.vehicles.replace(
        target_lane=v.target_lane.at[0].set(1), lane_change_elapsed=v.lane_change_elapsed.at[0].set(0.0)
    )
    assert float(ttc_front_rear(changing, params, cfg)[0]) == pytest.approx(20.0 / (ego_speed - 5.0), rel=1e-5)
