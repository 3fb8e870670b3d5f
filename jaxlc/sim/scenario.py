"""Random initial scenes: the ego centred in lane 0, traffic spread over all lanes.

The spawn window [-spawn_behind, spawn_ahead] of every lane is cut into
``spawn_slots_per_lane`` slots; slots of lane 0 within ``spawn_ego_clearance`` of the ego
are closed. The surrounding vehicles take distinct random slots, at least
``min_vehicles_per_lane`` in every lane (so the ego meets traffic in each lane it
crosses), and a random position inside their slot that keeps 2 m between boxes.
Desired speeds are uniform in [traffic_speed_min, traffic_speed_max]; start speeds are
near them but lowered where needed so that every follower can match its leader's
speed with comfortable braking: traffic never starts on a collision course.

Only ``EnvParams.num_vehicles`` of the vehicles drive (all by default); they take the
best-scored slots, so the per-lane minimum holds among them, and the rest are parked.
A driving vehicle is long (``long_vehicle_length`` x ``long_vehicle_width``) with
probability ``long_vehicle_share`` where the slot ahead of its own is open and free,
and spans both; every other vehicle is a car. ``draw_scenario`` draws an episode's
ScenarioRanges before the scene.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jaxlc.sim.params import RANDOMIZABLE, EnvConfig, EnvParams, undrawn
from jaxlc.sim.state import EGO, VehicleState
from jaxlc.sim.traffic import bumper_gap, find_leaders, vehicle_idm

_SLOT_MARGIN = 1.0  # m kept free at each end of a slot
PARKED_X = -1.0e4  # m, where inactive vehicles wait, far behind the road's start


def spawn_vehicles(key: jax.Array, params: EnvParams, config: EnvConfig) -> VehicleState:
    num_lanes, slots, n = config.num_lanes, config.spawn_slots_per_lane, config.num_vehicles
    k_slot, k_pos, k_v0, k_v = jax.random.split(key, 4)

    slot_len = (params.spawn_behind + params.spawn_ahead) / slots
    slot_start = -params.spawn_behind + slot_len * jnp.arange(slots, dtype=jnp.float32)  # (S,)
    lanes = jnp.arange(num_lanes)[:, None]
    # A slot of the ego's lane is closed if any part of it is within the clearance.
    near_ego = (slot_start + slot_len > -params.spawn_ego_clearance) & (slot_start < params.spawn_ego_clearance)
    open_slot = ~((lanes == 0) & near_ego[None, :])  # (L, S)

    score = jnp.where(open_slot, jax.random.uniform(k_slot, (num_lanes, slots)), -jnp.inf)
    # Guarantee min_vehicles_per_lane per lane: the best open slots of every lane win.
    # (Rank by counting, not argsort: sorting is slow on CPU and this runs at every reset.)
    rank = jnp.sum(score[:, None, :] > score[:, :, None], axis=-1)
    score = score + 2.0 * (rank < config.min_vehicles_per_lane)
    chosen = _top_indices(score.reshape(-1), n)  # (N,) distinct flat slot indices
    lane = (chosen // slots).astype(jnp.int32)
    slot = chosen % slots

    count = jnp.where(params.num_vehicles < 0, n, jnp.minimum(params.num_vehicles, n))
    active = jnp.arange(n) < count  # _top_indices lists the best-scored slots first
    # Long vehicles also take the slot ahead of their own where it is open and free.
    flat_open = open_slot.reshape(-1)
    taken = jnp.zeros(num_lanes * slots, bool).at[chosen].set(active)
    ahead = jnp.minimum(chosen + 1, num_lanes * slots - 1)
    room = (slot < slots - 1) & flat_open[ahead] & ~taken[ahead]
    is_long = active & room & jax.random.bernoulli(jax.random.fold_in(key, 1), params.long_vehicle_share, (n,))
    length = jnp.where(is_long, params.long_vehicle_length, params.vehicle_length)
    width = jnp.where(is_long, params.long_vehicle_width, params.vehicle_width)
    span = jnp.where(is_long, 2.0, 1.0)

    free = slot_len * span - length - 2.0 * _SLOT_MARGIN
    x = slot_start[slot] + _SLOT_MARGIN + 0.5 * length + free * jax.random.uniform(k_pos, (n,))
    x = jnp.where(active, x, PARKED_X)
    desired = jax.random.uniform(k_v0, (n,), minval=params.traffic_speed_min, maxval=params.traffic_speed_max)
    jitter = jax.random.uniform(k_v, (n,), minval=1.0 - params.traffic_initial_speed_jitter, maxval=1.0)

    cat = lambda e, t: jnp.concatenate([jnp.asarray(e, t.dtype).reshape(1), t])
    lane_all = cat(0, lane)
    v = VehicleState(
        x=cat(0.0, x),
        y=lane_all.astype(jnp.float32) * params.lane_width,
        speed=cat(params.ego_initial_speed, desired * jitter),
        lateral_speed=jnp.zeros(n + 1, jnp.float32),
        desired_speed=cat(params.ego_initial_speed, desired),
        lane=lane_all,
        target_lane=lane_all,
        lane_change_elapsed=jnp.full(n + 1, 1e3, jnp.float32),
        length=cat(params.vehicle_length, length),
        width=cat(params.vehicle_width, width),
        active=cat(True, active),
        long=cat(False, is_long),
    )
    return _consistent_speeds(v, params, config)


def _top_indices(score: jax.Array, k: int) -> jax.Array:
    """Indices of the k largest scores, by counting ranks: no sort (slow on CPU).

    Ties are broken by index, so the ranks are a permutation and each pick is unique.
    """
    i = jnp.arange(score.shape[0])
    beats = (score[None, :] > score[:, None]) | ((score[None, :] == score[:, None]) & (i[None, :] < i[:, None]))
    rank = jnp.sum(beats, axis=1)  # [i]: how many come before i; 0 for the largest
    hit = rank[None, :] == jnp.arange(k)[:, None]  # (k, M), one True per row
    return jnp.sum(jnp.where(hit, i, 0), axis=1)


def _consistent_speeds(v: VehicleState, params: EnvParams, config: EnvConfig) -> VehicleState:
    """Cap start speeds at  v_leader + sqrt(2 b (gap - s0)),  along every chain of followers.

    Each capped speed is f_i(v_leader) = min(a_i, v_leader + b_i); compositions of such
    maps keep that form, so pointer jumping settles chains of any length in
    ceil(log2 V) rounds. The ego keeps its start speed (its IDM brakes if it must).
    """
    leader, has_leader = find_leaders(v, params, config)
    idm = vehicle_idm(params, config)
    gap = bumper_gap(v, jnp.arange(v.num), leader)
    limited = has_leader & (jnp.arange(v.num) != EGO)
    a = v.speed
    b = jnp.where(limited, jnp.sqrt(2.0 * idm.comfort_decel * jnp.maximum(gap - idm.min_gap, 0.0)), jnp.inf)
    ptr = jnp.where(limited, leader, jnp.arange(v.num))
    for _ in range(max(1, math.ceil(math.log2(v.num)))):
        a = jnp.minimum(a, a[ptr] + b)
        b = b + b[ptr]
        ptr = ptr[ptr]
    return v.replace(speed=a)


def draw_scenario(key: jax.Array, params: EnvParams) -> EnvParams:
    """An episode's scenario: ``params`` with every range of ``params.randomize`` drawn
    (uniform; ``num_vehicles`` a uniform integer of [low, high]). Unset ranges (empty:
    low > high) leave their field exactly as it is."""
    keys = dict(zip(RANDOMIZABLE, jax.random.split(key, len(RANDOMIZABLE))))

    def draw(name, base):
        pair = getattr(params.randomize, name)
        lo, hi = pair
        u = jax.random.uniform(keys[name])
        if name == "num_vehicles":
            value = jnp.minimum(jnp.floor(lo + (hi - lo + 1.0) * u), hi).astype(base.dtype)
        else:
            value = (lo + (hi - lo) * u).astype(base.dtype)
        return jnp.where(undrawn(pair), base, value)

    fields = [name for name in RANDOMIZABLE if name != "traffic_time_headway"]
    drawn = {name: draw(name, getattr(params, name)) for name in fields}
    idm = params.traffic_idm
    headway = draw("traffic_time_headway", jnp.asarray(idm.time_headway))
    return params.replace(**drawn, traffic_idm=idm.replace(time_headway=headway))
