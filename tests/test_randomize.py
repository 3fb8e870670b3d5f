"""Scenario randomisation: per-episode draws of road and vehicle geometry, traffic size and
behaviour, their true-scale rendering, and the traffic and the expert across the ranges."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import jit_long_running

from jaxlc import EnvParams, LaneChangeEnv
from jaxlc.evaluation.policies import make_policy
from jaxlc.evaluation.rollout import episode_outcomes
from jaxlc.render import BEV_PALETTE, render_bev
from jaxlc.sim.dynamics import ego_collisions, traffic_collisions
from jaxlc.sim.params import RANDOMIZABLE, ScenarioRanges
from jaxlc.sim.scenario import PARKED_X, draw_scenario
from jaxlc.sim.state import EGO

# The robustness grid, every range at once.
RANGES = {
    "lane_width": (3.0, 3.75),
    "vehicle_length": (4.0, 5.0),
    "goal_distance": (180.0, 300.0),
    "num_vehicles": (8.0, 15.0),
    "long_vehicle_share": (0.0, 0.3),
    "long_vehicle_length": (8.0, 12.0),
    "traffic_time_headway": (1.0, 2.0),
    "mobil_politeness": (0.0, 0.5),
}


@pytest.fixture(scope="module")
def randomized(env):
    return env.default_params.replace(randomize=ScenarioRanges.none(**RANGES)).validate(env.config)


@pytest.fixture(scope="module")
def resets(env, randomized):
    keys = jax.random.split(jax.random.key(0), 512)
    return jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, randomized)[1]


def test_ranges_cover_every_randomizable_quantity():
    assert set(RANGES) == set(RANDOMIZABLE)
    assert ScenarioRanges.none().active() == {}
    assert ScenarioRanges.none(lane_width=(3.0, 3.5)).active() == {"lane_width": (3.0, 3.5)}
    with pytest.raises(TypeError, match="lane_widht"):
        ScenarioRanges.none(lane_widht=(3.0, 3.5))


def test_nothing_to_draw_leaves_the_params_exactly(env):
    params = env.default_params
    drawn = jax.jit(draw_scenario)(jax.random.key(3), params)
    same = jax.tree.map(lambda a, b: bool(np.array_equal(a, b, equal_nan=True)), drawn, params)
    assert all(jax.tree.leaves(same))


def test_every_range_is_drawn_within_its_bounds_and_across_them(resets):
    s = resets.scenario
    values = {name: np.asarray(getattr(s, name)) for name in RANDOMIZABLE if name != "traffic_time_headway"}
    values["traffic_time_headway"] = np.asarray(s.traffic_idm.time_headway)
    for name, (lo, hi) in RANGES.items():
        v = values[name]
        assert v.min() >= lo - 1e-6 and v.max() <= hi + 1e-6, name
        assert v.min() < lo + 0.1 * (hi - lo) and v.max() > hi - 0.1 * (hi - lo), f"{name} does not span its range"
    counts = np.bincount(values["num_vehicles"].astype(int), minlength=16)[8:]
    assert np.all(counts > 0), "every whole number of vehicles in [8, 15] is drawn"


def test_the_scene_follows_its_scenario(env, resets):
    v, s = resets.vehicles, resets.scenario
    active = np.asarray(v.active)
    assert active[:, EGO].all()
    np.testing.assert_array_equal(active[:, 1:].sum(axis=1), np.asarray(s.num_vehicles))
    assert np.all(np.asarray(v.x)[~active] == PARKED_X)
    # Lane centres at the drawn lane width; long vehicles of the drawn size, the rest cars.
    y, lane = np.asarray(v.y), np.asarray(v.lane)
    np.testing.assert_allclose(y, lane * np.asarray(s.lane_width)[:, None], rtol=1e-6)
    length, width = np.asarray(v.length), np.asarray(v.width)
    is_long = np.asarray(v.long)
    np.testing.assert_array_equal(is_long, length > np.asarray(s.vehicle_length)[:, None] + 1e-6)
    np.testing.assert_allclose(length, np.where(is_long, s.long_vehicle_length[:, None], s.vehicle_length[:, None]))
    np.testing.assert_allclose(width, np.where(is_long, s.long_vehicle_width[:, None], s.vehicle_width[:, None]))
    assert not is_long[:, EGO].any() and not is_long[~active].any()
    # About the drawn share of the driving vehicles is long (those with room ahead of their slot).
    share = is_long[:, 1:].sum() / active[:, 1:].sum()
    assert 0.4 * np.mean(s.long_vehicle_share) < share <= np.mean(s.long_vehicle_share) + 0.02
    # Every lane gets its minimum among the driving vehicles, and nobody overlaps at spawn.
    per_lane = [((lane[:, 1:] == k) & active[:, 1:]).sum(axis=1) for k in range(env.config.num_lanes)]
    assert np.min(per_lane) >= env.config.min_vehicles_per_lane
    assert not np.asarray(jax.vmap(traffic_collisions)(v)).any()


_render = jax.jit(render_bev, static_argnums=(2,))


def _lone_vehicle(env, params, length, width, x=10.0, lane=1):
    """A reset scene with every vehicle but traffic vehicle 1 parked, that one of the given size."""
    _, state = jax.jit(env.reset)(jax.random.key(1), params)
    v = state.vehicles
    only = (jnp.arange(v.num) == EGO) | (jnp.arange(v.num) == 1)
    v = v.replace(
        active=only,
        x=v.x.at[1].set(x),
        y=v.y.at[1].set(lane * params.lane_width),
        lane=v.lane.at[1].set(lane),
        target_lane=v.target_lane.at[1].set(lane),
        length=v.length.at[1].set(length),
        width=v.width.at[1].set(width),
    )
    return v


@pytest.mark.parametrize("lane_width", [3.0, 3.75])
@pytest.mark.parametrize("length, width", [(4.5, 1.8), (12.0, 2.5)])
def test_vehicles_and_lanes_are_drawn_at_true_scale(env, lane_width, length, width):
    cfg = env.config
    params = env.default_params.replace(lane_width=jnp.float32(lane_width))
    frame = np.asarray(_render(_lone_vehicle(env, params, length, width), params, cfg))
    px, py = (cfg.bev_ahead + cfg.bev_behind) / cfg.obs_width, cfg.bev_lateral / cfg.obs_height
    full = frame == BEV_PALETTE["vehicle"]
    rows, cols = np.flatnonzero(full.any(axis=1)), np.flatnonzero(full.any(axis=0))
    # Fully covered pixels: the box's size in pixels, less at most one partial pixel per side.
    assert length / px - 2 <= cols.size <= length / px
    assert width / py - 2 <= rows.size <= width / py
    # The vehicle sits lane_width below the ego's lane centre (the frame is centred on the ego).
    centre_row = (0.5 * cfg.bev_lateral + lane_width) / py
    assert abs(rows.mean() + 0.5 - centre_row) < 1.0
    # The road spans num_lanes lane widths: the rows that are not off-road, in a column
    # behind the vehicle.
    column = frame[:, 2]
    on_road = np.sum(column > BEV_PALETTE["offroad"])
    assert cfg.num_lanes * lane_width / py <= on_road <= cfg.num_lanes * lane_width / py + 2


def test_the_reset_frame_fast_path_draws_random_roads_like_the_general_render(env, resets):
    """The reset's lane-aligned render (one term per lane and kind) on drawn lanes, cars and
    long vehicles, against the per-vehicle render of the same scenes."""
    v, s = jax.tree.map(lambda a: a[:128], (resets.vehicles, resets.scenario))
    assert np.asarray(v.long).any() and not np.asarray(v.long).all()
    draw = lambda aligned: jax.jit(jax.vmap(lambda v, p: render_bev(v, p, env.config, lane_aligned=aligned)))(v, s)
    general, fast = np.asarray(draw(False), int), np.asarray(draw(True), int)
    assert np.abs(general - fast).max() <= 1
    assert np.mean(general == fast) > 0.999


def test_parked_vehicles_are_not_drawn_and_cannot_collide(env):
    params = env.default_params
    v = _lone_vehicle(env, params, 4.5, 1.8)
    frame = np.asarray(_render(v, params, env.config))
    # Put a parked vehicle right on the ego: nothing changes.
    ghost = v.replace(x=v.x.at[2].set(0.0), y=v.y.at[2].set(0.0), lane=v.lane.at[2].set(0))
    np.testing.assert_array_equal(np.asarray(_render(ghost, params, env.config)), frame)
    assert not np.asarray(ego_collisions(ghost)).any()


@pytest.fixture(scope="module")
def expert_outcomes(env, randomized, rule_params):
    """The scripted rule over the ranges, on the 0-60 km/h task it is built for."""
    policy = make_policy("expert", env)
    run = jit_long_running(lambda k, p: episode_outcomes(env, policy, k, p, 256))
    wide = randomized.replace(ego_speed_min=rule_params.ego_speed_min, ego_speed_max=rule_params.ego_speed_max)
    return jax.tree.map(np.asarray, run(jax.random.key(11), wide))


def test_the_expert_stays_safe_and_successful_across_the_ranges(expert_outcomes):
    out = expert_outcomes
    assert not out.traffic_collision.any(), "two surrounding vehicles overlapped"
    assert not out.collision.any()
    assert out.success.mean() >= 0.97


def test_a_grid_point_is_a_plain_scenario(env):
    """A fixed grid point (no ranges) reproduces a draw of the same values exactly."""
    fixed = EnvParams.default(lane_width=3.0, goal_distance=180.0, num_vehicles=8)
    ranged = EnvParams.default(randomize=ScenarioRanges.none(lane_width=(3.0, 3.0), goal_distance=(180, 180)))
    ranged = ranged.replace(randomize=ranged.randomize.replace(num_vehicles=jnp.array([8.0, 8.0])))
    keys = jax.random.split(jax.random.key(4), 8)
    reset = jax.jit(jax.vmap(LaneChangeEnv().reset, in_axes=(0, None)))
    a, b = reset(keys, fixed)[1], reset(keys, ranged)[1]
    np.testing.assert_array_equal(np.asarray(a.frames), np.asarray(b.frames))
    np.testing.assert_array_equal(np.asarray(a.vehicles.active), np.asarray(b.vehicles.active))


def test_robustness_conditions_are_fixed_roads_but_as_trained(tmp_path):
    from jaxlc.analysis.robustness import CONDITION_SETS, condition_config
    from jaxlc.config import dump_toml, load_config

    cfg = load_config(None, ["scenario.randomize.lane_width=[3.0, 3.75]"])
    dump_toml(cfg, tmp_path / "config.toml")
    assert condition_config(str(tmp_path), (), as_trained=True).randomize == cfg.randomize
    narrow = condition_config(str(tmp_path), CONDITION_SETS["road"]["lanes 3.0 m"])
    assert narrow.randomize == () and float(narrow.env_params().lane_width) == 3.0
    headway = condition_config(str(tmp_path), CONDITION_SETS["road"]["short headways (IDM T = 1 s)"])
    assert headway.env_params().randomize.active() == {"traffic_time_headway": (1.0, 1.0)}
    for conditions in CONDITION_SETS.values():  # every condition is a valid config
        for overrides in conditions.values():
            condition_config(str(tmp_path), overrides)


def test_robustness_shows_the_teacher_beside_the_expert_where_a_method_learns_from_it():
    from jaxlc.analysis.robustness import reference_policies
    from jaxlc.config import load_config

    assert reference_policies(load_config("smoke")) == ("expert",)
    assert reference_policies(load_config("smoke", ['run.methods=["d3qn_dagger", "bc"]'])) == ("expert", "teacher")
