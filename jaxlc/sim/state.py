"""Simulator state. Vehicle arrays put the ego at index 0 and traffic at 1..num_vehicles.

Coordinates: x runs along the road in the direction of travel, the ego starts at x = 0;
y runs across it, y = 0 is the centre of lane 0 (the leftmost) and y grows toward the
shoulder lane, whose centre is (num_lanes - 1) * lane_width. Lane l spans
[(l - 1/2) w, (l + 1/2) w]. Headings are measured from +x toward +y.

Vehicles that are not ``active`` (an episode with fewer than EnvConfig.num_vehicles) are
parked far behind the road's start and take part in nothing: no one follows them, they
are not drawn, and they collide with nothing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxlc.sim.geometry import heading_direction
from jaxlc.sim.params import EnvParams

EGO = 0  # index of the ego in every vehicle array


@struct.dataclass
class VehicleState:
    x: jax.Array  # (V,) m, longitudinal position of the box centre
    y: jax.Array  # (V,) m, lateral position of the box centre
    speed: jax.Array  # (V,) m/s, longitudinal speed (never negative)
    lateral_speed: jax.Array  # (V,) m/s, toward the shoulder positive
    desired_speed: jax.Array  # (V,) m/s, IDM v0; for the ego, its target speed
    lane: jax.Array  # (V,) int32, lane the vehicle is in (the origin lane while changing)
    target_lane: jax.Array  # (V,) int32, lane it is changing into (== lane when not changing)
    lane_change_elapsed: jax.Array  # (V,) s since its last lane change began (large at spawn)
    length: jax.Array  # (V,) m, of the box
    width: jax.Array  # (V,) m
    active: jax.Array  # (V,) bool, on the road (the ego always)
    long: jax.Array  # (V,) bool, a long vehicle (EnvParams.long_vehicle_*): keeps its lane

    @property
    def changing(self) -> jax.Array:  # (V,) bool
        return self.lane != self.target_lane

    @property
    def heading(self) -> jax.Array:  # (V,) rad
        return jnp.arctan2(self.lateral_speed, jnp.maximum(self.speed, 0.1))

    @property
    def direction(self) -> jax.Array:  # (V, 2) unit vector of the heading
        return heading_direction(self.speed, self.lateral_speed)

    @property
    def num(self) -> int:
        return self.x.shape[-1]


@struct.dataclass
class EnvState:
    vehicles: VehicleState  # V = 1 + num_vehicles
    scenario: EnvParams  # this episode's scenario: the env's params with its ScenarioRanges drawn
    pid_integral: jax.Array  # () m s, integral term of the ego's lateral PID
    frames: jax.Array  # (H, W, K) uint8, the last K BEV frames, oldest first
    step: jax.Array  # () int32, decisions taken in this episode
    ego_lane_index: jax.Array  # () int32, lane of the ego's centre after the last decision

    def validate(self, num_vehicles: int, obs_shape: tuple[int, int, int]) -> EnvState:
        """Shape and dtype checks (callable under jit: shapes are static)."""
        v = num_vehicles + 1
        for name in ("x", "y", "speed", "lateral_speed", "desired_speed", "lane_change_elapsed", "length", "width"):
            arr = getattr(self.vehicles, name)
            if arr.shape[-1:] != (v,) or arr.dtype != jnp.float32:
                raise ValueError(f"EnvState.vehicles.{name} must be float32 (..., {v}), got {arr.dtype} {arr.shape}")
        for name in ("lane", "target_lane"):
            arr = getattr(self.vehicles, name)
            if arr.shape[-1:] != (v,) or arr.dtype != jnp.int32:
                raise ValueError(f"EnvState.vehicles.{name} must be int32 (..., {v}), got {arr.dtype} {arr.shape}")
        active = self.vehicles.active
        if active.shape[-1:] != (v,) or active.dtype != jnp.bool_:
            raise ValueError(f"EnvState.vehicles.active must be bool (..., {v}), got {active.dtype} {active.shape}")
        if self.frames.shape[-3:] != obs_shape or self.frames.dtype != jnp.uint8:
            raise ValueError(
                f"EnvState.frames must be uint8 (..., {obs_shape}), got {self.frames.dtype} {self.frames.shape}"
            )
        return self
