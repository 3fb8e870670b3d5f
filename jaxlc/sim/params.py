"""Static configuration and traced parameters of the lane-change scenario.

``EnvConfig`` holds everything that fixes array shapes or loop lengths: it is a frozen,
hashable dataclass passed as a static argument. ``EnvParams`` holds every number that
may differ between environments or sweep members: it is a pytree of arrays, so a batch
of parameter sets can be ``jax.vmap``-ed like any other input.

Defaults reproduce the paper (Wu et al., Section III): a straight 4-lane road of 3.5 m
lanes, 15 IDM vehicles with desired speeds of 20-50 km/h, decisions every 0.5 s tracked
at 0.02 s, the shoulder lane to be reached within 240 m, an 80 x 45 x 4 BEV state.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlc.sim.idm import IDMParams
from jaxlc.sim.lateral import PEAK_SPEED_FACTOR

KMH = 1.0 / 3.6  # m/s per km/h


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static sizes of the scenario. Changing any field recompiles."""

    num_lanes: int = 4  # lane 0 is the leftmost, num_lanes - 1 the shoulder lane (the goal)
    # Surrounding vehicles the arrays hold (the ego is extra): EnvParams.num_vehicles of
    # them drive, the rest are parked off the road.
    num_vehicles: int = 15
    dt: float = 0.02  # s, low-level step
    substeps: int = 25  # low-level steps per decision (0.5 s)
    obs_height: int = 45  # pixels across the road
    obs_width: int = 80  # pixels along the road
    frame_stack: int = 4  # frames per observation, 0.5 s apart, oldest first
    bev_ahead: float = 50.0  # m shown ahead of the ego's centre
    bev_behind: float = 30.0  # m shown behind it
    bev_lateral: float = 28.0  # m shown across the road, centred on the ego
    # Row 0 of the BEV becomes a gauge of the distance left to the goal: lit from the left
    # over (goal_distance - distance travelled) / goal_gauge of its width. The exit marker
    # enters the view only bev_ahead m before the goal, so with goal distances that vary
    # the frame alone does not say how much road is left. 0: no gauge (the paper's BEV).
    goal_gauge: float = 0.0  # m of distance left that the full row stands for
    spawn_slots_per_lane: int = 16  # spawn positions are slots of the spawn window
    min_vehicles_per_lane: int = 2  # every lane gets at least this many vehicles
    render_width: int = 720  # pixels of the colour scene render
    render_height: int = 160  # pixels across it
    render_ahead: float = 80.0  # m of road shown ahead of the ego in the colour render
    render_behind: float = 40.0  # m behind the ego

    @property
    def decision_period(self) -> float:
        return self.dt * self.substeps

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        return (self.obs_height, self.obs_width, self.frame_stack)

    @property
    def shoulder_lane(self) -> int:
        return self.num_lanes - 1

    def validate(self) -> EnvConfig:
        """Raise ValueError naming the first inconsistent field."""
        positive_ints = (
            "num_lanes",
            "num_vehicles",
            "substeps",
            "obs_height",
            "obs_width",
            "frame_stack",
            "spawn_slots_per_lane",
            "render_width",
            "render_height",
        )
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"EnvConfig.{name} must be a positive integer, got {value!r}")
        positive = (
            "dt",
            "bev_ahead",
            "bev_behind",
            "bev_lateral",
            "render_ahead",
            "render_behind",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"EnvConfig.{name} must be a positive finite number, got {value!r}")
        if not (isinstance(self.goal_gauge, (int, float)) and math.isfinite(self.goal_gauge) and self.goal_gauge >= 0):
            raise ValueError(
                f"EnvConfig.goal_gauge must be a finite number >= 0 (0: no gauge), got {self.goal_gauge!r}"
            )
        if self.num_lanes < 2:
            raise ValueError(f"EnvConfig.num_lanes must be at least 2 for a lane change, got {self.num_lanes}")
        if self.min_vehicles_per_lane < 0 or self.min_vehicles_per_lane * self.num_lanes > self.num_vehicles:
            raise ValueError(
                f"EnvConfig.min_vehicles_per_lane={self.min_vehicles_per_lane} times num_lanes={self.num_lanes} "
                f"exceeds num_vehicles={self.num_vehicles}"
            )
        # Lane 0 loses the slots around the ego; the rest must hold every vehicle.
        usable = self.spawn_slots_per_lane * (self.num_lanes - 1) + self.spawn_slots_per_lane // 2
        if self.num_vehicles > usable:
            raise ValueError(
                f"EnvConfig.num_vehicles={self.num_vehicles} does not fit on the road: at most about {usable} "
                f"spawn slots ({self.spawn_slots_per_lane} per lane, some of lane 0 kept free around the ego); "
                f"raise spawn_slots_per_lane or lower num_vehicles"
            )
        if self.min_vehicles_per_lane > self.spawn_slots_per_lane // 2:
            raise ValueError(
                f"EnvConfig.min_vehicles_per_lane={self.min_vehicles_per_lane} exceeds the free slots of lane 0 "
                f"(about {self.spawn_slots_per_lane // 2})"
            )
        return self


