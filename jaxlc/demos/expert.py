"""A rule-based driver on the simulator's privileged state: the source of bulk demos.

Each decision it looks at the lane to its right (the next lane toward the shoulder):

* gap acceptance - the nearest vehicles ahead of and behind the ego in that lane
  (vehicles changing into it count) are extrapolated at constant speed over one lane
  change; both bumper gaps must stay above ``margin + headway * speed`` and both TTCs
  above ``min_ttc`` throughout. Then it commands the change.
* speed adjustment - otherwise it opens or reaches a gap: it brakes to drop behind a
  slower vehicle alongside ahead or to let a faster one from behind pass, and
  accelerates to pull clear of a slower one alongside behind.
* no lane change in the first ``observe_steps`` decisions of an episode: the learner's
  first observation is one frame repeated (no speeds in it), and a demonstrator that
  changes lanes at once, on speeds only it can know, teaches the learner to gamble;
  with ``observe_steps`` >= 1 the demonstrator, like a human, looks before it moves;
* with ``watch_far_lane`` = 1, the vehicles of the lane beyond the target lane must pass
  the same checks: any of them may begin its own change into the target lane at the
  same decision, and for its first second that change shows as less than half a pixel
  row of lateral motion in the learner's image (the scripted expert would otherwise see
  it at once, from the lane the vehicle reserves);
* ``reads_intent`` = 0 is a diagnostic: the expert then sees a lane-changing vehicle in
  its target lane only once the box overlaps it, as an image shows it (with the exact
  speeds still), which tells how much of the learners' collisions that alone explains;
* no new command while a change is under way; in the shoulder lane and during changes
  it only steers its target speed toward ``cruise_speed``, or ``goal_distance /
  cruise_time`` where that is slower (a short road leaves fewer metres per gap). When the
  distance left before the deadline gets short for the lanes still to cross, it slows
  down to buy time.

It only returns the five environment actions; ``env.step`` does the rest. With
``hesitation`` > 0 an acceptable change is postponed with that probability at each
decision (a geometric reaction delay), and with ``speed_noise`` > 0 a random speed
command replaces a "maintain" now and then: both keep it safe but make the
demonstrations inconsistent, like a human's.
"""

from __future__ import annotations

from types import MappingProxyType

import jax
import jax.numpy as jnp
from flax import struct

from jaxlc import actions
from jaxlc.sim.params import KMH, EnvConfig
from jaxlc.sim.state import EGO, EnvState
from jaxlc.sim.traffic import footprint_lanes, occupancy

# The scripted demonstrator's behaviour (SI units), the one copy: ExpertParams.default() is
# these, and the run config's [teacher] gaps default to them (jaxlc.config reads this dict).
DEFAULTS = MappingProxyType(
    {
        "front_margin": 2.0,
        "rear_margin": 3.0,
        "headway": 0.3,
        "min_ttc": 3.0,
        "cruise_speed": 6.0,
        "cruise_time": 40.0,
        "min_speed": 12.0 * KMH,
        "max_speed": 46.0 * KMH,
        "deadline_margin": 20.0,
        "hesitation": 0.0,
        "speed_noise": 0.0,
        "observe_steps": 0,
        "watch_far_lane": 0.0,
        "reads_intent": 1.0,
    }
)
# What ExpertParams.human_like() changes: slower to react (a mean delay of 1 s once a gap is
# acceptable) and less consistent.
HUMAN_LIKE = MappingProxyType({"hesitation": 0.5, "speed_noise": 0.1})


@struct.dataclass
class ExpertParams:
    front_margin: jax.Array  # () m of bumper gap kept to the target lane's front vehicle
    rear_margin: jax.Array  # () m kept to its rear vehicle
    headway: jax.Array  # () s, gaps grow with speed by this much
    min_ttc: jax.Array  # () s, both TTCs in the target lane must stay above it
    cruise_speed: jax.Array  # () m/s, target speed when nothing else matters ...
    cruise_time: jax.Array  # () s: ... but at most goal_distance / cruise_time (slower on shorter roads)
    min_speed: jax.Array  # () m/s, it never brakes below this
    max_speed: jax.Array  # () m/s, nor accelerates above this
    deadline_margin: jax.Array  # () m kept in hand before the goal distance
    hesitation: jax.Array  # () probability of postponing an acceptable change
    speed_noise: jax.Array  # () probability of a random speed command instead of maintain
    observe_steps: jax.Array  # () int32 decisions of each episode before its first lane change
    watch_far_lane: jax.Array  # () 1: vehicles in the lane beyond the target lane must leave a gap too (0: ignored)
    reads_intent: jax.Array  # () 1: a vehicle is in the lane it changes into from the start (0: once its box is)

    @classmethod
    def default(cls, **overrides: float | bool) -> ExpertParams:
        """The demonstrator (``DEFAULTS``), with ``overrides`` by field name (numbers or
        bools; observe_steps as int32, the rest float32)."""
        unknown = sorted(set(overrides) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"ExpertParams has no field {unknown[0]!r}; fields: {', '.join(DEFAULTS)}")
        values = {**DEFAULTS, **overrides}
        dtype = lambda name: jnp.int32 if name == "observe_steps" else jnp.float32
        return cls(**{k: jnp.asarray(float(v) if isinstance(v, bool) else v, dtype(k)) for k, v in values.items()})

    @classmethod
    def human_like(cls, **overrides: float | bool) -> ExpertParams:
        """The demonstrator with ``HUMAN_LIKE``'s hesitation and speed noise (``overrides``
        as for ``default``, over both)."""
        return cls.default(**{**HUMAN_LIKE, **overrides})


