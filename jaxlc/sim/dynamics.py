"""One decision of the ego and the low-level integration of all vehicles.

Ego commands (what happens when one cannot apply):

* accelerate / brake change the target speed by ``speed_step``, clipped to
  [ego_speed_min, ego_speed_max]; at a bound they act like maintain.
* lane left / right start a quintic change to the adjacent lane centre. In lane 0 a
  left command, in the shoulder lane a right command, and any lane-change command while
  a change is under way are ignored: the ego keeps its lane, trajectory and target
  speed, exactly as for maintain. The command is not an error and costs nothing by
  itself; the time it wastes is its price.
* during a lane change, accelerate and brake still adjust the target speed.

Longitudinal control of every vehicle is IDM toward its desired (target) speed behind
its leader. Traffic follows its lane-change quintic exactly; the ego's lateral motion
is a point mass driven by a PID (with the quintic's acceleration fed forward) at the
0.02 s step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc import actions
from jaxlc.sim.geometry import boxes_overlap
from jaxlc.sim.idm import idm_acceleration
from jaxlc.sim.lateral import lane_change_reference, pid_lateral_accel
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EGO, VehicleState
from jaxlc.sim.traffic import find_leaders, gap_to, mobil_lane_changes, vehicle_idm


def apply_ego_action(v: VehicleState, action: jax.Array, params: EnvParams, config: EnvConfig) -> VehicleState:
    """Update the ego's target speed or start its lane change (see module docstring)."""
    delta = jnp.where(action == actions.ACCELERATE, 1.0, 0.0) - jnp.where(action == actions.BRAKE, 1.0, 0.0)
    target_speed = jnp.clip(
        v.desired_speed[EGO] + delta * params.speed_step, params.ego_speed_min, params.ego_speed_max
    )
    side = jnp.where(action == actions.LANE_RIGHT, 1, 0) - jnp.where(action == actions.LANE_LEFT, 1, 0)
    new_lane = v.lane[EGO] + side
    start = (side != 0) & ~v.changing[EGO] & (new_lane >= 0) & (new_lane < config.num_lanes)
    return v.replace(
        desired_speed=v.desired_speed.at[EGO].set(target_speed),
        target_lane=v.target_lane.at[EGO].set(jnp.where(start, new_lane, v.target_lane[EGO])),
        lane_change_elapsed=v.lane_change_elapsed.at[EGO].set(jnp.where(start, 0.0, v.lane_change_elapsed[EGO])),
    )


def decide(
    v: VehicleState,
    pid_integral: jax.Array,
    step: jax.Array,
    action: jax.Array,
    params: EnvParams,
    config: EnvConfig,
) -> tuple[VehicleState, jax.Array, jax.Array]:
    """One decision of the whole road, without rendering: the ego's ``action`` (at decision
    ``step`` of its episode), the traffic's MOBIL changes, then ``config.substeps``
    low-level steps. Returns the vehicles, the PID integral and the ego's collision."""
    v = apply_ego_action(v, jnp.asarray(action, jnp.int32), params, config)
    # MOBIL sides alternate so that no two vehicles enter one lane from both sides at once.
    direction = jnp.where(step % 2 == 0, 1, -1)
    leader, has_leader = find_leaders(v, params, config)
    v = mobil_lane_changes(v, leader, has_leader, direction, params, config)
    leader, has_leader = find_leaders(v, params, config)  # new reservations are obstacles at once
    return integrate_decision(v, pid_integral, leader, has_leader, params, config)


def integrate_decision(
    v: VehicleState,
    pid_integral: jax.Array,  # () m s
    leader: jax.Array,  # (V,) int32, fixed for this decision period
    has_leader: jax.Array,  # (V,) bool
    params: EnvParams,
    config: EnvConfig,
) -> tuple[VehicleState, jax.Array, jax.Array]:
    """Run ``config.substeps`` low-level steps; return the state, PID integral, ego collision."""
    dt = config.dt
    idm = vehicle_idm(params, config)
    is_ego = jnp.arange(v.num) == EGO
    duration = jnp.where(is_ego, params.ego_lane_change_duration, params.traffic_lane_change_duration)

    def substep(carry, _):
        v, integral, collided = carry
        gap, closing = gap_to(v, leader, has_leader)
        accel = idm_acceleration(v.speed, v.desired_speed, gap, closing, idm)
        speed = jnp.maximum(v.speed + accel * dt, 0.0)
        x = v.x + 0.5 * (v.speed + speed) * dt

        elapsed = v.lane_change_elapsed + dt
        lane_w = params.lane_width
        y_ref, vy_ref, ay_ref = lane_change_reference(
            v.lane.astype(jnp.float32) * lane_w, v.target_lane.astype(jnp.float32) * lane_w, elapsed, duration
        )
        ego_ay = pid_lateral_accel(
            v.y[EGO],
            v.lateral_speed[EGO],
            integral,
            y_ref[EGO],
            vy_ref[EGO],
            ay_ref[EGO],
            params.pid_kp,
            params.pid_ki,
            params.pid_kd,
            params.max_lateral_accel,
        )
        ego_vy = v.lateral_speed[EGO] + ego_ay * dt
        ego_y = v.y[EGO] + ego_vy * dt
        integral = integral + (y_ref[EGO] - ego_y) * dt
        y = jnp.where(is_ego, ego_y, y_ref)
        vy = jnp.where(is_ego, ego_vy, vy_ref)

        finished = v.changing & (elapsed >= duration)
        lane = jnp.where(finished, v.target_lane, v.lane)
        v = v.replace(x=x, y=y, speed=speed, lateral_speed=vy, lane=lane, lane_change_elapsed=elapsed)

        return (v, integral, collided | jnp.any(ego_collisions(v))), None

    (v, pid_integral, collided), _ = jax.lax.scan(
        substep, (v, pid_integral, jnp.zeros((), bool)), None, length=config.substeps
    )
    return v, pid_integral, collided


def traffic_collisions(v: VehicleState) -> jax.Array:
    """() bool: any two active surrounding vehicles overlap (should never happen)."""
    centres = jnp.stack([v.x, v.y], axis=-1)[1:]
    direction = v.direction[1:]
    half = 0.5 * jnp.stack([v.length, v.width], axis=-1)[1:]  # (N, 2)
    overlap = boxes_overlap(
        centres[:, None], direction[:, None], half[:, None], centres[None, :], direction[None, :], half
    )
    n = centres.shape[0]
    both = v.active[1:, None] & v.active[None, 1:]
    return jnp.any(overlap & both & ~jnp.eye(n, dtype=bool))


def ego_collisions(v: VehicleState) -> jax.Array:
    """(N,) bool: the ego overlaps active traffic vehicle i."""
    centres = jnp.stack([v.x, v.y], axis=-1)
    direction = v.direction
    half = 0.5 * jnp.stack([v.length, v.width], axis=-1)  # (V, 2)
    overlap = boxes_overlap(centres[EGO], direction[EGO], half[EGO], centres[1:], direction[1:], half[1:])
    return overlap & v.active[1:]
