import json

import pytest

from jaxlc.tradeoff import main as tradeoff_main
from jaxlc.training.tradeoff import TradeoffError, read_setting


def _write(folder, name, field, entries):
    folder.mkdir()
    (folder / name).write_text(json.dumps({field: entries}))
    return str(folder)


def _rates(episodes, collisions, successes):
    return {"episodes": episodes, "collision_rate": collisions / episodes, "success_rate": successes / episodes}


@pytest.fixture
def runs(tmp_path):
    run = _write(tmp_path / "run", "eval.json", "methods",
                 {"d3qn_demo": _rates(1002, 3, 953), "bc": _rates(1002, 1, 830)})  # fmt: skip
    val = _write(tmp_path / "val", "eval.json", "methods", {"d3qn_demo": _rates(1002, 6, 947)})
    study = _write(tmp_path / "study", "ablation.json", "arms",
                   {"config": _rates(1002, 2, 835), "m=3": _rates(1002, 1, 691)})  # fmt: skip
    return run, val, study


def test_counts_are_pooled_over_the_evaluations(runs):
    run, val, study = runs
    s = read_setting(f"far lane={run},{val}")
    assert (s.label, s.episodes, s.collisions, s.successes) == ("far lane", 2004, 9, 1900)
    assert s.sources == (f"{run}:d3qn_demo", f"{val}:d3qn_demo")
    bc = read_setting(f"bc={run}:bc")
    assert (bc.collisions, bc.successes) == (1, 830)
    arm = read_setting(f"m3={study}:m=3")
    assert (arm.episodes, arm.collisions) == (1002, 1)


def test_a_missing_policy_names_what_the_directory_has(runs):
    run, _, study = runs
    with pytest.raises(TradeoffError, match=r"no policy 'd3qn'.*\['bc', 'd3qn_demo'\]"):
        read_setting(f"x={run}:d3qn")
    with pytest.raises(TradeoffError, match="name one as DIR:KEY"):
        read_setting(f"x={study}")  # two arms, no d3qn_demo: no default
    with pytest.raises(TradeoffError, match="LABEL=DIR"):
        read_setting(run)


def test_cli_writes_the_table_and_figure(runs, tmp_path, capsys):
    run, val, study = runs
    out = tmp_path / "t.png"
    assert tradeoff_main([f"demo={run},{val}", f"hl={study}:config", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| demo | 9 / 2004 |" in text and "| hl | 2 / 1002 |" in text
    assert out.stat().st_size > 10_000
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "eval.json").write_text("{not json")
    assert tradeoff_main([f"x={broken}", "--out", str(out)]) == 2
    assert "eval.json" in capsys.readouterr().err
