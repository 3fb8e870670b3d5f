"""Episode viewer (``jaxlc viz --policy random --scenario-seed 0``): run_episode, write_gif.

A GIF of one episode: the colour scene on top, the agent's newest BEV frame
(scaled up) and a HUD below. One frame per decision (0.5 s), played in real time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import numpy as np
from PIL import Image, ImageDraw

from jaxlc import actions
from jaxlc.env import LaneChangeEnv
from jaxlc.evaluation.policies import Policy, make_policy
from jaxlc.files import atomic_write
from jaxlc.render import RGB_PALETTE
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EGO, EnvState


@dataclass
class EpisodeFrames:
    scenes: list[np.ndarray]  # (render_height, render_width, 3) uint8 each
    observations: list[np.ndarray]  # (H, W, K) uint8 each
    hud: list[dict]  # per frame: step, action, speeds, lane, distance, outcome
    outcome: str  # "success", "collision", "failure", "truncated"


@functools.partial(jax.jit, static_argnames=("env",))
def _start(env: LaneChangeEnv, key: jax.Array, params: EnvParams):
    key, k_reset = jax.random.split(key)
    obs, state = env.reset_env(k_reset, params)
    return key, obs, state, env.render_rgb(state, params, False)


@functools.partial(jax.jit, static_argnames=("env",))
def _decide(env: LaneChangeEnv, policy: Policy, key: jax.Array, obs: jax.Array, state: EnvState, params: EnvParams):
    """One decision and its scene: everything the host needs for a frame, in one program.
    ``policy`` is an argument (a pytree, ``_traced``), so a network's weights are traced:
    one compiled program serves every network of one config."""
    key, k_act, k_step = jax.random.split(key, 3)
    action = policy(k_act, obs, state, params)
    obs, state, _, terminated, truncated, info = env.step_env(k_step, state, action, params)
    return key, action, obs, state, terminated | truncated, info, env.render_rgb(state, params, info["collision"])


def _traced(policy: Policy) -> Policy:
    """``policy`` as a pytree a jitted function can take: a pytree policy (a network's
    ``GreedyPolicy``) as it is, a plain function wrapped in ``jax.tree_util.Partial`` (then
    part of the program, as a static argument would be)."""
    leaves = jax.tree.leaves(policy)
    return jax.tree_util.Partial(policy) if len(leaves) == 1 and leaves[0] is policy else policy


def run_episode(
    env: LaneChangeEnv, policy: str | Policy, seed: int, params: EnvParams | None = None, key: jax.Array | None = None
) -> EpisodeFrames:
    """Play one episode on the host, one jitted decision at a time (viewer speed is fine).

    ``policy``: a name from ``jaxlc.evaluation.policies`` or any ``policy(key, obs, state, params)``.
    The episode's scenario comes from ``key`` if given, else from ``jax.random.key(seed)``."""
    params = env.default_params if params is None else params
    policy = _traced(make_policy(policy, env) if isinstance(policy, str) else policy)
    key = jax.random.key(seed) if key is None else key
    goal = np.asarray(params.goal_distance)  # float32, as the simulator subtracts

    def hud_of(v, step: int, action: int | None, info: dict | None, outcome: str) -> dict:
        """The HUD of one frame, from host copies of the vehicles and info (numpy)."""
        return {
            "step": step,
            "action": "-" if action is None else actions.ACTION_NAMES[action],
            "speed_kmh": float(v.speed[EGO]) * 3.6,
            "target_kmh": float(v.desired_speed[EGO]) * 3.6,
            "lane": int(v.target_lane[EGO]) if bool(v.changing[EGO]) else int(v.lane[EGO]),
            "changing": bool(v.changing[EGO]),
            "to_go_m": float(goal - v.x[EGO]),
            "ttc_front": None if info is None else float(info["ttc_front"]),
            "ttc_rear": None if info is None else float(info["ttc_rear"]),
            "time_s": step * env.config.decision_period,
            "lateral_m": float(v.y[EGO]),
            "lateral_speed": float(v.lateral_speed[EGO]),
            "speed": float(v.speed[EGO]),
            "outcome": outcome,
        }

    key, obs, state, scene = _start(env, key, params)
    host_obs, vehicles = jax.device_get((obs, state.vehicles))
    frames = EpisodeFrames([np.asarray(scene)], [host_obs], [hud_of(vehicles, 0, None, None, "")], "")
    outcome = "truncated"
    for step in range(1, int(params.max_steps) + 1):
        key, action, obs, state, done, info, scene = _decide(env, policy, key, obs, state, params)
        action, host_obs, vehicles, done, info, scene = jax.device_get((action, obs, state.vehicles, done, info, scene))
        done = bool(done)
        if done:
            outcome = next((name for name in ("success", "collision", "failure") if bool(info[name])), "truncated")
        frames.scenes.append(scene)
        frames.observations.append(host_obs)
        frames.hud.append(hud_of(vehicles, step, int(action), info, outcome if done else ""))
        if done:
            break
    frames.outcome = outcome
    return frames


