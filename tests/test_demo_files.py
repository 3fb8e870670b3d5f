import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlc import EnvConfig, actions
from jaxlc.cli import main as jaxlc
from jaxlc.config import dump_toml, load_config
from jaxlc.demos import format as demo_format
from jaxlc.demos.generate import generate_demos
from jaxlc.demos.planner import PlannerConfig
from jaxlc.demos.recorder import Session


@pytest.fixture(scope="module")
def demos(env, params):
    """Two chunks of 3, the last one padded: the smoke run's 3 demonstrations are one chunk of
    the same program (one compile between them)."""
    return generate_demos(env, params, jax.random.key(0), 5, planner=PlannerConfig(), chunk_size=3)


def test_generated_demos_are_consistent(demos):
    assert demos.num_episodes == 5 and demos.metadata["source"] == "expert"
    assert demos.frames.shape == (demos.num_transitions + 5, 45, 80)
    assert demos.success.sum() >= 4 and not demos.collision.any()
    assert demos.observations().shape == (demos.num_transitions, 45, 80, 4)


def test_round_trip_is_identical(demos, tmp_path, env, params):
    path = tmp_path / "d.npz"
    demo_format.save(demos, path)
    back = demo_format.load(path, env.config, params)
    for f in dataclasses.fields(demo_format.DemoSet):
        if f.name != "metadata":
            np.testing.assert_array_equal(getattr(back, f.name), getattr(demos, f.name))
            assert getattr(back, f.name).dtype == getattr(demos, f.name).dtype
    assert back.metadata == json.loads(json.dumps(demos.metadata))
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]  # no temporary left


def test_frames_rebuild_exactly_the_env_observations(env, params):
    session = Session(env, params, seed=5)
    seen, seen_next = [], []
    for i in range(80):  # crosses at least one episode boundary
        before = np.asarray(session.obs)
        ended = session.act([actions.LANE_RIGHT, actions.MAINTAIN, actions.ACCELERATE][i % 3])
        after = np.asarray(session.last_final_obs) if ended else np.asarray(session.obs)
        seen.append(before)
        seen_next.append(after)
    demos = session.demos()
    assert demos.num_episodes >= 2
    np.testing.assert_array_equal(demos.observations(), np.stack(seen))
    np.testing.assert_array_equal(demos.observations(next_obs=True), np.stack(seen_next))
    starts = np.concatenate([[0], np.cumsum(demos.lengths)[:-1]])
    first = demos.observations()[starts]
    assert all(np.array_equal(o[..., k], o[..., 0]) for o in first for k in range(4))


def _write(path, demos, **changes):
    arrays = {f.name: getattr(demos, f.name) for f in dataclasses.fields(demo_format.DemoSet) if f.name != "metadata"}
    arrays["metadata"] = np.asarray(json.dumps(demos.metadata))
    arrays.update(changes)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"actions": None}, "missing array 'actions'"),
        ({"rewards": "float64"}, "'rewards' must be float32"),
        ({"frames": "flip"}, "'frames' must be"),
        ({"lengths": "short"}, "'lengths'"),
        ({"actions": "bad"}, "'actions' must be in"),
        ({"metadata": "version"}, "demo file format 99"),
        ({"rewards": "nan"}, "'rewards' must be finite, got nan at transition 2"),
    ],
)
def test_validation_errors_name_the_field(demos, tmp_path, change, message):
    ((name, how),) = change.items()
    value = getattr(demos, name, None)
    if how is None:
        value = None
    elif how == "float64":
        value = value.astype(np.float64)
    elif how == "flip":
        value = np.ascontiguousarray(np.swapaxes(value, 1, 2))
    elif how == "short":
        value = value.copy()
        value[0] -= 1
    elif how == "bad":
        value = value.copy()
        value[0] = 7
    elif how == "nan":
        value = value.copy()
        value[2] = np.nan
    elif how == "version":
        value = np.asarray(json.dumps(dict(demos.metadata, format_version=99)))
    path = tmp_path / "bad.npz"
    _write(path, demos, **{name: value})
    with pytest.raises(demo_format.DemoFormatError, match=message):
        demo_format.load(path)


