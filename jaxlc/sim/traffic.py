"""Who follows whom, and MOBIL lane changes for the surrounding traffic.

Lane occupancy comes in three views (boolean arrays of shape (V, num_lanes)):

* ``follow`` - the lanes a driver watches for a leader: its own lane, plus its target
  lane while changing (there only vehicles fully ahead count, so a car alongside in the
  target lane does not make the ego brake: avoiding it is the decision-maker's job).
* ``seen`` - the lanes in which others treat a vehicle as an obstacle. Traffic vehicles
  reserve their target lane as soon as they begin a change (a turn signal); the ego is
  seen where its box physically is. Leaders are re-assigned once per decision, so
  traffic reacts to an ego cutting in with a delay of up to one decision period
  (0.5 s): a careless cut-in in front of a fast follower ends in a collision.
* ``intent`` - what MOBIL checks before a traffic vehicle changes lane: every vehicle's
  own and target lanes, the ego's physical lanes too.

Long vehicles (trucks, buses) keep their lane: a lane change here follows a quintic in
time, and at low speed a 12 m box turned to that path swings its corners into the lane
beyond its target lane.

MOBIL (Kesting, Treiber and Helbing, 2007) changes lane when the vehicle's advantage
plus politeness times its neighbours' advantage exceeds a threshold and the new
follower need not brake harder than ``mobil_safe_decel``. Changes to the left and to
the right are considered on alternate decisions, so two vehicles can never enter the
same lane from opposite sides at the same moment.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc.sim.idm import NO_LEADER_GAP, IDMParams, idm_acceleration
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EGO, VehicleState


def lane_of(y: jax.Array, params: EnvParams, config: EnvConfig) -> jax.Array:
    """Index of the lane that contains lateral position y (int32, clipped to the road)."""
    return jnp.clip(jnp.round(y / params.lane_width), 0, config.num_lanes - 1).astype(jnp.int32)


def footprint_lanes(v: VehicleState, params: EnvParams, config: EnvConfig) -> jax.Array:
    """(V, num_lanes) bool: lanes that each active vehicle's box overlaps."""
    centres = params.lane_width * jnp.arange(config.num_lanes, dtype=jnp.float32)
    half = 0.5 * (params.lane_width + v.width)
    return (jnp.abs(v.y[:, None] - centres) < half[:, None]) & v.active[:, None]


def bumper_gap(v: VehicleState, follower: jax.Array, leader: jax.Array) -> jax.Array:
    """m from the front of ``follower`` to the back of ``leader`` (index arrays that broadcast)."""
    return v.x[leader] - v.x[follower] - 0.5 * (v.length[leader] + v.length[follower])


def vehicle_idm(params: EnvParams, config: EnvConfig) -> IDMParams:
    """Per-vehicle IDM parameters, (V,) each, ego first."""
    n = config.num_vehicles
    return jax.tree.map(
        lambda e, t: jnp.concatenate([jnp.reshape(e, (1,)), jnp.broadcast_to(t, (n,))]),
        params.ego_idm,
        params.traffic_idm,
    )


def _one_hot(lane: jax.Array, config: EnvConfig) -> jax.Array:
    return jax.nn.one_hot(lane, config.num_lanes, dtype=bool)


def occupancy(v: VehicleState, params: EnvParams, config: EnvConfig) -> dict[str, jax.Array]:
    """The lane views described in the module docstring, each (V, num_lanes) bool (no
    lanes at all for an inactive vehicle)."""
    own = _one_hot(v.lane, config) & v.active[:, None]
    target = _one_hot(v.target_lane, config) & (v.changing & v.active)[:, None]
    is_ego = (jnp.arange(v.num) == EGO)[:, None]
    physical = footprint_lanes(v, params, config)
    reserved = own | target
    return {
        "follow_own": own,
        "follow_target": target,
        "seen": jnp.where(is_ego, physical, reserved),
        "intent": reserved | (is_ego & physical),
    }


def _shares(a: jax.Array, b: jax.Array) -> jax.Array:
    """(V, V) bool: lane sets a[i] and b[j] intersect."""
    return (a.astype(jnp.float32) @ b.astype(jnp.float32).T) > 0