def compose_frame(scene: np.ndarray, obs: np.ndarray, hud: dict, bev_scale: int = 4) -> Image.Image:
    """Scene on top; the newest BEV frame (nearest-neighbour scaled) and the HUD below."""
    bev = np.repeat(np.repeat(obs[..., -1], bev_scale, axis=0), bev_scale, axis=1)
    bev_rgb = np.stack([bev] * 3, axis=-1)
    width = max(scene.shape[1], bev_rgb.shape[1] + 260)
    # Every frame the same size (a GIF's frames are): the HUD's most lines, then the colour key.
    hud_height = 18 * HUD_LINES + 6 + 16 * len(COLOUR_KEY) + 8
    height = scene.shape[0] + max(bev_rgb.shape[0], hud_height) + 8
    canvas = Image.new("RGB", (width, height), (24, 24, 28))
    canvas.paste(Image.fromarray(scene), (0, 0))
    canvas.paste(Image.fromarray(bev_rgb), (0, scene.shape[0] + 8))
    ttc = lambda t: "inf" if t is None or not np.isfinite(t) else f"{t:.1f} s"
    lines = [
        f"step {hud['step']}   action {hud['action']}",
        f"speed {hud['speed_kmh']:.1f} km/h  target {hud['target_kmh']:.0f}",
        f"lane {hud['lane']}{' (changing)' if hud['changing'] else ''}",
        f"to the exit {max(hud['to_go_m'], 0.0):.0f} m",
        f"TTC front {ttc(hud['ttc_front'])}  rear {ttc(hud['ttc_rear'])}",
        "BEV: agent's newest frame",
    ]
    if hud["outcome"]:
        lines.append(f"EPISODE END: {hud['outcome'].upper()}")
    draw = ImageDraw.Draw(canvas)
    x0, y0 = bev_rgb.shape[1] + 12, scene.shape[0] + 14
    for i, line in enumerate(lines):
        draw.text((x0, y0 + 18 * i), line, fill=(235, 235, 235))
    y = y0 + 18 * len(lines) + 6
    for name, label in COLOUR_KEY:  # the scene's colours, from the render's own palette
        draw.rectangle((x0, y + 2, x0 + 12, y + 12), fill=RGB_PALETTE[name])
        draw.text((x0 + 18, y), label, fill=(235, 235, 235))
        y += 16
    return canvas


HUD_LINES = 7  # compose_frame's text lines, the episode's end included

# The colour key under the HUD: (render.RGB_PALETTE name, what it marks).
COLOUR_KEY = (
    ("ego", "ego"),
    ("ego_collided", "ego, collided"),
    ("vehicle", "traffic"),
    ("changing", "traffic changing lane"),
    ("shoulder", "shoulder lane (the goal lane)"),
)


def _one_palette(images: list[Image.Image]) -> list[Image.Image]:
    """The frames in one palette (mapping a frame to it is far cheaper than finding each
    frame's own): the scene's colours, exact, then the first and last frames' others (the
    HUD's and the BEV's greys; the last frame adds the outcome). PIL maps to a palette through
    a coarse colour cache, so the scene's pixels are set to their own entries afterwards."""
    scene = list(RGB_PALETTE.values())
    both = Image.new("RGB", (images[0].width, 2 * images[0].height))
    both.paste(images[0], (0, 0))
    both.paste(images[-1], (0, images[0].height))
    others = both.quantize(colors=256 - len(scene), method=Image.Quantize.MEDIANCUT).getpalette()
    entries = [v for colour in scene for v in colour] + others[: 3 * (256 - len(scene))]
    palette = Image.new("P", (1, 1))
    palette.putpalette(entries)
    pack = lambda rgb: (rgb[..., 0].astype(np.int32) << 16) | (rgb[..., 1].astype(np.int32) << 8) | rgb[..., 2]
    codes = pack(np.asarray(scene, np.uint8))
    out = []
    for im in images:
        index = np.array(im.quantize(palette=palette, dither=Image.Dither.NONE))
        packed = pack(np.asarray(im))
        for i, code in enumerate(codes):
            index[packed == code] = i
        frame = Image.fromarray(index, mode="P")
        frame.putpalette(entries)
        out.append(frame)
    return out


def write_gif(frames: EpisodeFrames, path: str, fps: float = 2.0) -> None:
    """Write atomically: a temporary file in the target folder, then rename."""
    images = [compose_frame(s, o, h) for s, o, h in zip(frames.scenes, frames.observations, frames.hud)]
    images = _one_palette(images)
    images += [images[-1]] * 3  # hold the last frame
    save = lambda f: images[0].save(
        f, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
    )
    atomic_write(path, save, binary=True)
