"""Rasters of the scene: the agent's BEV frame and a colour render for people.

BEV frame (uint8, obs_height x obs_width): ego-centred, columns run along the road
(``bev_behind`` m behind the ego on the left to ``bev_ahead`` m ahead on the right),
rows run across it (lane 0 side at the top, shoulder at the bottom). Every element is
an axis-aligned box drawn with exact area coverage (outer products of 1-D interval
coverages), so sub-pixel motion shows as intensity changes; the whole frame is one
fused, vectorised pass over the pixels. Vehicle headings stay small (under about 8
degrees at cruising speed) and are not drawn in the BEV; collisions use the true
oriented boxes.

Turn signals (``EnvParams.bev_signal_width``, 0 = off, the paper's BEV): a traffic
vehicle in a lane change is drawn that much wider on the side of its target lane, from
the decision it begins the change. The colour render shows such vehicles in orange, so
a human demonstrator sees the intention, and the scripted expert reads it from the
state; without the signal the learner sees only the lateral motion, which a quintic
change keeps under 0.4 m (about half a row) for its first second.

Goal gauge (``EnvConfig.goal_gauge``, 0 = off, the paper's BEV): row 0 (the lane-0 side
edge, off the road on 4 lanes of up to 3.75 m) is replaced by a bar of the distance left to
the goal, lit from the left over ``(goal_distance - x) / goal_gauge`` of the width, clipped
to the row.

Intensities (``BEV_PALETTE``): off-road 0, road 60, exit marker 100, lane markings
130 (dashed), road edges 170, ego 200, goal gauge 220, other vehicles 255.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlc.sim.geometry import interval_coverage, periodic_coverage
from jaxlc.sim.params import EnvConfig, EnvParams
from jaxlc.sim.state import EGO, VehicleState

BEV_PALETTE = {
    "offroad": 0,
    "road": 60,
    "exit": 100,
    "marking": 130,
    "edge": 170,
    "ego": 200,
    "gauge": 220,
    "vehicle": 255,
}
DASH_LENGTH, DASH_PERIOD = 3.0, 9.0  # m, lane markings
MARKING_WIDTH, EDGE_WIDTH = 0.3, 0.4  # m, drawn wider than paint so they survive 0.6 m pixels
EXIT_MARKER_LENGTH = 2.0  # m, drawn across the shoulder lane just before goal_distance
RGB_GAUGE_ROWS = 4  # pixels of the colour render's goal gauge (EnvConfig.goal_gauge)


def _distance_left(v: VehicleState, params: EnvParams, config: EnvConfig) -> jax.Array:
    """() m the goal gauge shows: the road left to the goal, clipped to [0, goal_gauge]."""
    return jnp.clip(params.goal_distance - v.x[EGO], 0.0, config.goal_gauge)  # the ego starts at x = 0


def _road_rows(y_origin, pixel, n, params: EnvParams, config: EnvConfig):
    """Row coverages (n,) of the road surface, the dashed markings, the edges and the shoulder lane."""
    w = params.lane_width
    left, right = -0.5 * w, (config.num_lanes - 0.5) * w
    cov = lambda lo, hi: interval_coverage(lo, hi, y_origin, pixel, n)
    road = cov(left, right)
    band = lambda at, width: cov(at - 0.5 * width, at + 0.5 * width)
    # Python sums (not jnp.sum): reductions would split XLA's single fused pixel loop.
    markings = sum(band((lane - 0.5) * w, MARKING_WIDTH) for lane in range(1, config.num_lanes))
    edges = band(left, EDGE_WIDTH) + band(right, EDGE_WIDTH)
    shoulder = cov(right - w, right)
    return road, markings, edges, shoulder


def render_bev(v: VehicleState, params: EnvParams, config: EnvConfig, lane_aligned: bool = False) -> jax.Array:
    """One BEV frame, (obs_height, obs_width) uint8.

    ``lane_aligned=True`` is a faster path, exact only when every surrounding vehicle is
    centred in its lane, none is changing lanes and each is a car or a long vehicle of
    ``params`` (a freshly spawned scene): vehicles of one lane and kind share their row
    coverage, so the traffic layer takes one rank-1 term per lane and kind instead of
    per vehicle. Vehicles are drawn at their true size: metres per pixel are fixed.
    """
    h, w = config.obs_height, config.obs_width
    px = (config.bev_ahead + config.bev_behind) / w  # m per column
    py = config.bev_lateral / h  # m per row
    x0 = v.x[EGO] - config.bev_behind
    y0 = v.y[EGO] - 0.5 * config.bev_lateral
    half_l, half_w = 0.5 * v.length, 0.5 * v.width  # (V,)

    cols = interval_coverage(v.x - half_l, v.x + half_l, x0, px, w)  # (V, W)
    cols = jnp.where(v.active[:, None], cols, 0.0)
    toward = v.target_lane - v.lane  # (V,) < 0 changing toward lane 0, > 0 toward the shoulder
    signal = jnp.where(jnp.arange(v.num) == EGO, 0.0, params.bev_signal_width)  # (V,) m
    lo = v.y - half_w - jnp.where(toward < 0, signal, 0.0)
    hi = v.y + half_w + jnp.where(toward > 0, signal, 0.0)
    rows = interval_coverage(lo, hi, y0, py, h)  # (V, H)
    # Max of rank-1 coverages, unrolled over the vehicles: elementwise only, so XLA fuses
    # the whole frame into one pass over the pixels with no (H, W) temporaries. Several
    # times faster on CPU than a reduction or a (45 x 15) @ (15 x 80) matmul per frame.
    if lane_aligned:
        centres = params.lane_width * jnp.arange(config.num_lanes, dtype=jnp.float32)
        in_lane = v.lane[1:, None] == jnp.arange(config.num_lanes)  # (N, L)
        is_long = v.long[1:, None]  # (N, 1)
        terms = []
        for kind, width in ((~is_long, params.vehicle_width), (is_long, params.long_vehicle_width)):
            lane_rows = interval_coverage(centres - 0.5 * width, centres + 0.5 * width, y0, py, h)  # (L, H)
            mine = (in_lane & kind)[:, :, None]
            lane_cols = jnp.max(jnp.where(mine, cols[1:, None, :], 0.0), axis=0)  # (L, W)
            terms += [(lane_rows[lane], lane_cols[lane]) for lane in range(config.num_lanes)]
    else:
        terms = [(rows[i], cols[i]) for i in range(1, v.num)]
    outer = lambda r, c: r[:, None] * c[None, :]
    traffic = outer(*terms[0])
    for r, c in terms[1:]:
        traffic = jnp.maximum(traffic, outer(r, c))
    ego = outer(rows[EGO], cols[EGO])
    vehicles = jnp.maximum(traffic, ego)

    road, markings, edges, shoulder = _road_rows(y0, py, h, params, config)
    dashes = periodic_coverage(x0, px, w, DASH_PERIOD, DASH_LENGTH)  # (W,)
    goal = params.goal_distance
    exit_cols = interval_coverage(goal - EXIT_MARKER_LENGTH, goal, x0, px, w)
    p = {k: float(val) for k, val in BEV_PALETTE.items()}
    background = (
        p["road"] * road[:, None]
        + (p["marking"] - p["road"]) * markings[:, None] * dashes[None, :]
        + (p["exit"] - p["road"]) * shoulder[:, None] * exit_cols[None, :]
    )
    background = background + (p["edge"] - background) * edges[:, None]
    frame = background * (1.0 - vehicles) + jnp.where(ego > traffic, p["ego"], p["vehicle"]) * vehicles
    if config.goal_gauge > 0:
        left = _distance_left(v, params, config)
        bar = interval_coverage(jnp.zeros_like(left), left, 0.0, config.goal_gauge / w, w)  # (W,)
        # A select, not .at[0].set: the frame stays one elementwise pass over the pixels.
        frame = jnp.where((jnp.arange(h) == 0)[:, None], p["gauge"] * bar[None, :], frame)
    return jnp.clip(jnp.round(frame), 0, 255).astype(jnp.uint8)


# Colour render -------------------------------------------------------------------------

RGB_PALETTE = {
    "grass": (64, 104, 58),
    "road": (88, 88, 94),
    "marking": (232, 232, 232),
    "shoulder": (98, 98, 104),
    "goal": (236, 196, 40),
    "vehicle": (70, 130, 220),
    "changing": (238, 160, 50),
    "ego": (224, 52, 52),
    "ego_collided": (255, 0, 255),
}


def render_rgb(v: VehicleState, params: EnvParams, config: EnvConfig, collided: jax.Array | bool = False) -> jax.Array:
    """Colour render of the scene around the ego: (render_height, render_width, 3) uint8.

    Isotropic scale; ``render_behind`` m behind to ``render_ahead`` m ahead of the ego,
    the whole road width centred vertically. Vehicles are drawn as oriented boxes
    (headings visible), lane-changing traffic in orange, the goal line in yellow, and
    with ``EnvConfig.goal_gauge`` the BEV's gauge as a yellow bar along the top edge.
    """
    hh, ww = config.render_height, config.render_width
    scale = ww / (config.render_ahead + config.render_behind)  # px per m
    road_left, road_right = -0.5 * params.lane_width, (config.num_lanes - 0.5) * params.lane_width
    y_mid = 0.5 * (road_left + road_right)
    xs = v.x[EGO] - config.render_behind + (jnp.arange(ww, dtype=jnp.float32) + 0.5) / scale  # (W,)
    ys = y_mid + (jnp.arange(hh, dtype=jnp.float32) + 0.5 - 0.5 * hh) / scale  # (H,)
    X, Y = xs[None, :], ys[:, None]

    def paint(img, mask, colour):
        return jnp.where(mask[..., None], jnp.asarray(colour, jnp.float32), img)

    img = jnp.broadcast_to(jnp.asarray(RGB_PALETTE["grass"], jnp.float32), (hh, ww, 3))
    full = lambda m: jnp.broadcast_to(m, (hh, ww))
    on_road = full((Y >= road_left) & (Y <= road_right))
    img = paint(img, on_road, RGB_PALETTE["road"])
    img = paint(img, on_road & (Y >= road_right - params.lane_width), RGB_PALETTE["shoulder"])
    line = 1.0 / scale  # one pixel
    bounds = params.lane_width * (jnp.arange(1, config.num_lanes, dtype=jnp.float32) - 0.5)
    dash = jnp.mod(X, DASH_PERIOD) < DASH_LENGTH
    near_bound = jnp.any(jnp.abs(Y[..., None] - bounds) <= 0.75 * line + 0.075, axis=-1)
    img = paint(img, near_bound & dash, RGB_PALETTE["marking"])
    edge = (jnp.abs(Y - road_left) <= 0.15 + line) | (jnp.abs(Y - road_right) <= 0.15 + line)
    img = paint(img, full(edge), RGB_PALETTE["marking"])
    goal = (jnp.abs(X - params.goal_distance) <= 0.3 + line) & on_road
    img = paint(img, goal, RGB_PALETTE["goal"])

    # Oriented boxes: pixel centres in each vehicle's frame.
    c, s = jnp.cos(v.heading), jnp.sin(v.heading)
    dx = X[None] - v.x[:, None, None]
    dy = Y[None] - v.y[:, None, None]
    along = dx * c[:, None, None] + dy * s[:, None, None]
    across = -dx * s[:, None, None] + dy * c[:, None, None]
    half = lambda size: 0.5 * size[:, None, None]
    inside = (jnp.abs(along) <= half(v.length)) & (jnp.abs(across) <= half(v.width)) & v.active[:, None, None]
    traffic = inside[1:]
    changing = v.changing[1:, None, None]
    img = paint(img, jnp.any(traffic & ~changing, axis=0), RGB_PALETTE["vehicle"])
    img = paint(img, jnp.any(traffic & changing, axis=0), RGB_PALETTE["changing"])
    colour = lambda name: jnp.asarray(RGB_PALETTE[name], jnp.float32)
    ego_colour = jnp.where(jnp.asarray(collided), colour("ego_collided"), colour("ego"))
    img = jnp.where(inside[EGO][..., None], ego_colour, img)
    if config.goal_gauge > 0:  # the learner's gauge, for a human demonstrator: a yellow bar along the top
        lit = (jnp.arange(ww) + 0.5) * config.goal_gauge / ww < _distance_left(v, params, config)  # (W,)
        img = paint(img, (jnp.arange(hh) < RGB_GAUGE_ROWS)[:, None] & lit[None, :], RGB_PALETTE["goal"])
    return jnp.clip(jnp.round(img), 0, 255).astype(jnp.uint8)
