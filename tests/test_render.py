import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import clear_traffic, place_vehicle

from jaxlc.render import BEV_PALETTE, RGB_PALETTE, render_bev, render_rgb


def scene(reset, params):
    _, state = reset(jax.random.key(0), params)
    return place_vehicle(clear_traffic(state), 1, x=20.0, lane=1, speed=8.0)


def test_bev_draws_ego_traffic_road_and_verge(env, params, reset):
    state = scene(reset, params)
    frame = np.asarray(render_bev(state.vehicles, params, env.config))
    chex.assert_shape(frame, (45, 80))
    assert frame.dtype == np.uint8
    # 1 m per column, 30 m behind the ego: its box spans columns 27.75-32.25. 28/45 m per
    # row, 14 m above it: rows 21.05-23.95. The traffic box at x = 20, y = 3.5: columns
    # 47.75-52.25, rows 26.7-29.6.
    assert frame[22, 29] == BEV_PALETTE["ego"] and frame[22, 30] == BEV_PALETTE["ego"]
    assert frame[28, 50] == BEV_PALETTE["vehicle"] and frame[27, 49] == BEV_PALETTE["vehicle"]
    assert frame[0, 40] == BEV_PALETTE["offroad"]  # 14 m left of lane 0's centre
    assert abs(int(frame[20, 5]) - BEV_PALETTE["road"]) <= 3  # lane 0 (y -1.56..-0.93), far behind
    assert frame[22, 26] < BEV_PALETTE["ego"] and frame[22, 27] > BEV_PALETTE["road"]  # partial cover


def test_bev_moves_with_sub_pixel_precision(env, params, reset):
    state = scene(reset, params)
    v = state.vehicles
    nudged = v.replace(x=v.x.at[1].add(0.25))
    a = np.asarray(render_bev(v, params, env.config), np.int32)
    b = np.asarray(render_bev(nudged, params, env.config), np.int32)
    changed = np.argwhere(a != b)
    assert changed.size > 0 and set(changed[:, 1]) <= {47, 48, 52, 53}  # only the box's end columns


@pytest.mark.parametrize("target, side", [(2, 1), (0, -1)])
def test_bev_turn_signal_widens_a_changing_vehicle_toward_its_target(env, params, reset, target, side):
    state = scene(reset, params)  # traffic vehicle 1 centred in lane 1: rows 26.7-29.6
    v = state.vehicles
    changing = v.replace(target_lane=v.target_lane.at[1].set(target))

    def render(v, width):
        return np.asarray(render_bev(v, params.replace(bev_signal_width=jnp.float32(width)), env.config), int)

    plain = render(v, 0.0)
    np.testing.assert_array_equal(render(changing, 0.0), plain)  # width 0: the paper's BEV
    np.testing.assert_array_equal(render(v, 1.0), plain)  # nobody changing: nothing drawn
    signalled = render(changing, 1.0)
    rows = sorted(set(np.argwhere(signalled != plain)[:, 0]))
    # 1 m = 1.6 rows beyond the box's edge on the target side only: rows 29-31 (edge 29.6)
    # toward the shoulder, rows 25-26 (edge 26.7) toward lane 0.
    assert rows == ([29, 30, 31] if side > 0 else [25, 26])
    assert set(np.argwhere(signalled != plain)[:, 1]) <= set(range(47, 53))  # the box's columns
    edge_row = 30 if side > 0 else 26  # fully covered now, partly before
    assert signalled[edge_row, 50] == BEV_PALETTE["vehicle"] != plain[edge_row, 50]
    # The ego never signals (its own change shows in its lateral motion).
    ego_changing = v.replace(target_lane=v.target_lane.at[0].set(1))
    np.testing.assert_array_equal(render(ego_changing, 1.0), render(ego_changing, 0.0))


def test_bev_shows_the_exit_marker_in_the_shoulder_lane(env, params, reset):
    _, state = reset(jax.random.key(0), params)
    state = clear_traffic(state)
    v = state.vehicles
    near_goal = v.replace(x=v.x.at[0].set(200.0))
    frame = np.asarray(render_bev(near_goal, params, env.config))
    # Goal at 240 m: columns 68-70 (x 238-240). Shoulder centre y = 10.5: row (10.5 + 14) / (28/45) = 39.4.
    assert frame[39, 69] == BEV_PALETTE["exit"]
    assert frame[22, 69] != BEV_PALETTE["exit"]  # lane 0 has no marker


