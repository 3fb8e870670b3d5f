"""Config files: loading, validation errors that name the key, overrides, round trip."""

import dataclasses
import os

import jax
import numpy as np
import pytest

from jaxlc.agent.bc import BCHyper
from jaxlc.agent.d3qn import D3QNConfig, D3QNHyper
from jaxlc.config import (
    CONFIG_DIR,
    DEMONSTRATOR_FIELDS,
    FORMAT_VERSION,
    SECTIONS,
    Config,
    ConfigError,
    DemoSection,
    HyperSection,
    TeacherSection,
    apply_overrides,
    builtin_configs,
    config_fields,
    config_path,
    dump_toml,
    dumps_toml,
    field_comments,
    load_config,
    parse_override,
    to_dict,
)
from jaxlc.demos import expert as expert_lib
from jaxlc.demos.planner import PlannerConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILTIN = ["default", "quick", "paper", "smoke"]


def test_the_builtin_configs_are_package_data_and_configs_links_to_them():
    assert sorted(builtin_configs()) == sorted(BUILTIN)
    assert os.path.samefile(os.path.join(ROOT, "configs"), CONFIG_DIR)


@pytest.mark.parametrize("name", BUILTIN)
def test_shipped_configs_load_and_validate(name):
    cfg = load_config(name)
    assert cfg == load_config(f"{name}.toml") == load_config(os.path.join(CONFIG_DIR, f"{name}.toml"))
    assert cfg.run.name == name
    assert cfg.num_chunks >= 1
    cfg.agent_config()  # builds a valid D3QNConfig
    assert cfg.replay.capacity >= cfg.train.num_envs


def test_default_toml_is_generated_from_the_defaults():
    """One source of defaults: the dataclasses. configs/default.toml is their printout."""
    with open(os.path.join(CONFIG_DIR, "default.toml")) as f:
        text = f.read()
    assert text == dumps_toml(Config()), "configs/default.toml is stale: jaxlc config > jaxlc/configs/default.toml"
    assert load_config("default") == load_config(None) == Config()


def test_docs_configs_pin_what_earlier_defaults_trained():
    """docs/configs rebuild the earlier defaults from today's: V3 is the default with four methods
    and both ensemble rules, V1 and V2 build on it, Q3 is quick without pre-training."""
    v3 = load_config(os.path.join(ROOT, "docs", "configs", "default_v3.toml"))
    assert v3 == apply_overrides(
        Config(),
        [
            'run.name="default-v3"',
            'run.methods=["d3qn_demo", "d3qn", "bc", "d3qn_dagger"]',
            'eval.ensembles=["unanimous", "mean"]',
        ],
    )
    for name in ("default_v1", "default_v2"):  # built on v3: four methods, both ensemble rules
        cfg = load_config(os.path.join(ROOT, "docs", "configs", f"{name}.toml"))
        assert cfg.run.methods == v3.run.methods and cfg.eval.ensembles == v3.eval.ensembles
        assert cfg.agent.conv_features == (16, 32, 64) and cfg.agent.hidden == (256, 128)
    q3 = load_config(os.path.join(ROOT, "docs", "configs", "quick_v3.toml"))
    quick = load_config("quick")
    assert quick.train.pretrain_updates > 0 and q3.run.methods == v3.run.methods
    assert q3.train == dataclasses.replace(quick.train, pretrain_updates=0)  # Q3 had no pre-training


def test_docs_configs_for_many_roads_differ_from_default_randomized_as_they_say():
    docs = lambda name: load_config(os.path.join(ROOT, "docs", "configs", f"{name}.toml"))
    randomized, gauge, dagger = (
        docs("default_randomized"),
        docs("default_randomized_gauge"),
        docs("default_randomized_dagger"),
    )
    assert randomized.randomize and randomized.env.goal_gauge == 0.0
    assert gauge == apply_overrides(randomized, ['run.name="default-randomized-gauge"', "env.goal_gauge=300.0"])
    plan = ["demos.cruise_time=50.0", "demos.deadline_margin=40.0"]
    dagger_overrides = ['run.name="default-randomized-dagger"', 'run.methods=["d3qn_dagger"]', *plan]
    assert dagger == apply_overrides(gauge, dagger_overrides)


@pytest.mark.parametrize("name", BUILTIN)
def test_a_printed_config_loads_back_to_the_same_config(tmp_path, name):
    cfg = load_config(name, ["train.env_steps=5000", "scenario.traffic_speed_max=12.5"])
    (tmp_path / "printed.toml").write_text(dumps_toml(cfg))
    assert load_config(tmp_path / "printed.toml") == cfg


