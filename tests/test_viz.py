from PIL import Image

from jaxlc.cli import main as jaxlc


def test_viewer_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "sub" / "episode_right_1.gif"  # DIR/episode_<policy>_<scenario seed>.gif
    assert jaxlc(["viz", "--policy", "right", "--scenario-seed", "1", "--out", str(out.parent)]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames > 5
        assert gif.size[0] >= 720
    assert "right policy, scenario seed 1" in capsys.readouterr().out
    assert list(out.parent.iterdir()) == [out]  # no temporary file left behind


def test_every_frame_carries_a_key_to_the_scenes_colours(tmp_path):
    """The GIF's HUD ends with one swatch per colour the scene uses, in the render's own colours."""
    import numpy as np

    from jaxlc.render import RGB_PALETTE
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