@pytest.mark.parametrize("goal, travelled", [(240.0, 0.0), (180.0, 33.0), (300.0, 0.0), (240.0, 250.0)])
def test_goal_gauge_row_shows_the_distance_left(env, params, reset, goal, travelled):
    _, state = reset(jax.random.key(0), params)
    v = state.vehicles
    v = v.replace(x=v.x + travelled)  # the whole scene moved on, as driving does
    params = params.replace(goal_distance=jnp.float32(goal))
    gauge = dataclasses.replace(env.config, goal_gauge=300.0)
    plain = np.asarray(render_bev(v, params, env.config))
    frame = np.asarray(render_bev(v, params, gauge))
    np.testing.assert_array_equal(frame[1:], plain[1:])  # only row 0 changes
    # 300 m over 80 columns: 3.75 m per column, lit from the left over the distance left.
    lit = max(goal - travelled, 0.0) / 3.75
    full, part = int(lit), lit - int(lit)
    row = frame[0].astype(float)
    np.testing.assert_array_equal(row[:full], BEV_PALETTE["gauge"])
    if full < 80:
        assert abs(row[full] - part * BEV_PALETTE["gauge"]) <= 0.5
        np.testing.assert_array_equal(row[full + 1 :], 0)


@pytest.mark.parametrize("lane_width, lane", [(3.75, 3), (3.0, 3), (3.75, 0)])
def test_the_gauge_row_is_off_the_road_on_four_lanes_up_to_3_75_m(env, params, reset, lane_width, lane):
    params = params.replace(lane_width=jnp.float32(lane_width))
    _, state = reset(jax.random.key(0), params)
    v = state.vehicles
    v = v.replace(y=v.y.at[0].set(lane * lane_width))  # the ego as far from lane 0 as it gets
    np.testing.assert_array_equal(np.asarray(render_bev(v, params, env.config))[0], BEV_PALETTE["offroad"])


def test_the_colour_render_shows_the_gauge_a_human_demonstrator_needs(env, params, reset):
    state = scene(reset, params)
    gauge = dataclasses.replace(env.config, goal_gauge=300.0)
    plain = np.asarray(render_rgb(state.vehicles, params, env.config))
    img = np.asarray(render_rgb(state.vehicles, params, gauge))
    np.testing.assert_array_equal(img[4:], plain[4:])
    lit = np.all(img[:4] == RGB_PALETTE["goal"], axis=-1)  # (4, 720)
    assert lit.all(axis=0).sum() == 576 and lit[:, :576].all()  # 240 of 300 m across 720 px


def test_render_rgb(env, params, reset):
    state = scene(reset, params)
    img = np.asarray(jax.jit(env.render_rgb)(state, params))
    chex.assert_shape(img, (160, 720, 3))
    assert img.dtype == np.uint8
    # The ego is at 40 m of 120 m across 720 px: column 240; the road centre is row 80,
    # lane 0's centre 5.25 m above it: 6 px per m -> row 48.5.
    np.testing.assert_array_equal(img[48, 240], [224, 52, 52])
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= 5


def test_lane_aligned_fast_path_equals_the_general_render(env, params):
    from jaxlc.sim.scenario import spawn_vehicles

    keys = jax.random.split(jax.random.key(3), 64)
    v = jax.vmap(lambda k: spawn_vehicles(k, params, env.config))(keys)
    general = jax.jit(jax.vmap(lambda v: render_bev(v, params, env.config)))(v)
    fast = jax.jit(jax.vmap(lambda v: render_bev(v, params, env.config, lane_aligned=True)))(v)
    # The two sum the same coverage in another order: rounding moves a pixel by one level at most.
    assert np.abs(np.asarray(general, int) - np.asarray(fast, int)).max() <= 1
    assert np.mean(np.asarray(general) == np.asarray(fast)) > 0.99
