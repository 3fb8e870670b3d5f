"""A demonstrator that plans with the simulator: the source of bulk demos on the paper's task.

The scripted rule of ``jaxlc.demos.expert`` looks one decision ahead. With the ego's target
speed held within the paper's 20-50 km/h it cannot wait behind the traffic for a gap, so
it must choose a speed that brings it alongside one. The simulator is pure JAX and
deterministic, so every decision this demonstrator rolls the current state forward
``PlannerConfig.horizon`` decisions under ``2 * num_speeds`` plans, vmapped:

* each plan steers the target speed toward one of ``num_speeds`` speeds spread over
  [ego_speed_min, ego_speed_max] (accelerate / brake, one step per decision, then maintain),
  staying in lane or commanding a right lane change first;
* a rollout is the future under that plan, the traffic's IDM and MOBIL reacting to the ego,
  integrated at ``substeps`` steps per decision (coarser than the env's, for speed);
* a plan is safe when its rollout has no collision and keeps every vehicle in the ego's
  lanes at least ``PlannerParams.min_gap`` m and ``min_ttc`` s away.

It changes lanes now when the gap is acceptable now and a change plan is safe: the present
bumper gaps exceed ``ExpertParams``' front and rear margins and the rear vehicle's TTC its
``min_ttc`` (``PlannerConfig.now_checks``) in the target lane and, with ``watch_far_lane``,
the lane beyond it, after the first ``observe_steps`` decisions; the rule's extrapolations
over the change are the rollout's job here. The rear TTC keeps out of the demonstrations the
changes a learner cannot judge from its image: a faster vehicle closing from behind, which
the rollout trusts to brake. Otherwise it takes the first speed command of the safe staying
plan that reaches a gap worth aiming for in the fewest metres (road, not time, is what runs
out): a predicted state whose gaps pass ``ahead_checks``, the rule's checks now and over a
change. Where no plan reaches one within the horizon it takes the slowest safe plan; where
none is safe, the one with the largest margins. It replans every decision, and adds
``ExpertParams``' hesitation and speed noise where given a key, as the rule does.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxlc import actions
from jaxlc.demos.expert import GAP_CHECKS, ExpertParams, gap_checks, human_noise
from jaxlc.sim.dynamics import decide
from jaxlc.sim.params import EnvConfig
from jaxlc.sim.state import EGO, EnvState
from jaxlc.sim.ttc import nearest_margins


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """The planning demonstrator's search (where demos.plan = true) and the `planner`
    reference policy's. Static: a change recompiles."""

    num_speeds: int = 5  # target speeds per plan family, spread over the ego's range
    horizon: int = 16  # decisions each plan is rolled out
    substeps: int = 5  # low-level steps per decision in the rollouts
    # The gap checks (jaxlc.demos.expert.GAP_CHECKS, by index) that a change now must pass:
    # the present front and rear gaps and the rear TTC (the rollout judges the rest) ...
    now_checks: tuple[int, ...] = (0, 3, 5)
    # ... and that a predicted state must pass to count as a gap to aim for: the gaps now and
    # over a change at constant speeds, so that the plans aim for gaps a change can use.
    ahead_checks: tuple[int, ...] = (0, 1, 3, 4)

    def validate(self) -> PlannerConfig:
        for name in ("num_speeds", "horizon", "substeps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"PlannerConfig.{name} must be a positive integer, got {value!r}")
        for name in ("now_checks", "ahead_checks"):
            value = getattr(self, name)
            if not all(isinstance(i, int) and 0 <= i < len(GAP_CHECKS) for i in value):
                raise ValueError(f"PlannerConfig.{name} must be indices into GAP_CHECKS (0-5), got {value!r}")
        return self


@struct.dataclass
class PlannerParams:
    min_gap: jax.Array  # () m of bumper gap a safe rollout keeps to the vehicles in the ego's lanes
    min_ttc: jax.Array  # () s of TTC it keeps to them

    @classmethod
    def default(cls, min_gap: float = 1.0, min_ttc: float = 0.5) -> PlannerParams:
        return cls(min_gap=jnp.asarray(min_gap, jnp.float32), min_ttc=jnp.asarray(min_ttc, jnp.float32))


def acceptable_gap(
    state: EnvState, config: EnvConfig, expert: ExpertParams, checks: tuple[int, ...] = (0, 3)
) -> jax.Array:
    """() bool: a right lane change may begin now by the gap checks ``checks`` (indices into
    ``GAP_CHECKS``), in the target lane and, with ``watch_far_lane``, the lane beyond."""
    v = state.vehicles
    present = jnp.zeros(len(GAP_CHECKS), bool).at[jnp.asarray(checks)].set(True)
    fails = gap_checks(state, config, expert, 1) & present
    far_fails = gap_checks(state, config, expert, 2) & present & (expert.watch_far_lane > 0)
    can_change = ~v.changing[EGO] & (v.lane[EGO] < config.shoulder_lane) & (state.step >= expert.observe_steps)
    return can_change & ~jnp.any(fails) & ~jnp.any(far_fails)


def toward(target_speed: jax.Array, goal: jax.Array, step: jax.Array) -> jax.Array:
    """The speed command (int32) that moves a target speed toward ``goal``."""
    command = jnp.where(target_speed < goal - 0.5 * step, actions.ACCELERATE, actions.MAINTAIN)
    return jnp.where(target_speed > goal + 0.5 * step, actions.BRAKE, command).astype(jnp.int32)


def _rollout(state, goal, change, config, plan_config, expert, planner):
    """One plan rolled out: per decision, whether a gap is acceptable after it (no collision
    so far) and the metres travelled; whether the plan is safe; its worst margins (a score)."""
    params = state.scenario
    coarse = dataclasses.replace(
        config, dt=config.decision_period / plan_config.substeps, substeps=plan_config.substeps
    )
    x0 = state.vehicles.x[EGO]

    def body(carry, t):
        s, crashed, min_gap, min_ttc = carry
        command = toward(s.vehicles.desired_speed[EGO], goal, params.speed_step)
        command = jnp.where(change & (t == 0), actions.LANE_RIGHT, command)
        v, pid, collision = decide(s.vehicles, s.pid_integral, s.step, command, params, coarse)
        s = s.replace(vehicles=v, pid_integral=pid, step=s.step + 1)
        gap, ttc = nearest_margins(v, params, config)
        crashed = crashed | collision
        ok = acceptable_gap(s, config, expert, plan_config.ahead_checks) & ~crashed
        return (s, crashed, jnp.minimum(min_gap, gap), jnp.minimum(min_ttc, ttc)), (ok, v.x[EGO] - x0)

    init = (state, jnp.zeros((), bool), jnp.float32(jnp.inf), jnp.float32(jnp.inf))
    (_, crashed, min_gap, min_ttc), (ok, travelled) = jax.lax.scan(body, init, jnp.arange(plan_config.horizon))
    safe = ~crashed & (min_gap >= planner.min_gap) & (min_ttc >= planner.min_ttc)
    score = jnp.where(crashed, -jnp.inf, jnp.minimum(min_gap, 10.0) + jnp.minimum(min_ttc, 10.0))
    return ok, travelled, safe, score


def planner_action(
    state: EnvState,
    config: EnvConfig = EnvConfig(),
    expert: ExpertParams | None = None,
    plan_config: PlannerConfig = PlannerConfig(),
    planner: PlannerParams | None = None,
    key: jax.Array | None = None,
) -> jax.Array:
    """The planner's decision (int32 in [0, 5)) in the episode's scenario (``state.scenario``).
    ``expert`` gives the gap margins, ``observe_steps``, ``watch_far_lane`` and the noise
    (``key``: as for ``expert_action``)."""
    expert = ExpertParams.default() if expert is None else expert
    planner = PlannerParams.default() if planner is None else planner
    params = state.scenario
    n = plan_config.validate().num_speeds
    speeds = params.ego_speed_min + (params.ego_speed_max - params.ego_speed_min) * jnp.linspace(0.0, 1.0, n)
    goals = jnp.concatenate([speeds, speeds])
    change = jnp.arange(2 * n) >= n  # the second family changes lanes first
    roll = lambda goal, c: _rollout(state, goal, c, config, plan_config, expert, planner)
    ok, travelled, safe, score = jax.vmap(roll)(goals, change)  # (2n, horizon), (2n,) ...
    go = acceptable_gap(state, config, expert, plan_config.now_checks) & jnp.any(safe & change)
    # Staying plans: metres to the first acceptable gap; unsafe ones last, by their margins.
    metres = jnp.min(jnp.where(ok, travelled, jnp.inf), axis=1)
    never = jnp.float32(1e6)
    cost = jnp.where(safe, jnp.minimum(metres, never), 2 * never - jnp.minimum(score, never))
    best = jnp.argmin(jnp.where(change, jnp.inf, cost))
    speed_action = toward(state.vehicles.desired_speed[EGO], goals[best], params.speed_step)
    return human_noise(go, speed_action, expert, key)
