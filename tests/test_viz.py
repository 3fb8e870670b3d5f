import jax
import numpy as np
from PIL import Image

from jaxlc.cli import main as jaxlc
from jaxlc.render import RGB_PALETTE


def test_viewer_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "sub" / "episode_right_1.gif"  # DIR/episode_<policy>_<scenario seed>.gif
    assert jaxlc(["viz", "--policy", "right", "--scenario-seed", "1", "--out", str(out.parent)]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames > 5
        assert gif.size[0] >= 720
        gif.seek(gif.n_frames // 2)  # one palette serves every frame: the scene's colours stay exact
        colours = {tuple(c) for c in np.unique(np.asarray(gif.convert("RGB")).reshape(-1, 3), axis=0)}
    assert {tuple(RGB_PALETTE[name]) for name in ("ego", "vehicle", "road", "grass")} <= colours
    assert "right policy, scenario seed 1" in capsys.readouterr().out
    assert list(out.parent.iterdir()) == [out]  # no temporary file left behind


def test_every_frame_carries_a_key_to_the_scenes_colours(tmp_path):
    """The GIF's HUD ends with one swatch per colour the scene uses, in the render's own colours."""
    from jaxlc.viz import COLOUR_KEY, compose_frame

    scene, obs = np.zeros((120, 720, 3), np.uint8), np.zeros((45, 80, 4), np.uint8)
    hud = {"step": 3, "action": "maintain", "speed_kmh": 36.0, "target_kmh": 40.0, "lane": 0, "changing": False}
    hud |= {"to_go_m": 200.0, "ttc_front": None, "ttc_rear": 2.0, "outcome": ""}
    frame = np.asarray(compose_frame(scene, obs, hud))
    below = frame[scene.shape[0] :].reshape(-1, 3)
    colours = {tuple(c) for c in np.unique(below, axis=0)}
    assert {name for name, _ in COLOUR_KEY} >= {"ego", "vehicle", "changing", "shoulder"}
    for name, _ in COLOUR_KEY:
        assert tuple(RGB_PALETTE[name]) in colours, name


def test_one_viewer_program_serves_every_network_of_a_config(env, params):
    """A greedy policy is a pytree: the viewer's decision program takes the weights as inputs, so
    one compiled program plays a report's episode whichever network of the config it shows."""
    from jaxlc import viz
    from jaxlc.agent import d3qn
    from jaxlc.config import load_config
    from jaxlc.evaluation.heldout import greedy_policy

    agent = load_config("smoke").agent_config()
    key, obs, state, _ = viz._start(env, jax.random.key(0), params)
    init = jax.jit(lambda k: d3qn.init(k, agent, env.observation_space(params).shape).params)
    nets = [init(jax.random.key(i)) for i in range(2)]
    program = lambda policy: viz._decide.lower(env, viz._traced(policy), key, obs, state, params).as_text()
    assert program(greedy_policy(nets[0], agent)) == program(greedy_policy(nets[1], agent, 0.5))
