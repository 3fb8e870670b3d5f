"""Traffic alone never collides; spawned scenes satisfy the scenario's rules."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import jit_long_running

from jaxlc.sim.params import KMH
from jaxlc.sim.scenario import spawn_vehicles


def park_ego(state):
    """The ego far behind at a standstill: traffic alone on the road."""
    v = state.vehicles
    return state.replace(
        vehicles=v.replace(
            x=v.x.at[0].set(-5e3), speed=v.speed.at[0].set(0.0), desired_speed=v.desired_speed.at[0].set(0.0)
        )
    )


@pytest.mark.parametrize("n", [48, pytest.param(256, marks=pytest.mark.slow)])
def test_traffic_alone_never_collides_over_600_steps(env, params, n):
    p = params.replace(max_steps=jnp.int32(10_000))
    steps = 600

    def run(key):
        _, state = env.reset(key, p)
        state = park_ego(state)

        def body(state, _):
            _, nxt, _, te, tr, info = env.step_env(key, state, jnp.int32(0), p)
            v = nxt.vehicles
            started = jnp.sum((nxt.vehicles.lane_change_elapsed[1:] < 0.51) & nxt.vehicles.changing[1:])
            accel = (v.speed[1:] - state.vehicles.speed[1:]) / 0.5
            return nxt, (
                info["traffic_collision"],
                te | tr,
                started,
                jnp.min(v.y[1:]),
                jnp.max(v.y[1:]),
                jnp.min(v.speed[1:]),
                jnp.max(v.speed[1:] - v.desired_speed[1:]),
                jnp.max(accel),
            )

        return jax.lax.scan(body, state, None, length=steps)[1]

    collided, done, started, y_min, y_max, v_min, over, accel = jit_long_running(jax.vmap(run))(
        jax.random.split(jax.random.key(0), n)
    )
    assert not np.any(np.asarray(done))  # the episode really ran 600 decisions
    assert int(np.sum(collided)) == 0
    assert int(np.sum(started)) > n  # MOBIL was exercised: more than one change per scene
    assert float(np.min(y_min)) >= -1e-4 and float(np.max(y_max)) <= 3 * 3.5 + 1e-4  # on the road
    assert float(np.min(v_min)) >= 0.0
    assert float(np.max(over)) <= 1e-3  # nobody faster than its desired speed
    assert float(np.max(accel)) <= float(params.traffic_idm.max_accel) + 1e-3


@pytest.fixture(scope="module")
def spawned(env, params):
    return jax.jit(jax.vmap(lambda k: spawn_vehicles(k, params, env.config)))(jax.random.split(jax.random.key(1), 512))


def test_spawn_rules(env, params, spawned):
    v = jax.tree.map(np.asarray, spawned)
    lanes = v.lane[:, 1:]
    for lane in range(4):
        assert np.all(np.sum(lanes == lane, axis=1) >= env.config.min_vehicles_per_lane)
    x = v.x[:, 1:]
    assert np.all((x >= -80.0) & (x <= 120.0))
    assert np.all(np.any(x > 0, axis=1) & np.any(x < 0, axis=1))  # traffic ahead and behind
    same_lane = v.lane[:, :, None] == v.lane[:, None, :]
    dx = np.abs(v.x[:, :, None] - v.x[:, None, :])
    off_diag = ~np.eye(16, dtype=bool)[None]
    assert np.all(dx[same_lane & off_diag] >= 4.5 + 2.0 - 1e-3)  # at least 2 m between boxes
    ego_lane = lanes == 0
    assert np.all(np.abs(x[ego_lane]) >= 15.0 - 1e-3)  # clearance around the ego
    assert np.all((v.desired_speed[:, 1:] >= 20 * KMH - 1e-4) & (v.desired_speed[:, 1:] <= 50 * KMH + 1e-4))
    assert np.all(v.speed[:, 1:] <= v.desired_speed[:, 1:] + 1e-5)
    np.testing.assert_allclose(v.y, v.lane * 3.5)
    assert np.all(v.x[:, 0] == 0.0) and np.all(v.lane[:, 0] == 0)


def test_spawn_speeds_let_every_follower_brake_comfortably(env, params, spawned):
    v = jax.tree.map(np.asarray, spawned)
    for i in range(v.x.shape[0]):
        for lane in range(4):
            members = np.where(v.lane[i] == lane)[0]
            order = members[np.argsort(v.x[i, members])]
            for follower, leader in itertools.pairwise(order):
                if follower == 0:
                    continue  # the ego keeps its start speed
                gap = v.x[i, leader] - v.x[i, follower] - 4.5
                limit = v.speed[i, leader] + np.sqrt(2 * 2.0 * max(gap - 2.0, 0.0))
                assert v.speed[i, follower] <= limit + 1e-4