@pytest.mark.parametrize("name", BUILTIN)
def test_overrides_apply_to_a_loaded_config(name):
    cfg = load_config(name)
    assert apply_overrides(cfg, []) == cfg
    changed = apply_overrides(cfg, ["hyper.gamma=0.5", "agent.hidden=[8]", "scenario.goal_distance=200"])
    assert changed == load_config(name, ["hyper.gamma=0.5", "agent.hidden=[8]", "scenario.goal_distance=200"])
    with pytest.raises(ConfigError, match="hyper.gamma"):
        apply_overrides(cfg, ["hyper.gamma=2"])


def test_every_config_field_says_what_it_does():
    for name, cls in SECTIONS.items():
        comments = field_comments(cls)
        for field in config_fields(cls).values():
            above, after = comments[field.name]
            assert above or after, f"{name}.{field.name} has no comment in its dataclass"


def test_an_unknown_config_name_lists_the_builtin_ones():
    with pytest.raises(ConfigError) as err:
        load_config("quik")
    assert "quik" in str(err.value) and "quick" in str(err.value)


@pytest.mark.parametrize("env_steps", [120_000, 60_000, 10_000])
def test_schedules_are_fractions_of_the_run(env_steps):
    """--set train.env_steps=N keeps every schedule consistent: the step size decays over
    exactly the run's updates, epsilon over the same share of its env steps, and BC's steps
    grow with the run."""
    cfg = load_config(None, [f"train.env_steps={env_steps}"])
    hyper = cfg.hyper_params()
    assert cfg.num_updates == cfg.num_chunks * cfg.train.chunk_steps * cfg.train.updates_per_step
    assert float(hyper.lr_decay_steps) == cfg.num_updates
    np.testing.assert_allclose(float(hyper.epsilon_decay_steps), env_steps / 12, rtol=1e-6)


def test_bc_stopping_settings_name_themselves_when_out_of_range():
    for key in ("bc.holdout=1", "bc.patience=0", "bc.max_steps=0"):
        with pytest.raises(ConfigError, match=key.split("=")[0]):
            load_config(None, [key])


def test_randomize_ranges_reach_the_params_and_survive_a_round_trip(tmp_path):
    cfg = load_config(None, ["scenario.randomize.lane_width=[3.0, 3.75]", "scenario.randomize.num_vehicles=[8, 15]"])
    assert cfg.randomize == (("lane_width", (3.0, 3.75)), ("num_vehicles", (8.0, 15.0)))
    assert cfg.env_params().randomize.active() == {"lane_width": (3.0, 3.75), "num_vehicles": (8.0, 15.0)}
    dump_toml(cfg, tmp_path / "c.toml")
    text = (tmp_path / "c.toml").read_text()
    assert "[scenario.randomize]" in text and "num_vehicles = [8, 15]\n" in text  # counts stay whole numbers
    assert load_config(tmp_path / "c.toml") == cfg
    assert load_config(None).env_params().randomize.active() == {}


