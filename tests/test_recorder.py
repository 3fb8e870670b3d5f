"""The keyboard recorder, headless: SDL's dummy video driver and posted key events."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np
import pytest

pygame = pytest.importorskip("pygame")

from jaxlc import actions
from jaxlc.demos import format as demo_format
from jaxlc.demos import recorder


def post_keys(*names):
    for name in names:
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.key.key_code(name)))


@pytest.fixture
def pygame_ready(monkeypatch):
    """Let the test post events after the recorder's pygame.init()."""
    real_init = pygame.init
    posted = []

    def init():
        real_init()
        pygame.display.set_mode((10, 10))
        post_keys(*posted)

    monkeypatch.setattr(pygame, "init", init)
    return posted


def test_key_mapping_follows_the_paper():
    pygame.init()
    mapping = recorder.key_actions(pygame)
    assert mapping[pygame.K_w] == actions.ACCELERATE
    assert mapping[pygame.K_s] == actions.BRAKE
    assert mapping[pygame.K_a] == actions.LANE_LEFT
    assert mapping[pygame.K_d] == actions.LANE_RIGHT
    assert mapping[pygame.K_SPACE] == actions.MAINTAIN
    pygame.quit()


def test_turn_based_recording_saves_the_keys(env, tmp_path, pygame_ready):
    pygame_ready += ["d", "w", "space", "s", "a"]
    out = tmp_path / "me.npz"
    demos = recorder.record(str(out), turn_based=True, seed=3, env=env, max_decisions=5)
    back = demo_format.load(out, env.config, env.default_params)
    assert back.metadata["source"] == "human"
    expected = [actions.LANE_RIGHT, actions.ACCELERATE, actions.MAINTAIN, actions.BRAKE, actions.LANE_LEFT]
    np.testing.assert_array_equal(back.actions, expected)
    assert back.num_episodes == 1 and bool(back.truncated[-1])  # cut off by the stop, kept
    np.testing.assert_array_equal(back.frames, demos.frames)


def test_interrupt_saves_everything_and_append_adds(env, tmp_path, pygame_ready, monkeypatch):
    out = tmp_path / "me.npz"
    pygame_ready += ["d", "d", "d"]
    real_act = recorder.Session.act
    calls = []

    def act(self, action):
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the third decision
        calls.append(action)
        return real_act(self, action)

    monkeypatch.setattr(recorder.Session, "act", act)
    recorder.record(str(out), turn_based=True, seed=4, env=env)
    first = demo_format.load(out)
    assert first.num_transitions == 2

    monkeypatch.setattr(recorder.Session, "act", real_act)
    pygame_ready[:] = ["w"]
    recorder.record(str(out), turn_based=True, append=True, seed=5, env=env, max_decisions=1)
    both = demo_format.load(out)
    assert both.num_episodes == 2 and both.num_transitions == 3
    np.testing.assert_array_equal(both.actions, [actions.LANE_RIGHT, actions.LANE_RIGHT, actions.ACCELERATE])


def test_escape_and_window_close_stop_and_save(env, tmp_path, pygame_ready):
    out = tmp_path / "me.npz"
    pygame_ready += ["escape"]
    assert recorder.record(str(out), turn_based=True, seed=6, env=env) is None  # nothing recorded yet
    assert not out.exists()
