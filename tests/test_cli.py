"""The jaxlc command line: every command parses, a flag means the same on every command, and
bad input is one line on stderr with exit status 2. Parsing and configs only (no training)."""

import argparse
import os
import subprocess
import sys

import pytest

from jaxlc.cli import build_parser, main
from jaxlc.cli.common import SPLIT_NAMES, ensemble_rules
from jaxlc.config import builtin_configs, load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def commands(parser=None, path=()):
    """(path, parser) of every command and subcommand, e.g. (("analyse", "caution"), parser)."""
    parser = parser or build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from commands(sub, (*path, name))


def options(parser) -> dict:
    return {flag: action for action in parser._actions for flag in action.option_strings}


def test_help_lists_every_command_in_one_line(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    for name in ("train", "evaluate", "ablate", "analyse", "demos", "viz", "config"):
        (line,) = [line for line in lines if line.split()[:1] == [name]]
        assert len(line.split()) > 2, line  # the name and its one-line help


@pytest.mark.parametrize("path", [path for path, _ in commands()], ids=" ".join)
def test_every_command_has_help_with_examples(path, capsys):
    with pytest.raises(SystemExit) as done:
        main([*path, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: jaxlc {' '.join(path)}")
    examples = [line for line in text.split("examples:\n", 1)[1].splitlines() if line.strip()]
    assert 2 <= len(examples) <= 4 and all(line.startswith("  jaxlc ") for line in examples), examples


def test_python_m_jaxlc_is_the_same_command_line():
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for module, words in (("jaxlc", ["--help"]), ("jaxlc.train", ["--help"])):
        done = subprocess.run(
            [sys.executable, "-m", module, *words],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            check=False,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert ("COMMAND" if module == "jaxlc" else "usage: jaxlc train") in done.stdout


def test_a_flag_means_the_same_on_every_command():
    seen = set()
    for path, parser in commands():
        flags = options(parser)
        seen |= set(flags)
        assert "--seed" not in flags, path  # say which seed: --seeds, --eval-seed or --scenario-seed
        if "--out" in flags:
            out = flags["--out"]
            assert out.metavar == "DIR" and out.help.startswith("directory"), path
        for name in ("--seeds", "--episodes", "--scenario-seed"):
            if name in flags:
                assert flags[name].type is int and flags[name].metavar in ("N", "S"), (path, name)
        if "--config" in flags:
            assert flags["--config"].metavar == "NAME|FILE" and flags["--config"].default is None, path
            assert "--set" in flags, path  # a config read is always overridable
        if "--set" in flags:
            assert flags["--set"].metavar == "SECTION.KEY=VALUE" and flags["--set"].default == [], path
        if "--eval-seed" in flags:  # one scenario seed; a list is --eval-seeds
            assert flags["--eval-seed"].type is int and flags["--eval-seed"].metavar == "S", path
        if "--eval-seeds" in flags:
            assert flags["--eval-seeds"].type("5, 6") == [5, 6] and flags["--eval-seeds"].metavar == "S1,S2,...", path
        if "--split" in flags:  # a command that chooses a setting defaults to tuning, one that reports to the run's
            split = flags["--split"]
            assert split.choices == SPLIT_NAMES and split.default is None, path
            assert "default: tuning" in split.help or "default: the run's" in split.help, path
        if "--ensemble" in flags:  # the run's eval.ensembles by default, "none" for none
            ensemble = flags["--ensemble"]
            assert ensemble.default is None and ensemble.metavar == "RULES|none", path
            assert "default: the run's eval.ensembles" in ensemble.help, path
        if "--policy" in flags:
            assert flags["--policy"].metavar == "P|PATH", path  # a reference policy or an exported file
    assert {"--seeds", "--eval-seed", "--eval-seeds", "--scenario-seed", "--out", "--config"} <= seen
    assert {"--set", "--episodes", "--split", "--ensemble"} <= seen
    assert (
        ensemble_rules(None) is None
        and ensemble_rules("none") == []
        and ensemble_rules("mean, unanimous")
        == [
            "mean",
            "unanimous",
        ]
    )


def test_every_analysis_is_listed_in_the_help():
    parser = dict(commands())[("analyse",)]
    choices = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert set(choices) == {"caution", "collisions", "robustness", "tradeoff", "fisher"}
    for name in choices:
        assert name in parser.description, name


def test_print_config_prints_toml_that_loads_back(tmp_path, capsys):
    assert main(["train", "--print-config", "--config", "smoke", "--set", "train.env_steps=200"]) == 0
    path = tmp_path / "printed.toml"
    path.write_text(capsys.readouterr().out)
    assert load_config(str(path)) == load_config("smoke", ["train.env_steps=200"])
    assert main(["config", "--config", "smoke", "--set", "train.env_steps=200"]) == 0
    assert capsys.readouterr().out == path.read_text()  # jaxlc config prints the same
    assert main(["config"]) == 0  # the defaults: the built-in "default"
    assert load_config(None) == load_config("default")
    assert main(["config", "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()[-len(builtin_configs()) :]
    assert [line.split()[0] for line in listed] == list(builtin_configs())


def test_a_study_prints_the_config_it_runs(tmp_path, capsys):
    argv = ["ablate", "demo_episodes", "--values", "1,3", "--config", "smoke", "--seeds", "3", "--print-config"]
    assert main(argv) == 0
    path = tmp_path / "study.toml"
    path.write_text(capsys.readouterr().out)
    cfg = load_config(str(path))
    assert cfg.run.methods == ("d3qn_demo",) and cfg.run.seeds == 3 and cfg.eval.baselines == ()
    arms = ["--arm", "config", "--arm", "hyper.gamma=0.9", "teacher.min_ttc=4"]
    assert main(["ablate", "hyper", *arms, "--config", "smoke", "--print-config"]) == 0


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: "), err
    return err


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["train", "--print-config", "--set", "hyper.gama=1"], "hyper.gama"),
        (["config", "--set", "train.env_steps=0"], "train.env_steps"),
        (["config", "--config", "nope"], "'nope'"),
        (["train", "--print-config", "--methods", "d3qn,ppo"], "run.methods"),
        (["ablate", "hyper", "--values", "0.9"], "--values"),
        (["ablate", "hyper", "--config", "smoke", "--arm", "hyper.gama=0.9", "--print-config"], "hyper.gama"),
        (["ablate", "hyper", "--arm", "train.env_steps=100", "--print-config"], "train.env_steps"),
        (["ablate", "demo_share", "--arm", "hyper.gamma=0.9"], "--arm"),
        (["ablate", "hyper", "--print-config"], "--arm"),
        (["ablate", "dropout"], "'dropout'"),
        (["ablate", "--resume", "somewhere", "--seeds", "2"], "--seeds"),
        (["ablate", "--resume", "somewhere", "--print-config"], "somewhere"),
        (["train", "--resume", "somewhere", "--print-config"], "somewhere"),
        (["analyse", "tradeoff", "--setting", "label"], "--setting label"),
        (["demos", "info", "missing.npz"], "missing.npz"),
    ],
)
def test_a_bad_input_is_one_line_naming_it_and_exit_status_2(argv, named, capsys):
    assert main(argv) == 2
    assert named in _error_line(capsys)


def test_evaluate_changes_eval_keys_only(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path), "--set", "train.env_steps=1"]) == 2
    assert "train.env_steps" in _error_line(capsys)


def test_an_analysis_out_dir_must_be_new_or_empty(tmp_path, capsys):
    (tmp_path / "earlier.json").write_text("{}")
    for analysis in ("collisions", "robustness"):
        assert main(["analyse", analysis, str(tmp_path / "run"), "--out", str(tmp_path)]) == 2
        assert "--out" in _error_line(capsys)


def test_a_usage_error_is_one_line_too(capsys):
    with pytest.raises(SystemExit) as done:
        main(["analyse", "caution", "run", "--margins", "0,a"])
    assert done.value.code == 2
    assert "--margins" in _error_line(capsys)
    with pytest.raises(SystemExit):
        main(["train", "--seeds", "two"])
    assert "--seeds" in _error_line(capsys)


def test_version_names_the_package_version(capsys):
    import jaxlc

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out == f"jaxlc {jaxlc.__version__}\n"