# The scenario quantities that ScenarioRanges can draw per episode (EnvParams field names,
# and two of the traffic's IDM and MOBIL behaviour).
RANDOMIZABLE = (
    "lane_width",
    "vehicle_length",
    "goal_distance",
    "num_vehicles",
    "long_vehicle_share",
    "long_vehicle_length",
    "traffic_time_headway",
    "mobil_politeness",
)


# An empty range: nothing drawn. Not NaN: values must compare equal to themselves (a
# multi-process run checks that every process replicates the same params).
OFF = (math.inf, -math.inf)


def undrawn(pair):
    """Whether a (..., 2) [low, high] range is empty (OFF): nothing drawn. NumPy or traced."""
    return pair[..., 0] > pair[..., 1]


@struct.dataclass
class ScenarioRanges:
    """Per-episode randomisation: each field is (2,) float32 [low, high], drawn uniformly
    at every reset (``num_vehicles``: an integer in [low, high]); [inf, -inf] (the default,
    ``OFF``) keeps the EnvParams value. ``traffic_time_headway`` draws the IDM headway T of all traffic."""

    lane_width: jax.Array  # (2,) m
    vehicle_length: jax.Array  # (2,) m, cars (the ego included)
    goal_distance: jax.Array  # (2,) m
    num_vehicles: jax.Array  # (2,) active surrounding vehicles, integers
    long_vehicle_share: jax.Array  # (2,) probability that a surrounding vehicle is long
    long_vehicle_length: jax.Array  # (2,) m
    traffic_time_headway: jax.Array  # (2,) s
    mobil_politeness: jax.Array  # (2,)

    @classmethod
    def none(cls, **ranges: tuple[float, float]) -> ScenarioRanges:
        """Nothing drawn, but for ``ranges`` by field name: (low, high) pairs."""
        unknown = sorted(set(ranges) - set(RANDOMIZABLE))
        if unknown:
            raise TypeError(f"ScenarioRanges has no field {unknown[0]!r}; fields: {', '.join(RANDOMIZABLE)}")
        pair = lambda name: jnp.asarray(ranges.get(name, OFF), jnp.float32).reshape(2)
        return cls(**{name: pair(name) for name in RANDOMIZABLE})

    def active(self) -> dict[str, tuple[float, float]]:
        """The ranges that draw (concrete values only): {name: (low, high)}."""
        out = {}
        for name in RANDOMIZABLE:
            pair = np.asarray(getattr(self, name), np.float64).reshape(-1, 2)[0]
            if not undrawn(pair):
                out[name] = (float(pair[0]), float(pair[1]))
        return out