@pytest.mark.parametrize("edit", [("format_version = 1\n", "format_version = 0\n"), ("format_version = 1\n", "")])
def test_a_run_config_of_another_format_is_refused_in_one_line_and_nothing_changes(tmp_path, capsys, edit):
    from jaxlc.cli import main as jaxlc
    from jaxlc.harness.rundir import open_run_dir

    run_dir = tmp_path / "run"
    open_run_dir(load_config("smoke"), str(run_dir), resume=False)
    config = run_dir / "config.toml"
    assert edit[0] in config.read_text()
    config.write_text(config.read_text().replace(*edit))
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    found = "0" if edit[1] else "none"
    words = [str(config), f"config file format {found}", f"reads format {FORMAT_VERSION}"]
    with pytest.raises(ConfigError) as err:
        open_run_dir(None, str(run_dir), resume=True)
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value), str(err.value)
    for argv in (["train", "--resume", str(run_dir)], ["evaluate", str(run_dir)]):
        assert jaxlc(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and all(w in err for w in words), err
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before
    # A hand-written config may leave the version out; one that names another is refused too.
    if not edit[1]:
        assert load_config(config) == load_config("smoke")
    with pytest.raises(ConfigError, match="config file format 0"):
        load_config(write(tmp_path, "format_version = 0\n[train]\nbatch_size = 4\n"))


def test_paper_config_has_table_2_values():
    cfg = load_config("paper")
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
        ("[eval]\nchange_margin = inf\n", ["eval.change_margin", "finite number"]),
        ("[train]\nnum_envs = 8\n[replay]\ncapacity = 4\n", ["replay.capacity", "num_envs"]),
        ("[train\n", ["not valid TOML"]),
        ("[hyper]\nlearning_rate = inf\n", ["hyper.learning_rate", "a finite number"]),
        ("[replay]\nalpha = nan\n", ["replay.alpha", "a finite number"]),
        ("[hyper]\nepsilon_decay_fraction = inf\n", ["hyper.epsilon_decay_fraction", "a finite number"]),
        ("[scenario]\ngoal_distance = inf\n", ["scenario.goal_distance", "a finite number"]),
        ("[scenario]\nnum_vehicles = 9.5\n", ["scenario.num_vehicles", "a whole number"]),
        ("[scenario.randomize]\nlane_widht = [3.0, 3.5]\n", ["scenario.randomize.lane_widht", "lane_width"]),
        ("[scenario.randomize]\nlane_width = [3.5, 3.0]\n", ["scenario.randomize.lane_width", "low <= high"]),
        ("[scenario.randomize]\nlane_width = 3.0\n", ["scenario.randomize.lane_width", "[low, high]"]),
        ("[scenario.randomize]\nlane_width = [1.0, 3.0]\n", ["randomize.lane_width", "widest vehicle"]),
        ("[scenario.randomize]\nnum_vehicles = [8.5, 15]\n", ["scenario.randomize.num_vehicles", "whole numbers"]),
        ("[scenario.randomize]\nnum_vehicles = [8, 30]\n", ["randomize.num_vehicles", "EnvConfig.num_vehicles = 15"]),
        ("[train]\nbatch_size = 64\n[replay]\ncapacity = 32\n", ["replay.capacity", "train.batch_size = 64"]),
        ("[planner]\nhorizon = 0\n", ["planner.horizon", "a positive integer"]),
        ("[planner]\nnow_checks = [0, 6]\n", ["planner.now_checks", "GAP_CHECKS"]),
    ],
)
def test_bad_values_name_the_key(tmp_path, text, words):
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, text))
    for w in words:
        assert w in str(err.value), str(err.value)
    assert "c.toml" in str(err.value)  # the file is named too


def test_a_folder_or_a_binary_file_as_config_is_named(tmp_path):
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)))
    (tmp_path / "child.toml").write_text('base = "."\n')
    for path, words in [
        (tmp_path, "is a folder"),
        (tmp_path / "binary.toml", "not valid TOML"),
        (tmp_path / "child.toml", "cannot be read"),
    ]:
        with pytest.raises(ConfigError, match=words) as err:
            load_config(path)
        assert str(path) in str(err.value)


def test_missing_file_is_named():
    with pytest.raises(ConfigError, match="'nowhere.toml' does not exist"):
        load_config("nowhere.toml")
    with pytest.raises(ConfigError, match="'nowhere' is not a built-in config"):
        load_config("nowhere")


def test_built_in_names_resolve_before_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "smoke").mkdir()  # a folder named like a built-in config
    (tmp_path / "quick").write_text("[run]\nseeds = 1\n")  # and a file without the suffix
    assert load_config("smoke") == load_config(config_path("smoke"))
    assert config_path("quick") == os.path.join(CONFIG_DIR, "quick.toml")
    assert load_config("./quick").run.seeds == 1  # a separator makes it a path
    with pytest.raises(ConfigError, match="is a folder"):
        load_config("./smoke")


def test_overrides_are_typed_and_checked():
    assert parse_override("demos.source=human_like") == ("demos", "source", "human_like")
    assert parse_override("train.env_steps=100") == ("train", "env_steps", 100)
    assert parse_override('run.methods=["bc"]') == ("run", "methods", ["bc"])
    cfg = load_config(
        None, ["train.env_steps=2000", "demos.source=human_like", "demos.speed_noise=0", "scenario.goal_distance=300"]
    )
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
    assert float(load_config(None).demonstrator_params().speed_noise) == 0.5
    assert float(load_config(None, ["demos.speed_noise=0"]).demonstrator_params().speed_noise) == 0.0
    cfg = load_config(None, ["demos.speed_noise=0.3", "demos.hesitation=0.1", "demos.observe_steps=1"])
    demonstrator, teacher = cfg.demonstrator_params(), cfg.teacher_params()
    assert float(demonstrator.speed_noise) == pytest.approx(0.3)
    assert float(demonstrator.hesitation) == pytest.approx(0.1)
    assert int(demonstrator.observe_steps) == 1
    assert float(teacher.speed_noise) == 0.0 and float(teacher.hesitation) == 0.0
    human = load_config(None, ["demos.source=human_like", "demos.speed_noise=0"]).demonstrator_params()
    assert float(human.hesitation) == 0.5 and float(human.speed_noise) == pytest.approx(0.1)
    with pytest.raises(ConfigError, match=r"demos.speed_noise.*\[0, 1\]"):
        load_config(None, ["demos.speed_noise=1.5"])
    with pytest.raises(ConfigError, match="demos.hesitation.*human_like"):
        load_config(None, ["demos.source=human_like", "demos.speed_noise=0", "demos.hesitation=0.2"])


