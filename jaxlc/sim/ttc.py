"""Time to collision with the ego's front and rear neighbours.

The lanes considered are the ego's lane and, during a lane change, its target lane. In
each, the nearest surrounding vehicle ahead (behind) is the front (rear) vehicle; TTC is
bumper gap / closing speed, infinite when the two are not closing, zero when the boxes
already overlap along the road. The result is the smaller over the lanes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EGO, VehicleState
from jaxlc.sim.traffic import occupancy


def _ttc(gap: jax.Array, closing: jax.Array) -> jax.Array:
    return jnp.where(closing > 0, jnp.maximum(gap, 0.0) / jnp.where(closing > 0, closing, 1.0), jnp.inf)


def ttc_front_rear(v: VehicleState, params: EnvParams, config: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """TTC (s) to the front and the rear vehicle: two () float32, inf when none closes."""
    occ = occupancy(v, params, config)
    ego_lanes = occ["follow_own"][EGO] | occ["follow_target"][EGO]  # (L,)
    traffic_lanes = occ["seen"][1:]  # (N, L)
    in_lane = traffic_lanes & ego_lanes[None, :]  # (N, L)
    dx = (v.x[1:] - v.x[EGO])[:, None]  # (N, 1)
    gap = jnp.abs(dx) - 0.5 * (v.length[EGO] + v.length[1:])[:, None]

    def nearest(mask):  # (L,) index of the nearest vehicle in each lane, and whether any
        dist = jnp.where(mask, jnp.abs(dx), jnp.inf)
        return jnp.argmin(dist, axis=0), jnp.any(mask, axis=0)

    front, has_front = nearest(in_lane & (dx >= 0))
    rear, has_rear = nearest(in_lane & (dx < 0))
    speed = v.speed[1:]
    ttc_f = jnp.where(has_front, _ttc(gap[front, 0], v.speed[EGO] - speed[front]), jnp.inf)
    ttc_r = jnp.where(has_rear, _ttc(gap[rear, 0], speed[rear] - v.speed[EGO]), jnp.inf)
    return jnp.min(ttc_f), jnp.min(ttc_r)


def nearest_margins(v: VehicleState, params: EnvParams, config: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """The smallest bumper gap (m) and TTC (s) between the ego and any surrounding vehicle
    in its lanes (those of ``ttc_front_rear``), ahead or behind: two () float32, inf
    when there is none (TTC: when none closes)."""
    occ = occupancy(v, params, config)
    ego_lanes = occ["follow_own"][EGO] | occ["follow_target"][EGO]  # (L,)
    in_lane = jnp.any(occ["seen"][1:] & ego_lanes[None, :], axis=1)  # (N,)
    dx = v.x[1:] - v.x[EGO]
    gap = jnp.abs(dx) - 0.5 * (v.length[EGO] + v.length[1:])
    closing = jnp.where(dx >= 0, v.speed[EGO] - v.speed[1:], v.speed[1:] - v.speed[EGO])
    return jnp.min(jnp.where(in_lane, gap, jnp.inf)), jnp.min(jnp.where(in_lane, _ttc(gap, closing), jnp.inf))