def target_lane_gaps(state: EnvState, config: EnvConfig, lanes_over: int = 1, reads_intent: jax.Array | bool = True):
    """Front and rear neighbours of the ego in the lane ``lanes_over`` to its right (1:
    the target lane; 2: the lane beyond it, none when there is no such lane). A vehicle
    changing lanes is in its target lane from the start of its change (it reserves it) or,
    where ``reads_intent`` is false, only once its box overlaps that lane.

    Returns (front_gap, front_speed, has_front, rear_gap, rear_speed, has_rear); gaps in
    metres bumper to bumper (negative when alongside).
    """
    v, params = state.vehicles, state.scenario
    lane = v.lane[EGO] + lanes_over
    exists = lane < config.num_lanes
    seen = jnp.where(
        jnp.asarray(reads_intent) > 0, occupancy(v, params, config)["seen"], footprint_lanes(v, params, config)
    )
    in_lane = seen[1:, jnp.clip(lane, 0, config.num_lanes - 1)] & exists  # (N,)
    dx = v.x[1:] - v.x[EGO]
    front = in_lane & (dx >= 0)
    rear = in_lane & (dx < 0)
    i_front = jnp.argmin(jnp.where(front, dx, jnp.inf))
    i_rear = jnp.argmax(jnp.where(rear, dx, -jnp.inf))
    speed, reach = v.speed[1:], 0.5 * (v.length[EGO] + v.length[1:])  # (N,), centre to centre at contact
    return (
        dx[i_front] - reach[i_front],
        speed[i_front],
        jnp.any(front),
        -dx[i_rear] - reach[i_rear],
        speed[i_rear],
        jnp.any(rear),
    )


GAP_CHECKS = ("front gap", "front gap over the change", "front TTC", "rear gap", "rear gap over the change", "rear TTC")


def gap_checks(state: EnvState, config: EnvConfig, expert: ExpertParams, lanes_over: int = 1) -> jax.Array:
    """(6,) bool, which gap-acceptance checks (``GAP_CHECKS``) fail in the lane to the right
    (or, with ``lanes_over`` = 2, against the vehicles of the lane beyond it).

    A gap is accepted when none fails: the front and rear bumper gaps above their margins
    now, and above margin + headway * speed over one lane change at constant speeds, and
    both TTCs above ``min_ttc``. A check of a missing neighbour never fails."""
    return _gaps_and_checks(state, config, expert, lanes_over)[1]


def _gaps_and_checks(state: EnvState, config: EnvConfig, expert: ExpertParams, lanes_over: int):
    """``target_lane_gaps`` of that lane and its failed ``gap_checks``, the gaps found once."""
    speed = state.vehicles.speed[EGO]
    horizon = state.scenario.ego_lane_change_duration
    gaps = target_lane_gaps(state, config, lanes_over, expert.reads_intent)
    front_gap, front_speed, has_front, rear_gap, rear_speed, has_rear = gaps
    # Constant-speed extrapolation over one lane change: the smallest gap it reaches.
    worst_front = front_gap + jnp.minimum(0.0, (front_speed - speed) * horizon)
    worst_rear = rear_gap + jnp.minimum(0.0, (speed - rear_speed) * horizon)
    ttc_ok = lambda gap, closing: (closing <= 0) | (gap > expert.min_ttc * closing)
    front_ok = jnp.stack(
        [
            front_gap > expert.front_margin,
            worst_front > expert.front_margin + expert.headway * speed,
            ttc_ok(front_gap, speed - front_speed),
        ]
    )
    rear_ok = jnp.stack(
        [
            rear_gap > expert.rear_margin,
            worst_rear > expert.rear_margin + expert.headway * rear_speed,
            ttc_ok(rear_gap, rear_speed - speed),
        ]
    )
    return gaps, jnp.concatenate([has_front & ~front_ok, has_rear & ~rear_ok])