def test_the_teacher_watches_the_far_lane_when_the_demonstrator_does():
    assert float(load_config(None, ["demos.watch_far_lane=false"]).teacher_params().watch_far_lane) == 0.0
    cfg = load_config(None, ["demos.watch_far_lane=true", "demos.observe_steps=2"])
    teacher = cfg.teacher_params()
    assert float(teacher.watch_far_lane) == 1.0 and int(teacher.observe_steps) == 2


def test_the_teacher_drives_with_the_demonstrators_speed_plan():
    plan = ["demos.cruise_time=50", "demos.deadline_margin=40"]
    for extra in ([], ["demos.source=human_like", "demos.speed_noise=0"]):
        cfg = load_config(None, plan + extra)
        for expert in (cfg.demonstrator_params(), cfg.teacher_params()):
            assert float(expert.cruise_time) == 50.0 and float(expert.deadline_margin) == 40.0
    with pytest.raises(ConfigError, match=r"demos.cruise_time.*> 0"):
        load_config(None, ["demos.cruise_time=0"])
    with pytest.raises(ConfigError, match=r"demos.deadline_margin.*>= 0"):
        load_config(None, ["demos.deadline_margin=-1"])


def test_round_trip_through_toml(tmp_path):
    cfg = load_config("smoke", ["scenario.traffic_speed_max=12.5", "hyper.l2_weight=1e-5"])
    dump_toml(cfg, tmp_path / "out.toml")
    again = load_config(tmp_path / "out.toml")
    assert again == cfg
    np.testing.assert_allclose(float(again.env_params().traffic_speed_max), 12.5)


def test_defaults_are_frozen():
    cfg = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.train.batch_size = 3  # type: ignore[misc]


def test_base_config_is_inherited_key_by_key(tmp_path):
    (tmp_path / "parent.toml").write_text(
        '[run]\nname = "parent"\nseeds = 4\n[train]\nenv_steps = 5000\nbatch_size = 16\n'
    )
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
    """Only the run's name and length differ; epsilon decays over the same transitions."""
    quick, default = load_config("quick"), load_config("default")
    assert quick.train.env_steps * 3 == default.train.env_steps and quick.run.name == "quick"
    assert float(quick.hyper_params().epsilon_decay_steps) == float(default.hyper_params().epsilon_decay_steps)
    assert quick.bc.max_steps * 3 == default.bc.max_steps
    same = lambda c: dataclasses.replace(c, run=default.run, train=default.train, hyper=default.hyper, bc=default.bc)
    assert same(quick) == same(default)
    assert dataclasses.replace(quick.hyper, epsilon_decay_fraction=0) == dataclasses.replace(
        default.hyper, epsilon_decay_fraction=0
    )


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


# Where the run config is relative (fractions of the run) and the agent absolute (counts).
AS_COUNTS = {
    "lr_decay_fraction": "lr_decay_steps",
    "epsilon_decay_fraction": "epsilon_decay_steps",
}


def test_the_hyper_section_is_the_agents_hyperparameters_field_for_field():
    """[hyper] gives the schedules as fractions of the run, D3QNHyper (traced) as counts: a field
    added to one side only fails here; D3QNHyper has no defaults to disagree."""
    assert {AS_COUNTS.get(n, n) for n in _fields(HyperSection)} == _fields(D3QNHyper)
    defaulted = [f.name for f in dataclasses.fields(D3QNHyper) if f.default is not dataclasses.MISSING]
    assert defaulted == []


def test_the_agent_and_bc_sections_are_the_agents_own_dataclasses():
    """[agent] is D3QNConfig and [bc] BCHyper: their fields (but what the code derives) are the
    keys, their comments the config's; the derived fields are neither read nor written."""
    assert SECTIONS["agent"] is D3QNConfig and SECTIONS["bc"] is BCHyper
    written = to_dict(Config())
    assert set(written["agent"]) == _fields(D3QNConfig) - {"num_actions", "teacher_margin"}
    assert set(written["bc"]) == _fields(BCHyper)
    assert "conv_features" in field_comments(D3QNConfig) and "holdout" in field_comments(BCHyper)
    with pytest.raises(ConfigError, match="unknown key agent.num_actions"):
        load_config(None, ["agent.num_actions=3"])


