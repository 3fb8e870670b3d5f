"""Config files: loading, validation errors that name the key, overrides, round trip."""

import dataclasses
import os

import numpy as np
import pytest

from jaxlc.config import Config, ConfigError, dump_toml, load_config, parse_override

CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


@pytest.mark.parametrize("name", ["default", "quick", "paper", "smoke"])
def test_shipped_configs_load_and_validate(name):
    cfg = load_config(os.path.join(CONFIGS, f"{name}.toml"))
    assert cfg.run.name == name
    assert cfg.num_chunks >= 1
    cfg.agent_config()  # builds a valid D3QNConfig
    assert cfg.replay.capacity >= cfg.train.num_envs


@pytest.mark.parametrize("name", ["default", "quick"])
def test_step_size_decays_over_exactly_the_run(name):
    """lr_decay_steps is a count of updates, not env steps: when env_steps changes it must
    follow, or the step size stops decaying early or never reaches its final value."""
    cfg = load_config(os.path.join(CONFIGS, f"{name}.toml"))
    assert cfg.hyper.lr_decay_steps == cfg.num_chunks * cfg.train.chunk_steps * cfg.train.updates_per_step


def test_paper_config_has_table_2_values():
    cfg = load_config(os.path.join(CONFIGS, "paper.toml"))
    assert (cfg.train.batch_size, cfg.hyper.learning_rate, cfg.hyper.gamma) == (64, 0.005, 0.9)
    assert (cfg.hyper.epsilon_start, cfg.hyper.epsilon_end) == (1.0, 0.1)
    assert cfg.run.seeds == 5 and cfg.agent.conv_features == (16, 32, 64) and cfg.agent.hidden == (256, 128)


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, words",
    [
        ("[train]\nbatchsize = 3\n", ["unknown key train.batchsize", "batch_size"]),
        ("[trian]\n", ["unknown section [trian]", "train"]),
        ("[train]\nbatch_size = 0\n", ["train.batch_size", ">= 1"]),
        ("[train]\nbatch_size = 2.5\n", ["train.batch_size", "an integer"]),
        ("[replay]\ndemo_share = 1.5\n", ["replay.demo_share", "[0, 1]"]),
        ("[replay]\nmode = 'greedy'\n", ["replay.mode", "prioritized"]),
        ("[run]\nmethods = ['d3qn', 'ppo']\n", ["run.methods", "d3qn_demo"]),
        ("[hyper]\ngamma = 1.0\n", ["hyper.gamma", "(0, 1)"]),
        ("[agent]\nconv_features = [4, 4, 4, 4, 4, 4]\n", ["agent.conv_features", "45 x 80"]),
        ("[scenario]\ngoal_distnce = 3\n", ["scenario.goal_distnce", "goal_distance"]),
        ("[env]\nnum_vehicles = 200\n", ["[env]", "num_vehicles"]),
        ("[eval]\nbaselines = ['nobody']\n", ["eval.baselines", "expert"]),
        ("[eval]\nchange_margin = -0.1\n", ["eval.change_margin", "finite number >= 0"]),
        ("[eval]\nchange_margin = inf\n", ["eval.change_margin", "finite number >= 0"]),
        ("[train]\nnum_envs = 8\n[replay]\ncapacity = 4\n", ["replay.capacity", "num_envs"]),
        ("[train\n", ["not valid TOML"]),
    ],
)
def test_bad_values_name_the_key(tmp_path, text, words):
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, text))
    for w in words:
        assert w in str(err.value), str(err.value)
    assert "c.toml" in str(err.value)  # the file is named too


def test_missing_file_is_named():
    with pytest.raises(ConfigError, match="nowhere.toml"):
        load_config("nowhere.toml")


def test_overrides_are_typed_and_checked():
    assert parse_override("demos.source=human_like") == ("demos", "source", "human_like")
    assert parse_override("train.env_steps=100") == ("train", "env_steps", 100)
    assert parse_override('run.methods=["bc"]') == ("run", "methods", ["bc"])
    cfg = load_config(None, ["train.env_steps=2000", "demos.source=human_like", "scenario.goal_distance=300"])
    assert cfg.train.env_steps == 2000 and cfg.demos.source == "human_like"
    assert float(cfg.env_params().goal_distance) == 300.0
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("env_steps=3")
    with pytest.raises(ConfigError, match="demos.source"):
        load_config(None, ["demos.source=keyboard"])
    with pytest.raises(ConfigError, match="demos.observe_steps"):
        load_config(None, ["demos.observe_steps=-1"])
    with pytest.raises(ConfigError, match="demos.watch_far_lane"):
        load_config(None, ["demos.watch_far_lane=2"])


