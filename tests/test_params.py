import dataclasses

import jax.numpy as jnp
import pytest

from jaxlc import EnvConfig, EnvParams, LaneChangeEnv
from jaxlc.sim.params import ScenarioRanges


@pytest.mark.parametrize(
    "change, field",
    [
        ({"num_vehicles": 200}, "num_vehicles"),
        ({"num_lanes": 1}, "num_lanes"),
        ({"obs_height": 0}, "obs_height"),
        ({"dt": -0.1}, "dt"),
        ({"min_vehicles_per_lane": 5}, "min_vehicles_per_lane"),
        ({"substeps": 2.5}, "substeps"),
        ({"goal_gauge": -1.0}, "goal_gauge"),
    ],
)
def test_bad_config_names_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        LaneChangeEnv(dataclasses.replace(EnvConfig(), **change))


def with_ranges(params, **ranges):
    return params.replace(randomize=ScenarioRanges.none(**ranges))


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda p: p.replace(traffic_speed_max=jnp.float32(1.0)), "traffic_speed_max"),
        (lambda p: p.replace(traffic_idm=p.traffic_idm.replace(max_accel=jnp.float32(-1.0))), "traffic_idm.max_accel"),
        (lambda p: p.replace(traffic_idm=p.traffic_idm.replace(time_headway=jnp.ones(3))), "traffic_idm.time_headway"),
        (lambda p: p.replace(ego_lane_change_duration=jnp.float32(0.1)), "ego_lane_change_duration"),
        (lambda p: p.replace(spawn_ahead=jnp.float32(1.0), spawn_behind=jnp.float32(1.0)), "spawn_behind"),
        (lambda p: p.replace(max_steps=jnp.int32(0)), "max_steps"),
        (lambda p: p.replace(goal_distance=jnp.float32(jnp.nan)), "goal_distance"),
        (lambda p: p.replace(ego_initial_speed=jnp.float32(100.0)), "ego_initial_speed"),
        (lambda p: p.replace(spawn_ego_clearance=jnp.float32(200.0)), "spawn_ego_clearance"),
        (lambda p: p.replace(bev_signal_width=jnp.float32(-0.5)), "bev_signal_width"),
        (lambda p: p.replace(bev_signal_width=jnp.float32(5.0)), "bev_signal_width"),
        (lambda p: p.replace(vehicle_width=jnp.float32(4.0)), "lane_width"),
        (lambda p: p.replace(num_vehicles=jnp.int32(20)), "num_vehicles"),
        (lambda p: p.replace(num_vehicles=jnp.int32(5)), "num_vehicles"),
        (lambda p: p.replace(long_vehicle_share=jnp.float32(1.5)), "long_vehicle_share"),
        (lambda p: p.replace(long_vehicle_share=jnp.float32(0.2), long_vehicle_length=jnp.float32(30.0)), "long"),
        (lambda p: with_ranges(p, lane_width=(1.5, 3.5)), "randomize.lane_width"),
        (lambda p: with_ranges(p, lane_width=(3.5, 3.0)), "randomize.lane_width"),
        (lambda p: with_ranges(p, num_vehicles=(8.5, 15)), "randomize.num_vehicles"),
        (lambda p: with_ranges(p, num_vehicles=(8, 25)), "randomize.num_vehicles"),
        (lambda p: with_ranges(p, long_vehicle_share=(0.0, 0.3), long_vehicle_length=(8.0, 30.0)), "long_vehicle"),
        (lambda p: with_ranges(p, vehicle_length=(4.0, 12.0)), "vehicle_length"),
        (
            lambda p: p.replace(long_vehicle_share=jnp.float32(0.2), long_vehicle_length=jnp.float32(4.0)),
            "longer than the longest car",
        ),
        (
            lambda p: with_ranges(
                p, long_vehicle_share=(0.0, 0.3), vehicle_length=(4.0, 6.0), long_vehicle_length=(5.0, 9.0)
            ),
            "randomize.long_vehicle_length",
        ),
    ],
)
def test_bad_params_name_the_field(change, field):
    params = change(EnvParams.default())
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        params.validate(EnvConfig())


def test_defaults_validate_and_match_the_paper():
    cfg = EnvConfig().validate()
    p = EnvParams.default().validate(cfg)
    assert cfg.num_lanes == 4 and cfg.num_vehicles == 15 and cfg.obs_shape == (45, 80, 4)
    assert cfg.decision_period == pytest.approx(0.5) and cfg.dt == pytest.approx(0.02)
    assert float(p.goal_distance) == 240.0
    assert float(p.peak_ego_lateral_speed()) < 1.3
