"""Property tests (hypothesis): simulator invariants over randomly drawn scenarios.

Each property jits one program with the scenario numbers traced, so hypothesis's
examples run without recompiling."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import clear_traffic, jit_long_running
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxlc import actions
from jaxlc.sim.idm import IDMParams, idm_acceleration
from jaxlc.sim.params import KMH

SETTINGS = settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
# The slow tier draws many more scenarios through the same compiled programs.
MANY = settings(SETTINGS, max_examples=96)
FLOAT = {"allow_nan": False, "allow_infinity": False, "width": 32}


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    speed=st.floats(0.0, 30.0, **FLOAT),
    desired=st.floats(1.0, 30.0, **FLOAT),
    gap=st.floats(-5.0, 300.0, **FLOAT),
    closing=st.floats(-20.0, 20.0, **FLOAT),
    a=st.floats(0.5, 3.0, **FLOAT),
    b=st.floats(1.0, 4.0, **FLOAT),
    headway=st.floats(0.5, 2.5, **FLOAT),
    s0=st.floats(0.5, 4.0, **FLOAT),
    delta=st.sampled_from([2.0, 4.0]),
)
def test_idm_stays_within_its_acceleration_limits(speed, desired, gap, closing, a, b, headway, s0, delta):
    p = IDMParams.default(max_accel=a, comfort_decel=b, time_headway=headway, min_gap=s0, delta=delta, max_decel=8.0)
    acc = float(_idm(jnp.float32(speed), jnp.float32(desired), jnp.float32(gap), jnp.float32(closing), p))
    assert np.isfinite(acc)
    assert -8.0 - 1e-4 <= acc <= a + 1e-4


_idm = jax.jit(idm_acceleration)


def _scenario(params, speed_min_kmh, speed_span_kmh, headway, max_accel, politeness):
    return params.replace(
        traffic_speed_min=jnp.float32(speed_min_kmh * KMH),
        traffic_speed_max=jnp.float32((speed_min_kmh + speed_span_kmh) * KMH),
        traffic_idm=params.traffic_idm.replace(time_headway=jnp.float32(headway), max_accel=jnp.float32(max_accel)),
        mobil_politeness=jnp.float32(politeness),
        max_steps=jnp.int32(10_000),
    )


def _traffic_rollout(env, steps=150, n=16):
    def one(key, p):
        _, state = env.reset(key, p)
        v = state.vehicles  # park the ego far behind at a standstill: traffic alone on the road
        state = state.replace(
            vehicles=v.replace(
                x=v.x.at[0].set(-5e3), speed=v.speed.at[0].set(0.0), desired_speed=v.desired_speed.at[0].set(0.0)
            )
        )

        def body(state, _):
            _, nxt, _, _, _, info = env.step_env(key, state, jnp.int32(actions.MAINTAIN), p)
            v, u = nxt.vehicles, state.vehicles
            accel = (v.speed[1:] - u.speed[1:]) / env.config.decision_period
            stats = (
                info["traffic_collision"],
                jnp.min(v.y[1:]),
                jnp.max(v.y[1:]),
                jnp.min(v.speed[1:]),
                jnp.max(v.speed[1:] - v.desired_speed[1:]),
                jnp.max(accel),
            )
            return nxt, stats

        return jax.lax.scan(body, state, None, length=steps)[1]

    return jit_long_running(lambda key, p: jax.vmap(one, in_axes=(0, None))(jax.random.split(key, n), p))


_ROLLOUTS = {}


TRAFFIC_SCENARIOS = {
    "seed": st.integers(0, 2**31 - 1),
    "speed_min": st.floats(15.0, 40.0),
    "speed_span": st.floats(5.0, 40.0),
    "headway": st.floats(1.2, 2.0),
    "max_accel": st.floats(1.0, 2.0),
    "politeness": st.floats(0.0, 0.5),
}


def traffic_alone_stays_safe_on_the_road_and_within_speed_bounds(
    env, params, seed, speed_min, speed_span, headway, max_accel, politeness
):
    p = _scenario(params, speed_min, speed_span, headway, max_accel, politeness)
    p.validate(env.config)
    run = _ROLLOUTS.setdefault("traffic", _traffic_rollout(env))
    collided, y_min, y_max, v_min, over, accel = jax.tree.map(np.asarray, run(jax.random.key(seed), p))
    assert not collided.any(), "two surrounding vehicles overlapped"
    road_edge = (env.config.num_lanes - 1) * float(params.lane_width)
    assert y_min.min() >= -1e-4 and y_max.max() <= road_edge + 1e-4  # lane centres stay within the road
    assert v_min.min() >= 0.0  # nobody reverses
    assert over.max() <= 1e-3  # nobody drives faster than its desired speed
    assert accel.max() <= max_accel + 1e-3  # IDM's maximum acceleration holds in the integrated motion


test_traffic_alone_stays_safe_on_the_road_and_within_speed_bounds = SETTINGS(
    given(**TRAFFIC_SCENARIOS)(traffic_alone_stays_safe_on_the_road_and_within_speed_bounds)
)
test_traffic_alone_stays_safe_many_scenarios = pytest.mark.slow(
    MANY(given(**TRAFFIC_SCENARIOS)(traffic_alone_stays_safe_on_the_road_and_within_speed_bounds))
)


def _lane_change_rollout(env, decisions=16):
    def run(key, p):
        _, state = env.reset(key, p)
        state = clear_traffic(state)

        def body(state, t):
            action = jnp.where(t == 0, actions.LANE_RIGHT, actions.MAINTAIN).astype(jnp.int32)
            _, nxt, _, _, _, info = env.step_env(key, state, action, p)
            return nxt, (info["lateral_position"], nxt.vehicles.changing[0])

        return jax.lax.scan(body, state, jnp.arange(decisions))[1]

    return jax.jit(run)


LANE_CHANGES = {"seed": st.integers(0, 2**31 - 1), "duration": st.floats(4.0, 7.0), "speed_kmh": st.floats(20.0, 50.0)}


def ego_lateral_position_moves_monotonically_during_a_lane_change(env, params, seed, duration, speed_kmh):
    p = params.replace(ego_lane_change_duration=jnp.float32(duration), ego_initial_speed=jnp.float32(speed_kmh * KMH))
    p.validate(env.config)
    run = _ROLLOUTS.setdefault("lane_change", _lane_change_rollout(env))
    y, changing = jax.tree.map(np.asarray, run(jax.random.key(seed), p))
    assert changing[0] and not changing[-1]  # the change started and finished within 8 s
    steps = np.diff(np.concatenate([[0.0], y]))
    assert steps.min() >= -1e-3, f"the ego moved back toward the left by {-steps.min():.4f} m"
    assert abs(y[-1] - float(params.lane_width)) < 0.05  # it ends on the next lane's centre


test_ego_lateral_position_moves_monotonically_during_a_lane_change = SETTINGS(
    given(**LANE_CHANGES)(ego_lateral_position_moves_monotonically_during_a_lane_change)
)
test_ego_lateral_position_moves_monotonically_many_scenarios = pytest.mark.slow(
    MANY(given(**LANE_CHANGES)(ego_lateral_position_moves_monotonically_during_a_lane_change))
)