def test_the_planner_section_is_the_demonstrators_search():
    """[planner] is PlannerConfig itself: the run's demonstrator searches with it (demos.plan),
    and --set reaches it."""
    assert SECTIONS["planner"] is PlannerConfig and Config().planner == PlannerConfig()
    cfg = load_config(None, ["planner.now_checks=[0, 3]", "planner.horizon=12"])
    assert cfg.demonstrator_planner() == PlannerConfig(now_checks=(0, 3), horizon=12)
    assert load_config(None, ["demos.plan=false"]).demonstrator_planner() is None


@pytest.mark.parametrize("name", BUILTIN)
def test_the_library_dataclasses_carry_the_sections_values(name):
    cfg = load_config(name)
    assert cfg.agent_config() == dataclasses.replace(cfg.agent, num_actions=cfg.make_env().num_actions)
    assert not cfg.agent_config().teacher_margin
    hyper = cfg.hyper_params()
    for key, value in dataclasses.asdict(cfg.hyper).items():
        count = {"lr_decay_fraction": cfg.num_updates, "epsilon_decay_fraction": cfg.train.env_steps}
        want = value * count[key] if key in count else value
        assert getattr(hyper, AS_COUNTS.get(key, key)) == np.float32(want), key
    bc = cfg.bc_hyper()
    for key, value in dataclasses.asdict(cfg.bc).items():
        assert getattr(bc, key) == (np.float32(value) if key == "learning_rate" else value), key


def test_the_factories_are_the_configs():
    """The library dataclasses are built from a config (with ``overrides``), not by factories
    of their own: one set of defaults."""
    assert Config().agent_config(twin=True) == dataclasses.replace(Config().agent_config(), twin=True)
    assert float(Config().hyper_params().gamma) == np.float32(HyperSection.gamma)
    paper = load_config("paper").hyper_params()
    assert load_config("paper").hyper_params(gamma=0.5) == paper.replace(gamma=np.float32(0.5))
    assert Config().bc_hyper(max_steps=3).max_steps == 3
    for cls in (D3QNConfig, D3QNHyper, BCHyper):
        assert not hasattr(cls, "default") and not hasattr(cls, "paper"), cls
    assert Config().agent == D3QNConfig() and Config().bc == BCHyper()  # the parts' defaults are the config's
    with pytest.raises(TypeError):
        Config().agent_config(conv_feature=(8,))  # a typo is no new field
    with pytest.raises(TypeError, match="speed_nose"):
        expert_lib.ExpertParams.default(speed_nose=0.1)


def test_the_teacher_and_the_demonstrator_are_the_scripted_experts_own():
    """[teacher] defaults to the demonstrator's gaps and [demos]' expert fields are its
    fields by name, so neither can drift from jaxlc.demos.expert."""
    expert = expert_lib.ExpertParams
    assert set(expert_lib.DEFAULTS) == _fields(expert)
    assert _fields(TeacherSection) <= _fields(expert)
    assert {n: getattr(TeacherSection(), n) for n in _fields(TeacherSection)} == {
        n: expert_lib.DEFAULTS[n] for n in _fields(TeacherSection)
    }
    assert set(DEMONSTRATOR_FIELDS) <= _fields(expert) & _fields(DemoSection)
    d = DemoSection()
    same = lambda a, b: jax.tree.all(jax.tree.map(lambda x, y: x.dtype == y.dtype and x == y, a, b))
    assert same(
        Config().teacher_params(), expert.default(observe_steps=d.observe_steps, watch_far_lane=d.watch_far_lane)
    )
    assert same(Config().demonstrator_params(), expert.default(**{k: getattr(d, k) for k in DEMONSTRATOR_FIELDS}))
    human = expert.human_like(observe_steps=d.observe_steps, watch_far_lane=d.watch_far_lane)
    assert same(
        apply_overrides(Config(), ["demos.source=human_like", "demos.speed_noise=0"]).demonstrator_params(), human
    )
    # The comment of [demos] names the human-like preset's noise: it must be the preset's.
    noise = f"{expert_lib.HUMAN_LIKE['hesitation']} and {expert_lib.HUMAN_LIKE['speed_noise']}"
    assert noise in " ".join(field_comments(DemoSection)["hesitation"][0])
