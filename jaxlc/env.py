"""The lane-change environment with gymnax 1.0 call conventions.

    env = LaneChangeEnv()                       # static sizes in a frozen EnvConfig
    params = env.default_params                 # traced EnvParams, vmappable
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

``params`` describe the scenarios: each reset draws the episode's own from them
(``EnvParams.randomize``; by default it is ``params`` itself) and keeps it in
``state.scenario``, which every later step of the episode simulates.

``step`` resets finished episodes itself; ``info["final_observation"]`` keeps the
observation the episode ended on, and every other ``info`` entry describes the step
that was taken (before the reset). While an episode goes on it equals the returned
observation, except that under jit XLA may fuse the render into both stacks and round
a few pixels one grey level apart (eager execution is exact); forcing one copy would
keep XLA from fusing the render, which slows every step, so it is not done. Nothing here is
jitted: jit, vmap and scan at the call site.

Episode outcome, checked after every decision:

* success - the ego is in the shoulder lane, its lane change finished, within
  ``success_lateral_tolerance`` of the lane centre and ``success_heading_tolerance`` of
  straight, without a collision, before it has travelled ``goal_distance`` (checked at
  decision resolution, 0.5 s);
* collision - the ego's box overlapped a surrounding vehicle at any 0.02 s substep;
* failure - the ego has travelled ``goal_distance`` without success.
Each of the three terminates the episode; ``max_steps`` decisions truncate it.

Reward (weights in EnvParams; the paper's four terms, Eq. 9):

    r = reward_lane * (lane after - lane before)          # +1 per lane toward the shoulder
      + reward_collision * collision                      # -10 once
      - reward_ttc * min(1 / TTC_front, ttc_inverse_cap)  # -0.2 at most, per decision
      - reward_ttc * min(1 / TTC_rear,  ttc_inverse_cap)

The lane term is a difference of the lane index, so a return's lane part is the net
number of lanes gained: going left and right again earns nothing. Collisions cost more
than the whole task pays (+3), so no return with a collision beats a safe one. The TTC
terms are small (a TTC of 1 s or less costs 0.2 per decision) so that they shape the
approach to gaps without outweighing the goal.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jaxlc import actions, spaces
from jaxlc.framestack import push_frame, push_or_restart, repeat_frame
from jaxlc.render import render_bev, render_rgb
from jaxlc.sim.dynamics import decide, traffic_collisions
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.scenario import draw_scenario, spawn_vehicles
from jaxlc.sim.state import EGO, EnvState, VehicleState
from jaxlc.sim.traffic import lane_of
from jaxlc.sim.ttc import ttc_front_rear


@dataclasses.dataclass(frozen=True)
class LaneChangeEnv:
    """Pure-functional lane-change task. Hashable, so it can be a static jit argument."""

    config: EnvConfig = EnvConfig()

    def __post_init__(self):
        self.config.validate()

    # --- gymnax-style metadata -----------------------------------------------------------
    @property
    def default_params(self) -> EnvParams:
        return EnvParams.default()

    @property
    def num_actions(self) -> int:
        return actions.NUM_ACTIONS

    @property
    def observation_shape(self) -> tuple[int, int, int]:
        return self.config.obs_shape

    @property
    def name(self) -> str:
        return "jaxlc-LaneChange-v0"

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        """The stacked BEV frames, (H, W, K) uint8 (gymnax signature: params unused)."""
        return spaces.Box(0, 255, self.observation_shape, jnp.uint8)

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        """The five decisions of ``jaxlc.actions``."""
        return spaces.Discrete(self.num_actions)

    # --- core API ----------------------------------------------------------------------------
    def reset(self, key: jax.Array, params: EnvParams | None = None) -> tuple[jax.Array, EnvState]:
        return self.reset_env(key, self.default_params if params is None else params)

    def step(
        self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams | None = None
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One decision; finished episodes restart from a fresh scene drawn from ``key``."""
        params = self.default_params if params is None else params
        stepped, frame, reward, terminated, truncated, info = self._decide(state, action)
        done = terminated | truncated
        # The decision is deterministic; the key draws the scene that replaces a finished
        # episode. It is drawn every step (under vmap both branches run anyway), only its
        # first frame is rendered, and the stack is pushed or restarted in one pass.
        scenario, fresh_vehicles, fresh_frame = self._initial_scene(key, params)
        fresh = self._episode_start(scenario, fresh_vehicles, stepped.frames)  # its stack is set below
        next_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), fresh, stepped)
        next_state = next_state.replace(frames=push_or_restart(state.frames, frame, done, fresh_frame))
        info["final_observation"] = stepped.frames
        return next_state.frames, next_state, reward, terminated, truncated, info

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        scenario, vehicles, frame = self._initial_scene(key, params)
        state = self._episode_start(scenario, vehicles, repeat_frame(frame, self.config.frame_stack))
        return state.frames, state

    def _initial_scene(self, key: jax.Array, params: EnvParams) -> tuple[EnvParams, VehicleState, jax.Array]:
        """An episode's scenario, its freshly spawned scene and first frame (H, W)
        (everyone is lane-centred)."""
        # The scene takes ``key`` itself and the scenario a key folded from it, so drawing
        # ranges leaves the scene's randomness alone: a fixed scenario and a drawn one of the
        # same values spawn the same scene.
        scenario = draw_scenario(jax.random.fold_in(key, 2), params)
        vehicles = spawn_vehicles(key, scenario, self.config)
        return scenario, vehicles, render_bev(vehicles, scenario, self.config, lane_aligned=True)

    @staticmethod
    def _episode_start(scenario: EnvParams, vehicles: VehicleState, frames: jax.Array) -> EnvState:
        zero = jnp.zeros((), jnp.int32)
        return EnvState(
            vehicles=vehicles,
            scenario=scenario,
            pid_integral=jnp.zeros((), jnp.float32),
            frames=frames,
            step=zero,
            ego_lane_index=zero,
        )

    def step_env(
        self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One decision without the automatic reset (``key`` and ``params`` are unused: the
        step is deterministic, and simulates the episode's ``state.scenario``)."""
        del key, params
        next_state, _, reward, terminated, truncated, info = self._decide(state, action)
        return next_state.frames, next_state, reward, terminated, truncated, info

    def _decide(self, state: EnvState, action: jax.Array):
        """Advance one decision of the episode's scenario: (next state, its new frame
        (H, W), reward, terminated, truncated, info). The next state's stack already
        holds the new frame."""
        cfg, params = self.config, state.scenario
        v, pid_integral, collision = decide(state.vehicles, state.pid_integral, state.step, action, params, cfg)

        frame = render_bev(v, params, cfg)
        lane = lane_of(v.y[EGO], params, cfg)
        ttc_front, ttc_rear = ttc_front_rear(v, params, cfg)
        heading = v.heading[EGO]
        shoulder_y = cfg.shoulder_lane * params.lane_width
        distance = v.x[EGO]  # the ego starts at x = 0
        success = (
            (lane == cfg.shoulder_lane)
            & ~v.changing[EGO]
            & (jnp.abs(v.y[EGO] - shoulder_y) < params.success_lateral_tolerance)
            & (jnp.abs(heading) < params.success_heading_tolerance)
            & (distance < params.goal_distance)
            & ~collision
        )
        failure = (distance >= params.goal_distance) & ~success & ~collision
        terminated = success | collision | failure
        step = state.step + 1
        truncated = (step >= params.max_steps) & ~terminated

        inv_ttc = lambda t: jnp.minimum(1.0 / t, params.ttc_inverse_cap)
        reward = (
            params.reward_lane * (lane - state.ego_lane_index).astype(jnp.float32)
            + params.reward_collision * collision.astype(jnp.float32)
            - params.reward_ttc * (inv_ttc(ttc_front) + inv_ttc(ttc_rear))
        )
        frames = push_frame(state.frames, frame)
        next_state = state.replace(vehicles=v, pid_integral=pid_integral, frames=frames, step=step, ego_lane_index=lane)
        info = {
            "collision": collision,
            "success": success,
            "failure": failure,
            "lateral_position": v.y[EGO],
            "distance": distance,
            "ego_speed": v.speed[EGO],
            "ego_lateral_speed": v.lateral_speed[EGO],
            "target_speed": v.desired_speed[EGO],
            "lane": lane,
            "traffic_speed": jnp.sum(jnp.where(v.active, v.speed, 0.0)[1:]) / jnp.sum(v.active[1:]),
            "ttc_front": ttc_front,
            "ttc_rear": ttc_rear,
            "traffic_collision": traffic_collisions(v),
            "episode_length": step,
        }
        return next_state, frame, reward, terminated, truncated, info

    # --- rendering ---------------------------------------------------------------------------
    def render_rgb(self, state: EnvState, params: EnvParams | None = None, collided=False) -> jax.Array:
        """Colour scene render of the episode's scenario, (render_height, render_width, 3)
        uint8 (``params`` is unused: the state holds its scenario)."""
        del params
        return render_rgb(state.vehicles, state.scenario, self.config, collided)
