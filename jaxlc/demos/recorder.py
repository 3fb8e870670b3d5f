"""Keyboard recorder for human demonstrations (the paper's data collection).

    jaxlc demos record [--out demos] [--turn-based] [--append]     # demos/human.npz

A pygame window shows the scene, the agent's BEV observation (scaled up) and a HUD.
Keys as in the paper: W accelerate, S brake, A lane change left, D lane change right,
space maintain (also what happens when no key is pressed); Esc stops. In real time the
environment advances every 0.5 s with the last key pressed (or held) in that period;
``--turn-based`` waits for a key at each decision instead (each press is one decision).

Every finished episode is kept. Esc, closing the window or Ctrl-C saves everything
recorded so far, including the episode in progress (marked truncated where it was cut
off); collisions are kept and marked, and training can drop them. ``--append`` adds the
new episodes to an existing file.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import jax
import numpy as np

from jaxlc import actions
from jaxlc.demos import format as demo_format
from jaxlc.env import LaneChangeEnv
from jaxlc.sim.params import EnvParams
from jaxlc.sim.state import EGO

KEY_NAMES = {
    "w": actions.ACCELERATE,
    "s": actions.BRAKE,
    "a": actions.LANE_LEFT,
    "d": actions.LANE_RIGHT,
    "space": actions.MAINTAIN,
}


def key_actions(pygame) -> dict[int, int]:
    """pygame key code -> environment action."""
    return {pygame.key.key_code(name): action for name, action in KEY_NAMES.items()}


@dataclass
class _Recording:
    """An episode as it grows (lists, appended to at each decision)."""

    frames: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    terminated: list = field(default_factory=list)
    truncated: list = field(default_factory=list)
    success: bool = False
    collision: bool = False

    def episode(self, cut_off: bool = False) -> demo_format.Episode:
        """As a demo episode; ``cut_off`` marks its last decision truncated (stopped by the user)."""
        truncated = np.asarray(self.truncated, bool).copy()
        if cut_off:
            truncated[-1] = True
        return demo_format.Episode(
            np.stack(self.frames),
            np.asarray(self.actions),
            np.asarray(self.rewards),
            np.asarray(self.terminated, bool),
            truncated,
            self.success,
            self.collision,
        )


class Session:
    """The environment side of recording: no pygame here, so it is testable as is."""

    def __init__(self, env: LaneChangeEnv, params: EnvParams, seed: int):
        self.env, self.params = env, params
        self._reset = jax.jit(env.reset_env)
        self._step = jax.jit(env.step_env)
        self._render = jax.jit(env.render_rgb)
        self.key = jax.random.key(seed)
        self.finished: list[_Recording] = []
        self.last_info: dict | None = None
        self._new_episode()

    def _new_episode(self):
        self.key, k = jax.random.split(self.key)
        self.obs, self.state = self._reset(k, self.params)
        self.current = _Recording(frames=[np.asarray(self.obs[..., -1])])
        self.collided = False

    def act(self, action: int) -> bool:
        """Take one decision; returns True when it ended the episode (a new one starts)."""
        self.obs, self.state, reward, terminated, truncated, info = self._step(
            self.key, self.state, action, self.params
        )
        self.last_final_obs = self.obs  # the observation this decision led to (before any reset)
        ep = self.current
        ep.frames.append(np.asarray(self.obs[..., -1]))
        ep.actions.append(int(action))
        ep.rewards.append(float(reward))
        ep.terminated.append(bool(terminated))
        ep.truncated.append(bool(truncated))
        self.last_info = {k: np.asarray(v) for k, v in info.items()}
        self.collided = bool(info["collision"])
        if bool(terminated) or bool(truncated):
            ep.success, ep.collision = bool(info["success"]), bool(info["collision"])
            self.finished.append(ep)
            self._new_episode()
            return True
        return False

    def scene(self) -> np.ndarray:
        return np.asarray(self._render(self.state, self.params, self.collided))

    def hud(self) -> list[str]:
        v = jax.tree.map(np.asarray, self.state.vehicles)
        lane = int(v.target_lane[EGO]) if v.lane[EGO] != v.target_lane[EGO] else int(v.lane[EGO])
        lines = [
            f"episode {len(self.finished) + 1}  decision {int(self.state.step)}",
            f"speed {3.6 * float(v.speed[EGO]):.1f} km/h  target {3.6 * float(v.desired_speed[EGO]):.0f} km/h",
            f"lane {lane}{' (changing)' if v.lane[EGO] != v.target_lane[EGO] else ''}  -> shoulder is lane {self.env.config.shoulder_lane}",
            f"to the exit {max(float(self.params.goal_distance) - float(v.x[EGO]), 0.0):.0f} m",
            f"kept: {sum(not e.collision for e in self.finished)} safe, {sum(e.collision for e in self.finished)} collisions",
            "W/S speed  A/D lane  space keep  Esc stop",
        ]
        return lines

    def demos(self) -> demo_format.DemoSet | None:
        """Everything so far: finished episodes plus the one in progress (cut off = truncated)."""
        episodes = [e.episode() for e in self.finished]
        if self.current.actions:
            episodes.append(self.current.episode(cut_off=True))
        if not episodes:
            return None
        metadata = demo_format.make_metadata(self.env.config, self.params, "human", notes="keyboard recorder")
        return demo_format.DemoSet.from_episodes(episodes, metadata)


def save_session(session: Session, out: str, append: bool) -> demo_format.DemoSet | None:
    demos = session.demos()
    if demos is None:
        return None
    if append and os.path.exists(out):
        demos = demo_format.merge([demo_format.load(out, session.env.config, session.params), demos])
    demo_format.save(demos, out)
    return demos


def _draw(pygame, screen, font, session: Session, scale: int):
    scene = session.scene()
    bev = np.repeat(np.repeat(np.asarray(session.obs[..., -1]), scale, 0), scale, 1)
    screen.fill((24, 24, 28))
    screen.blit(pygame.surfarray.make_surface(np.swapaxes(scene, 0, 1)), (0, 0))
    screen.blit(pygame.surfarray.make_surface(np.swapaxes(np.stack([bev] * 3, -1), 0, 1)), (0, scene.shape[0] + 8))
    x = bev.shape[1] + 16
    for i, line in enumerate(session.hud()):
        screen.blit(font.render(line, True, (235, 235, 235)), (x, scene.shape[0] + 14 + 22 * i))
    pygame.display.flip()


def record(
    out: str,
    turn_based: bool = False,
    append: bool = False,
    seed: int | None = None,
    scale: int = 4,
    env: LaneChangeEnv | None = None,
    max_decisions: int | None = None,
) -> demo_format.DemoSet | None:
    """Run the recorder until Esc, window close, Ctrl-C or ``max_decisions``; save; return the demos."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # no sound is used
    import pygame

    env = LaneChangeEnv() if env is None else env
    params = env.default_params
    if append and os.path.exists(out):
        demo_format.load(out, env.config, params)  # fail now, not after a session of driving
    session = Session(env, params, int(time.time()) if seed is None else seed)
    pygame.init()
    try:
        cfg = env.config
        size = (max(cfg.render_width, cfg.obs_width * scale + 420), cfg.render_height + cfg.obs_height * scale + 16)
        screen = pygame.display.set_mode(size)
        pygame.display.set_caption("jaxlc recorder: W/S speed, A/D lane, space keep, Esc stop")
        font = pygame.font.Font(None, 22)
        mapping = key_actions(pygame)
        period = cfg.decision_period
        next_decision = time.monotonic() + period
        pressed: int | None = None  # real time: the last key of this period
        queue: list[int] = []  # turn-based: one decision per key press, in order
        decisions = 0
        running = True
        while running and (max_decisions is None or decisions < max_decisions):
            for event in pygame.event.get():
                if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE):
                    running = False
                elif event.type == pygame.KEYDOWN and event.key in mapping:
                    pressed = mapping[event.key]
                    queue.append(pressed)
            if not running:
                break
            if turn_based:
                if not queue:
                    _draw(pygame, screen, font, session, scale)
                    time.sleep(0.01)
                    continue
                action = queue.pop(0)
            else:
                queue.clear()
                if time.monotonic() < next_decision:
                    _draw(pygame, screen, font, session, scale)
                    time.sleep(0.005)
                    continue
                next_decision += period
                held = pygame.key.get_pressed()
                action = (
                    pressed
                    if pressed is not None
                    else next((a for k, a in mapping.items() if held[k]), actions.MAINTAIN)
                )
            session.act(action)
            _draw(pygame, screen, font, session, scale)
            pressed = None
            decisions += 1
    except KeyboardInterrupt:
        pass
    finally:
        pygame.quit()
        demos = save_session(session, out, append)
    if demos is not None:
        print(f"saved {demos.num_episodes} episodes ({demos.num_transitions} decisions) to {out}")
    else:
        print("nothing recorded")
    return demos
