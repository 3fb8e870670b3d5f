import json

import pytest

from jaxlc.analysis.tradeoff import TradeoffError, read_setting
from jaxlc.cli import main as jaxlc


def _write(folder, name, field, entries):
    folder.mkdir()
    (folder / name).write_text(json.dumps({field: entries}))
    return str(folder)


def _rates(episodes, collisions, successes):
    return {"episodes": episodes, "collision_rate": collisions / episodes, "success_rate": successes / episodes}


@pytest.fixture
def runs(tmp_path):
    run = _write(
        tmp_path / "run", "eval.json", "methods", {"d3qn_demo": _rates(1002, 3, 953), "bc": _rates(1002, 1, 830)}
    )
    val = _write(tmp_path / "val", "eval.json", "methods", {"d3qn_demo": _rates(1002, 6, 947)})
    study = _write(
        tmp_path / "study", "ablation.json", "arms", {"config": _rates(1002, 2, 835), "m=3": _rates(1002, 1, 691)}
    )
    return run, val, study


def test_counts_are_pooled_over_the_evaluations(runs):
    run, val, study = runs
    s = read_setting("far lane", [run, val])
    assert (s.label, s.episodes, s.collisions, s.successes) == ("far lane", 2004, 9, 1900)
    assert s.sources == (f"{run}:d3qn_demo", f"{val}:d3qn_demo")
    bc = read_setting("bc", [f"{run}:bc"])
    assert (bc.collisions, bc.successes) == (1, 830)
    arm = read_setting("m3", [f"{study}:m=3"])
    assert (arm.episodes, arm.collisions) == (1002, 1)


def test_a_missing_policy_names_what_the_directory_has(runs):
    run, _, study = runs
    with pytest.raises(TradeoffError, match=r"no policy 'd3qn'.*\['bc', 'd3qn_demo'\]"):
        read_setting("x", [f"{run}:d3qn"])
    with pytest.raises(TradeoffError, match="name one as RUN_DIR:METHOD"):
        read_setting("x", [study])  # two arms, no d3qn_demo: no default
    with pytest.raises(TradeoffError, match="at least one RUN_DIR"):
        read_setting(run, [])


def test_cli_writes_the_table_and_figure(runs, tmp_path, capsys):
    run, val, study = runs
    out = tmp_path / "figures"
    argv = ["analyse", "tradeoff", "--setting", "demo", run, val, "--setting", "hl", f"{study}:config"]
    assert jaxlc([*argv, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| demo | 9 / 2004 |" in text and "| hl | 2 / 1002 |" in text
    assert (out / "tradeoff.png").stat().st_size > 10_000
    assert "| demo | 9 / 2004 |" in (out / "tradeoff.md").read_text()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "eval.json").write_text("{not json")
    assert jaxlc(["analyse", "tradeoff", "--setting", "x", str(broken), "--out", str(out)]) == 2
    assert "eval.json" in capsys.readouterr().err
    assert jaxlc(["analyse", "tradeoff", "--setting", "x", "--out", str(out)]) == 2  # a label and no run
    assert "--setting x" in capsys.readouterr().err