def find_leaders(v: VehicleState, params: EnvParams, config: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """Leader index (V,) int32 and whether there is one (V,) bool."""
    occ = occupancy(v, params, config)
    idx = jnp.arange(v.num)
    dx = v.x[None, :] - v.x[:, None]  # [i, j] = x_j - x_i
    ahead = (dx > 0) | ((dx == 0) & (idx[None, :] > idx[:, None]))
    fully_ahead = dx > 0.5 * (v.length[:, None] + v.length[None, :])
    candidate = (_shares(occ["follow_own"], occ["seen"]) & ahead) | (
        _shares(occ["follow_target"], occ["seen"]) & fully_ahead
    )
    candidate &= idx[None, :] != idx[:, None]
    dist = jnp.where(candidate, dx, jnp.inf)
    return jnp.argmin(dist, axis=1).astype(jnp.int32), jnp.any(candidate, axis=1)


def gap_to(v: VehicleState, leader: jax.Array, has_leader: jax.Array):
    """Bumper gap (m) and closing speed (m/s) of every vehicle to its leader."""
    gap = jnp.where(has_leader, bumper_gap(v, jnp.arange(v.num), leader), NO_LEADER_GAP)
    closing = jnp.where(has_leader, v.speed - v.speed[leader], 0.0)
    return gap, closing


def _idm_pair(v: VehicleState, idm: IDMParams, follower, leader, valid) -> jax.Array:
    """IDM acceleration of vehicle `follower` behind `leader` (free road where not valid)."""
    p = jax.tree.map(lambda a: a[follower], idm)
    gap = jnp.where(valid, bumper_gap(v, follower, leader), NO_LEADER_GAP)
    closing = jnp.where(valid, v.speed[follower] - v.speed[leader], 0.0)
    return idm_acceleration(v.speed[follower], v.desired_speed[follower], gap, closing, p)


def mobil_lane_changes(
    v: VehicleState,
    leader: jax.Array,  # (V,) from find_leaders
    has_leader: jax.Array,  # (V,)
    direction: jax.Array,  # () int32, +1 (toward the shoulder) or -1
    params: EnvParams,
    config: EnvConfig,
) -> VehicleState:
    """Start the MOBIL lane changes of this decision (traffic only; the ego never)."""
    n = v.num
    idx = jnp.arange(n)
    idm = vehicle_idm(params, config)
    occ = occupancy(v, params, config)["intent"]

    new_lane = v.lane + direction
    eligible = (
        (idx != EGO)
        & v.active
        & ~v.long  # long vehicles keep their lane (module docstring)
        & ~v.changing
        & (v.lane_change_elapsed >= params.mobil_cooldown)
        & (new_lane >= 0)
        & (new_lane < config.num_lanes)
    )
    in_new_lane = occ[:, jnp.clip(new_lane, 0, config.num_lanes - 1)].T  # [i, j]: j occupies i's new lane
    in_new_lane &= idx[None, :] != idx[:, None]
    dx = v.x[None, :] - v.x[:, None]
    front = in_new_lane & (dx >= 0)
    back = in_new_lane & (dx < 0)
    new_leader = jnp.argmin(jnp.where(front, dx, jnp.inf), axis=1)
    has_new_leader = jnp.any(front, axis=1)
    new_follower = jnp.argmax(jnp.where(back, dx, -jnp.inf), axis=1)
    has_new_follower = jnp.any(back, axis=1)

    # The vehicle's own gain.
    a_self_now = _idm_pair(v, idm, idx, leader, has_leader)
    a_self_new = _idm_pair(v, idm, idx, new_leader, has_new_leader)
    # New follower: behind its current leader (our new leader) now, behind us after.
    a_nf_now = _idm_pair(v, idm, new_follower, new_leader, has_new_leader)
    a_nf_new = _idm_pair(v, idm, new_follower, idx, jnp.ones_like(eligible))
    # Old follower: the nearest vehicle whose leader we are; it gets our leader after.
    is_follower = has_leader[None, :] & (leader[None, :] == idx[:, None])  # [i, j]: j follows i
    old_follower = jnp.argmax(jnp.where(is_follower, dx, -jnp.inf), axis=1)
    has_old_follower = jnp.any(is_follower, axis=1)
    a_of_now = _idm_pair(v, idm, old_follower, idx, jnp.ones_like(eligible))
    a_of_new = _idm_pair(v, idm, old_follower, leader, has_leader)

    gain_nf = jnp.where(has_new_follower, a_nf_new - a_nf_now, 0.0)
    gain_of = jnp.where(has_old_follower, a_of_new - a_of_now, 0.0)
    incentive = a_self_new - a_self_now + params.mobil_politeness * (gain_nf + gain_of)

    gap_front = jnp.where(has_new_leader, bumper_gap(v, idx, new_leader), NO_LEADER_GAP)
    gap_back = jnp.where(has_new_follower, bumper_gap(v, new_follower, idx), NO_LEADER_GAP)
    safe = (
        (gap_front > idm.min_gap)
        & (gap_back > idm.min_gap[new_follower])
        & (a_self_new >= -params.mobil_safe_decel)
        & (~has_new_follower | (a_nf_new >= -params.mobil_safe_decel))
    )
    start = eligible & safe & (incentive > params.mobil_threshold)
    return v.replace(
        target_lane=jnp.where(start, new_lane, v.target_lane).astype(jnp.int32),
        lane_change_elapsed=jnp.where(start, 0.0, v.lane_change_elapsed),
    )
