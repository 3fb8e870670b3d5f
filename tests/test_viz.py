from PIL import Image

from jaxlc import viz


def test_viewer_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "sub" / "episode.gif"
    assert viz.main(["--policy", "right", "--seed", "1", "--out", str(out)]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames > 5
        assert gif.size[0] >= 720
    assert "right policy, seed 1" in capsys.readouterr().out
    assert list(out.parent.iterdir()) == [out]  # no temporary file left behind