def test_truncated_file_is_reported(demos, tmp_path):
    path = tmp_path / "d.npz"
    demo_format.save(demos, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(demo_format.DemoFormatError, match="truncated or corrupt"):
        demo_format.load(path)


def test_scenario_mismatch_is_reported(demos, tmp_path, params):
    path = tmp_path / "d.npz"
    demo_format.save(demos, path)
    with pytest.raises(demo_format.DemoFormatError, match="env_config.num_vehicles"):
        demo_format.load(path, EnvConfig(num_vehicles=10))
    with pytest.raises(demo_format.DemoFormatError, match="goal_distance"):
        demo_format.load(path, EnvConfig(), params.replace(goal_distance=jnp.float32(300.0)))


@pytest.mark.parametrize("version", [demo_format.FORMAT_VERSION - 1, None])
def test_a_demo_file_of_another_format_is_refused_in_one_line_and_left_alone(demos, tmp_path, capsys, version):
    metadata = {k: v for k, v in demos.metadata.items() if k != "format_version"}
    path = tmp_path / "demos.npz"
    demo_format.save(dataclasses.replace(demos, metadata=metadata | {"format_version": version}), path)
    before = path.read_bytes()
    words = [str(path), f"demo file format {'none' if version is None else version}"]
    words.append(f"reads format {demo_format.FORMAT_VERSION}")
    with pytest.raises(demo_format.DemoFormatError) as err:
        demo_format.load(path)
    assert "\n" not in str(err.value) and all(w in str(err.value) for w in words), str(err.value)
    assert jaxlc(["demos", "info", str(path)]) == 2
    out = capsys.readouterr().err
    assert len(out.strip().splitlines()) == 1 and all(w in out for w in words), out
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["demos.npz"]


def test_a_parameter_the_file_does_not_record_is_named(demos, tmp_path, params):
    recorded = {k: v for k, v in demos.metadata["env_params"].items() if k != ".bev_signal_width"}
    path = tmp_path / "d.npz"
    demo_format.save(dataclasses.replace(demos, metadata={**demos.metadata, "env_params": recorded}), path)
    demo_format.load(path)  # no scenario asked for
    with pytest.raises(demo_format.DemoFormatError, match="does not record env_params.bev_signal_width"):
        demo_format.load(path, EnvConfig(), params)


def test_a_crash_while_writing_leaves_the_old_file(demos, tmp_path, monkeypatch):
    path = tmp_path / "d.npz"
    demo_format.save(demos, path)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        demo_format.save(demos, path)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["d.npz"]


def test_written_files_are_readable_by_others_as_the_umask_allows(demos, tmp_path):
    old = os.umask(0o022)
    try:
        demo_format.save(demos, tmp_path / "d.npz")
        dump_toml(load_config("smoke"), tmp_path / "config.toml")
        os.umask(0o077)
        demo_format.save(demos, tmp_path / "private.npz")
    finally:
        os.umask(old)
    assert [oct(os.stat(tmp_path / n).st_mode & 0o777) for n in ("d.npz", "config.toml", "private.npz")] == [
        "0o644",
        "0o644",
        "0o600",
    ]


def test_merge_and_filter(demos):
    merged = demo_format.merge([demos, demos])
    assert merged.num_episodes == 10 and merged.num_transitions == 2 * demos.num_transitions
    np.testing.assert_array_equal(merged.observations()[demos.num_transitions :], demos.observations())
    marked = dataclasses.replace(demos, collision=np.array([True] + [False] * 4))
    safe = marked.without_collisions()
    assert safe.num_episodes == 4
    np.testing.assert_array_equal(safe.observations(), demos.observations()[demos.lengths[0] :])


GENERATE = ["demos", "generate", "--episodes", "3", "--set", "demos.seed=1"]
PLAIN = ["--set", "demos.observe_steps=0", "--set", "demos.watch_far_lane=false", "--set", "demos.speed_noise=0.0"]


def test_cli_generate_and_info(tmp_path, capsys):
    out = tmp_path / "demos"
    assert jaxlc([*GENERATE, "--out", str(out)]) == 0
    path = out / "expert.npz"  # DIR/<demos.source>.npz
    assert str(path) in capsys.readouterr().out
    # The default config's [demos]: what a training run of it would generate.
    notes = demo_format.load(path).metadata["notes"]
    assert "speed noise 0.5" in notes and "first 1 decisions" in notes and "lane beyond the target lane" in notes
    assert jaxlc(["demos", "info", str(path), str(path)]) == 0
    text = capsys.readouterr().out
    assert "episodes 3" in text and "collisions 0" in text and "lane_right" in text
    assert "all 2 files merged" in text and "episodes 6" in text
    # A file that is not a demo file is named, with what is wrong with it, in one line.
    (tmp_path / "notes.txt").write_text("not an archive")
    np.save(tmp_path / "array.npy", np.zeros(3))
    for name, words in [
        ("missing.npz", "no such demo file"),
        ("notes.txt", "not a demo file"),
        ("array.npy", "not a demo file"),
        (".", "a folder, not a demo file"),
    ]:
        capsys.readouterr()
        assert jaxlc(["demos", "info", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{tmp_path / name}: {words}" in err and "pickle" not in err, err
    bad = tmp_path / "bad"
    assert jaxlc(["demos", "generate", "--set", "demos.observe_steps=-1", "--out", str(bad)]) == 2
    assert jaxlc(["demos", "generate", "--set", "demos.speed_noise=1.5", "--out", str(bad)]) == 2
    assert "demos.speed_noise" in capsys.readouterr().err
    human = ["--set", "demos.source=human_like", "--set", "demos.speed_noise=0", "--set", "demos.hesitation=0.1"]
    assert jaxlc(["demos", "generate", *human, "--out", str(bad)]) == 2
    assert "demos.hesitation" in capsys.readouterr().err and not bad.exists()


@pytest.mark.slow
def test_cli_generate_options_reach_the_demonstrator(tmp_path):
    plain_dir, watched_dir, noisy_dir = tmp_path / "plain", tmp_path / "watched", tmp_path / "noisy"
    assert jaxlc([*GENERATE, *PLAIN, "--out", str(plain_dir)]) == 0
    watched = ["--set", "demos.observe_steps=2", "--set", "demos.watch_far_lane=true"]
    assert jaxlc([*GENERATE, *PLAIN, *watched, "--out", str(watched_dir)]) == 0
    w = demo_format.load(watched_dir / "expert.npz")
    first_two = np.concatenate([w.actions[start : start + 2] for start in np.cumsum(np.r_[0, w.lengths[:-1]])])
    assert actions.LANE_RIGHT not in first_two and "first 2 decisions" in w.metadata["notes"]
    assert "lane beyond the target lane" in w.metadata["notes"]
    assert jaxlc([*GENERATE, *PLAIN, "--set", "demos.speed_noise=0.5", "--out", str(noisy_dir)]) == 0
    n, plain = demo_format.load(noisy_dir / "expert.npz"), demo_format.load(plain_dir / "expert.npz")
    assert "speed noise 0.5" in n.metadata["notes"] and "speed noise" not in plain.metadata["notes"]
    assert np.mean(n.actions == actions.MAINTAIN) < np.mean(plain.actions == actions.MAINTAIN) - 0.1