@struct.dataclass
class EnvParams:
    """Traced scenario parameters (all float32/int32 arrays; vmappable)."""

    lane_width: jax.Array  # () m
    vehicle_length: jax.Array  # () m, cars: the ego, and the traffic that is not long
    vehicle_width: jax.Array  # () m
    long_vehicle_share: jax.Array  # () probability that a surrounding vehicle is long (truck, bus)
    long_vehicle_length: jax.Array  # () m
    long_vehicle_width: jax.Array  # () m
    num_vehicles: jax.Array  # () int32 surrounding vehicles on the road, at most EnvConfig.num_vehicles; -1: all
    traffic_idm: IDMParams  # IDM of the surrounding vehicles, fields () or (num_vehicles,)
    ego_idm: IDMParams  # IDM that tracks the ego's target speed, fields ()
    traffic_speed_min: jax.Array  # () m/s, desired speeds are uniform in [min, max]
    traffic_speed_max: jax.Array  # () m/s
    traffic_initial_speed_jitter: jax.Array  # () initial speed = desired * U(1 - jitter, 1)
    spawn_behind: jax.Array  # () m, spawn window starts this far behind the ego
    spawn_ahead: jax.Array  # () m, and ends this far ahead
    spawn_ego_clearance: jax.Array  # () m, no vehicle spawns this close to the ego in its lane
    ego_initial_speed: jax.Array  # () m/s, also the initial target speed
    ego_speed_min: jax.Array  # () m/s, bounds of the target speed
    ego_speed_max: jax.Array  # () m/s
    speed_step: jax.Array  # () m/s, target-speed change of accelerate / brake
    ego_lane_change_duration: jax.Array  # () s
    traffic_lane_change_duration: jax.Array  # () s
    pid_kp: jax.Array  # () 1/s^2, lateral PID of the ego
    pid_ki: jax.Array  # () 1/s^3
    pid_kd: jax.Array  # () 1/s
    max_lateral_accel: jax.Array  # () m/s^2
    mobil_politeness: jax.Array  # () p in MOBIL's incentive criterion
    mobil_threshold: jax.Array  # () m/s^2, minimum advantage to change lane
    mobil_safe_decel: jax.Array  # () m/s^2, most braking a change may impose on the new follower
    mobil_cooldown: jax.Array  # () s since the start of a vehicle's last change before the next
    goal_distance: jax.Array  # () m, shoulder lane must be reached within this distance
    success_lateral_tolerance: jax.Array  # () m from the shoulder lane centre
    success_heading_tolerance: jax.Array  # () rad
    max_steps: jax.Array  # () int32 decisions before truncation
    reward_lane: jax.Array  # () per lane gained toward the shoulder (minus per lane lost)
    reward_collision: jax.Array  # () added once on collision (negative)
    reward_ttc: jax.Array  # () weight of -1/TTC for front and for rear
    ttc_inverse_cap: jax.Array  # () 1/s, 1/TTC is capped at this value
    bev_signal_width: jax.Array  # () m, a lane-changing traffic box is drawn this much wider toward its
    # target lane in the BEV (its turn signal); 0 = the paper's BEV, which shows no intentions
    randomize: ScenarioRanges  # what every reset draws anew (default: nothing)

    @property
    def max_steps_in_episode(self) -> jax.Array:
        # gymnax's name for max_steps (every gymnax EnvParams has it; rejax and others read it): an alias, not a field.
        return self.max_steps

    @classmethod
    def default(cls, **overrides: float | IDMParams | ScenarioRanges) -> EnvParams:
        """The paper's scenario, with ``overrides`` by field name: numbers are cast to the
        field's dtype (the run config's [scenario] goes through here)."""
        f = lambda v: jnp.asarray(v, jnp.float32)
        params = cls(
            lane_width=f(3.5),
            vehicle_length=f(4.5),
            vehicle_width=f(1.8),
            long_vehicle_share=f(0.0),
            long_vehicle_length=f(12.0),
            long_vehicle_width=f(2.5),
            num_vehicles=jnp.asarray(-1, jnp.int32),
            traffic_idm=IDMParams.default(),
            ego_idm=IDMParams.default(),
            traffic_speed_min=f(20.0 * KMH),
            traffic_speed_max=f(50.0 * KMH),
            traffic_initial_speed_jitter=f(0.1),
            spawn_behind=f(80.0),
            spawn_ahead=f(120.0),
            spawn_ego_clearance=f(15.0),
            ego_initial_speed=f(30.0 * KMH),
            ego_speed_min=f(20.0 * KMH),
            ego_speed_max=f(50.0 * KMH),
            speed_step=f(2.0 * KMH),
            ego_lane_change_duration=f(5.5),
            traffic_lane_change_duration=f(4.0),
            pid_kp=f(4.0),
            pid_ki=f(0.5),
            pid_kd=f(4.0),
            max_lateral_accel=f(3.0),
            mobil_politeness=f(0.2),
            mobil_threshold=f(0.3),
            mobil_safe_decel=f(2.0),
            mobil_cooldown=f(6.0),
            goal_distance=f(240.0),
            success_lateral_tolerance=f(0.3),
            success_heading_tolerance=f(0.05),
            max_steps=jnp.asarray(120, jnp.int32),
            reward_lane=f(1.0),
            reward_collision=f(-10.0),
            reward_ttc=f(0.2),
            ttc_inverse_cap=f(1.0),
            bev_signal_width=f(0.0),
            randomize=ScenarioRanges.none(),
        )
        structured = (IDMParams, ScenarioRanges)
        cast = lambda name, v: v if isinstance(v, structured) else jnp.asarray(v, getattr(params, name).dtype)
        return params.replace(**{name: cast(name, v) for name, v in overrides.items()})

    def validate(self, config: EnvConfig) -> EnvParams:
        """Check concrete (not traced) values; raise ValueError naming the field."""
        leaves = jax.tree_util.tree_flatten_with_path(self.replace(randomize=None))[0]
        for path, leaf in leaves:
            name = jax.tree_util.keystr(path)
            arr = np.asarray(leaf)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"EnvParams{name} must be finite, got {arr}")
        for name in RANDOMIZABLE:
            pair = np.asarray(getattr(self.randomize, name))
            lo, hi = pair[..., 0], pair[..., 1]
            off = (lo == math.inf) & (hi == -math.inf)
            if pair.shape[-1:] != (2,) or not np.all(off | (np.isfinite(lo) & np.isfinite(hi) & (lo <= hi))):
                raise ValueError(
                    f"EnvParams.randomize.{name} must be [inf, -inf] (not drawn) or [low, high], got {pair}"
                )
        for idm_name in ("traffic_idm", "ego_idm"):
            idm = getattr(self, idm_name)
            for field in ("max_accel", "comfort_decel", "time_headway", "min_gap", "delta", "max_decel"):
                value = np.asarray(getattr(idm, field))
                if np.any(value <= 0):
                    raise ValueError(f"EnvParams.{idm_name}.{field} must be > 0, got {value}")
                if idm_name == "traffic_idm" and value.ndim > 0 and value.shape != (config.num_vehicles,):
                    raise ValueError(
                        f"EnvParams.traffic_idm.{field} must be a scalar or shape ({config.num_vehicles},), "
                        f"got shape {value.shape}"
                    )
            if np.any(np.asarray(idm.max_decel) < np.asarray(idm.comfort_decel)):
                raise ValueError(f"EnvParams.{idm_name}.max_decel must be >= comfort_decel")

        def check(name, ok, expected):
            if not bool(np.all(ok)):
                raise ValueError(f"EnvParams.{name} must be {expected}, got {np.asarray(getattr(self, name))}")

        def check_span(name, ok, expected):
            if not bool(np.all(ok)):
                lo, hi = self.span(name)
                where = "randomize." if name in self.randomize.active() else ""
                raise ValueError(f"EnvParams.{where}{name} must be {expected}, got values in [{lo}, {hi}]")

        check("traffic_speed_min", self.traffic_speed_min > 0, "> 0")
        check("traffic_speed_max", self.traffic_speed_max >= self.traffic_speed_min, ">= traffic_speed_min")
        check(
            "traffic_initial_speed_jitter",
            (self.traffic_initial_speed_jitter >= 0) & (self.traffic_initial_speed_jitter < 1),
            "in [0, 1)",
        )
        check("spawn_behind", self.spawn_behind >= 0, ">= 0")
        # Geometry must hold across every value the ranges can draw: (lowest, highest).
        span = self.span
        for name in ("vehicle_length", "vehicle_width", "long_vehicle_length", "long_vehicle_width", "goal_distance"):
            check_span(name, span(name)[0] > 0, "> 0")
        share = span("long_vehicle_share")
        check_span("long_vehicle_share", (share[0] >= 0) & (share[1] <= 1), "in [0, 1]")
        check_span("traffic_time_headway", span("traffic_time_headway")[0] > 0, "> 0")
        widest = np.maximum(self.vehicle_width, np.where(share[1] > 0, self.long_vehicle_width, 0.0))
        check_span("lane_width", span("lane_width")[0] > widest, f"wider than the widest vehicle ({widest} m)")
        count = span("num_vehicles")
        fewest = config.min_vehicles_per_lane * config.num_lanes
        whole = lambda a: np.all(np.asarray(a) == np.round(a))
        all_of_them = (np.asarray(self.num_vehicles) == -1) & undrawn(np.asarray(self.randomize.num_vehicles))
        check_span(
            "num_vehicles",
            all_of_them
            | ((count[0] >= fewest) & (count[1] <= config.num_vehicles) & whole(count[0]) & whole(count[1])),
            f"-1 (all) or whole numbers in [min_vehicles_per_lane * num_lanes = {fewest}, "
            f"EnvConfig.num_vehicles = {config.num_vehicles}]",
        )
        window = np.asarray(self.spawn_behind + self.spawn_ahead)
        slot = window / config.spawn_slots_per_lane
        longest_car = span("vehicle_length")[1]
        if np.any(slot < longest_car + 2.0):
            raise ValueError(
                f"EnvParams.spawn_behind + spawn_ahead = {window} m gives spawn slots of {slot} m, shorter than "
                f"vehicle_length ({longest_car} m) + 2 m; widen the window or lower EnvConfig.spawn_slots_per_lane"
            )
        longest = np.where(share[1] > 0, span("long_vehicle_length")[1], 0.0)
        if np.any(2.0 * slot < longest + 2.0):
            raise ValueError(
                f"EnvParams.long_vehicle_length ({longest} m) + 2 m must fit in two spawn slots of {slot} m "
                f"(spawn_behind + spawn_ahead over EnvConfig.spawn_slots_per_lane)"
            )
        # Long vehicles keep their lane (VehicleState.long): one no longer than a car would be
        # a car that never changes lanes.
        check_span(
            "long_vehicle_length",
            (share[1] <= 0) | (span("long_vehicle_length")[0] > longest_car),
            f"longer than the longest car ({longest_car} m) where long_vehicle_share > 0",
        )
        check("spawn_ego_clearance", self.spawn_ego_clearance >= longest_car, f">= vehicle_length ({longest_car} m)")
        # Slots of lane 0 closed around the ego (the same rule as jaxlc.sim.scenario).
        start = -np.asarray(self.spawn_behind) + slot[..., None] * np.arange(config.spawn_slots_per_lane)
        clear = np.asarray(self.spawn_ego_clearance)[..., None]
        closed = np.sum((start + slot[..., None] > -clear) & (start < clear), axis=-1)
        open_slots = config.num_lanes * config.spawn_slots_per_lane - closed
        open_lane0 = config.spawn_slots_per_lane - closed
        if np.any(open_slots < config.num_vehicles) or np.any(open_lane0 < config.min_vehicles_per_lane):
            raise ValueError(
                f"EnvParams.spawn_ego_clearance = {np.asarray(self.spawn_ego_clearance)} m closes {closed} of lane 0's "
                f"{config.spawn_slots_per_lane} spawn slots: {open_slots} open slots for {config.num_vehicles} vehicles "
                f"and {open_lane0} in lane 0 for at least {config.min_vehicles_per_lane}"
            )
        check("ego_speed_max", self.ego_speed_max >= self.ego_speed_min, ">= ego_speed_min")
        check("ego_speed_min", self.ego_speed_min >= 0, ">= 0")
        check(
            "ego_initial_speed",
            (self.ego_initial_speed >= self.ego_speed_min) & (self.ego_initial_speed <= self.ego_speed_max),
            "within [ego_speed_min, ego_speed_max]",
        )
        check("speed_step", self.speed_step > 0, "> 0")
        for name in ("ego_lane_change_duration", "traffic_lane_change_duration"):
            check(
                name,
                getattr(self, name) >= config.decision_period,
                f">= one decision period ({config.decision_period} s)",
            )
        for name in (
            "pid_kp",
            "pid_kd",
            "max_lateral_accel",
            "mobil_safe_decel",
            "goal_distance",
            "success_lateral_tolerance",
            "success_heading_tolerance",
            "ttc_inverse_cap",
        ):
            check(name, getattr(self, name) > 0, "> 0")
        check("pid_ki", self.pid_ki >= 0, ">= 0")
        check("max_steps", self.max_steps >= 1, ">= 1")
        check(
            "bev_signal_width",
            (self.bev_signal_width >= 0) & (self.bev_signal_width <= span("lane_width")[0]),
            "in [0, lane_width] m",
        )
        return self

    def span(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) value a reset can give the quantity ``name`` (concrete values
        only): its range where one is set, else its value here."""
        if name not in RANDOMIZABLE:
            value = np.asarray(getattr(self, name))
            return value, value
        pair = np.asarray(getattr(self.randomize, name), np.float64)
        off = undrawn(pair)
        if name == "traffic_time_headway":  # () or (num_vehicles,): its extremes
            lo = hi = np.asarray(self.traffic_idm.time_headway)
            lo, hi = lo.min(), hi.max()
        else:
            lo = hi = np.asarray(getattr(self, name))
        return np.where(off, lo, pair[..., 0]), np.where(off, hi, pair[..., 1])

    def peak_ego_lateral_speed(self) -> jax.Array:
        """Peak lateral speed (m/s) of the ego's reference lane change."""
        return PEAK_SPEED_FACTOR * self.lane_width / self.ego_lane_change_duration