def test_demonstrator_noise_reaches_the_demonstrator_and_not_the_teacher():
    assert float(load_config(None).demonstrator_params().speed_noise) == 0.0
    cfg = load_config(None, ["demos.speed_noise=0.3", "demos.hesitation=0.1", "demos.observe_steps=1"])
    demonstrator, teacher = cfg.demonstrator_params(), cfg.teacher_params()
    assert float(demonstrator.speed_noise) == pytest.approx(0.3)
    assert float(demonstrator.hesitation) == pytest.approx(0.1)
    assert int(demonstrator.observe_steps) == 1
    assert float(teacher.speed_noise) == 0.0 and float(teacher.hesitation) == 0.0
    human = load_config(None, ["demos.source=human_like"]).demonstrator_params()
    assert float(human.hesitation) == 0.5 and float(human.speed_noise) == pytest.approx(0.1)
    with pytest.raises(ConfigError, match=r"demos.speed_noise.*\[0, 1\]"):
        load_config(None, ["demos.speed_noise=1.5"])
    with pytest.raises(ConfigError, match="demos.hesitation.*human_like"):
        load_config(None, ["demos.source=human_like", "demos.hesitation=0.2"])


def test_the_teacher_watches_the_far_lane_when_the_demonstrator_does():
    assert float(load_config(None).teacher_params().watch_far_lane) == 0.0
    cfg = load_config(None, ["demos.watch_far_lane=true", "demos.observe_steps=1"])
    teacher = cfg.teacher_params()
    assert float(teacher.watch_far_lane) == 1.0 and int(teacher.observe_steps) == 1


def test_round_trip_through_toml(tmp_path):
    cfg = load_config(os.path.join(CONFIGS, "smoke.toml"), ["scenario.traffic_speed_max=12.5", "hyper.l2_weight=1e-5"])
    dump_toml(cfg, tmp_path / "out.toml")
    again = load_config(tmp_path / "out.toml")
    assert again == cfg
    np.testing.assert_allclose(float(again.env_params().traffic_speed_max), 12.5)


def test_defaults_are_frozen():
    cfg = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.train.batch_size = 3  # type: ignore[misc]


def test_base_config_is_inherited_key_by_key(tmp_path):
    (tmp_path / "parent.toml").write_text('[run]\nname = "parent"\nseeds = 4\n[train]\nenv_steps = 5000\nbatch_size = 16\n')
    (tmp_path / "sub").mkdir()
    child = tmp_path / "sub" / "child.toml"
    child.write_text('base = "../parent.toml"\n[train]\nenv_steps = 3000\n')
    cfg = load_config(child, ["train.batch_size=8"])
    assert (cfg.run.name, cfg.run.seeds) == ("parent", 4)  # from the base
    assert (cfg.train.env_steps, cfg.train.batch_size) == (3000, 8)  # the child's key, then the override
    child.write_text('base = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match="nowhere.toml"):
        load_config(child)
    (tmp_path / "parent.toml").write_text('base = "sub/child.toml"\n')
    child.write_text('base = "../parent.toml"\n')
    with pytest.raises(ConfigError, match="leads back"):
        load_config(child)


def test_quick_config_is_the_default_with_a_third_of_the_steps():
    """Only the run's name and length (and what scales with it) differ."""
    quick, default = (load_config(os.path.join(CONFIGS, f"{n}.toml")) for n in ("quick", "default"))
    assert quick.train.env_steps * 3 == default.train.env_steps and quick.run.name == "quick"
    unscaled = lambda c: dataclasses.replace(
        c, run=default.run, train=dataclasses.replace(c.train, env_steps=0),
        hyper=dataclasses.replace(c.hyper, lr_decay_steps=0), bc=dataclasses.replace(c.bc, num_steps=0),
    )  # fmt: skip
    assert unscaled(quick) == unscaled(default)
