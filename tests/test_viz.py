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