def expert_action(
    state: EnvState,
    config: EnvConfig = EnvConfig(),
    expert: ExpertParams | None = None,
    key: jax.Array | None = None,
) -> jax.Array:
    """The expert's decision (int32 in [0, 5)) in the episode's scenario (``state.scenario``).
    ``key`` is needed only when the expert is human-like (hesitation or speed noise);
    without it those options are off."""
    expert = ExpertParams.default() if expert is None else expert
    v, params = state.vehicles, state.scenario
    speed = v.speed[EGO]
    target_speed = v.desired_speed[EGO]
    horizon = params.ego_lane_change_duration
    (_, front_speed, _, _, rear_speed, _), fails = _gaps_and_checks(state, config, expert, 1)
    front_ok, rear_ok = ~jnp.any(fails[:3]), ~jnp.any(fails[3:])
    # The lane beyond the target lane: a vehicle there may begin its own change into the
    # same gap at the same decision, before the image shows any lateral motion.
    (_, far_front_speed, _, _, far_rear_speed, _), far_fails = _gaps_and_checks(state, config, expert, 2)
    far_fails = far_fails & (expert.watch_far_lane > 0)
    far_front_ok, far_rear_ok = ~jnp.any(far_fails[:3]), ~jnp.any(far_fails[3:])
    # Where only the far lane blocks, the speed rules below react to its vehicle.
    front_speed = jnp.where(front_ok, far_front_speed, front_speed)
    rear_speed = jnp.where(rear_ok, far_rear_speed, rear_speed)
    front_ok, rear_ok = front_ok & far_front_ok, rear_ok & far_rear_ok
    can_change = ~v.changing[EGO] & (v.lane[EGO] < config.shoulder_lane) & (state.step >= expert.observe_steps)
    go = can_change & front_ok & rear_ok

    # Speed: open or reach a gap when blocked, otherwise cruise.
    step = params.speed_step
    slower = lambda: target_speed - step >= expert.min_speed
    faster = lambda: target_speed + step <= expert.max_speed
    blocked_by_rear = can_change & ~rear_ok
    blocked_by_front = can_change & ~front_ok
    want_brake = (blocked_by_front & (front_speed <= speed + 0.5)) | (blocked_by_rear & (rear_speed > speed))
    want_accel = blocked_by_rear & (rear_speed <= speed) & front_ok
    # Deadline: time left for the lanes still to cross shrinks with speed; slow down.
    lanes_left = (config.shoulder_lane - v.lane[EGO]).astype(jnp.float32) - v.changing[EGO].astype(jnp.float32)
    distance_left = params.goal_distance - v.x[EGO] - expert.deadline_margin
    short_of_room = can_change & (lanes_left * horizon * speed > distance_left)
    want_brake = want_brake | short_of_room
    cruise = jnp.minimum(expert.cruise_speed, params.goal_distance / expert.cruise_time)
    cruise_brake = target_speed > cruise + 0.5 * step
    cruise_accel = target_speed < cruise - 0.5 * step
    free = ~want_brake & ~want_accel
    speed_action = jnp.select(
        [want_brake & slower(), want_accel & faster(), free & cruise_brake, free & cruise_accel & faster()],
        [actions.BRAKE, actions.ACCELERATE, actions.BRAKE, actions.ACCELERATE],
        actions.MAINTAIN,
    )

    return human_noise(go, speed_action, expert, key)


def human_noise(go: jax.Array, speed_action: jax.Array, expert: ExpertParams, key: jax.Array | None) -> jax.Array:
    """The decision (int32): a right lane change where ``go``, else ``speed_action``; with a
    ``key``, ``expert``'s hesitation postpones the change and its speed noise replaces a
    "maintain" by a random speed command (without one, neither)."""
    if key is not None:
        k_hesitate, k_noise, k_choice = jax.random.split(key, 3)
        go = go & ~jax.random.bernoulli(k_hesitate, expert.hesitation)
        noisy = (speed_action == actions.MAINTAIN) & jax.random.bernoulli(k_noise, expert.speed_noise)
        random_speed = jnp.where(jax.random.bernoulli(k_choice), actions.ACCELERATE, actions.BRAKE)
        speed_action = jnp.where(noisy, random_speed, speed_action)
    return jnp.where(go, actions.LANE_RIGHT, speed_action).astype(jnp.int32)
