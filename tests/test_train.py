"""The main job end to end on the smoke config: train, checkpoint, resume, evaluate, report."""

import csv
import dataclasses
import json
import os
import shutil
from pathlib import Path

import chex
import jax
import numpy as np
import pytest
from conftest import ego_start_lateral, messages, prefer_lane_right
from PIL import Image

from jaxlc.cli import main as jaxlc
from jaxlc.cli.common import fresh_run_dir
from jaxlc.config import load_config
from jaxlc.errors import RunError
from jaxlc.harness import learning_log
from jaxlc.harness.checkpoint import Checkpoints
from jaxlc.harness.experiment import run_experiment
from jaxlc.harness.metrics import COLUMNS, read_csv
from jaxlc.harness.sweep import build_sweep

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """One uninterrupted smoke run through the command line."""
    run_dir = str(tmp_path_factory.mktemp("runs") / "smoke")
    assert jaxlc(["train", "--config", SMOKE, "--out", run_dir]) == 0
    return run_dir


def final_state(run_dir):
    cfg = load_config(os.path.join(run_dir, "config.toml"))
    from jaxlc.demos import format as demo_format

    demos = demo_format.load(os.path.join(run_dir, "demos.npz"))
    sweep = build_sweep(cfg, demos)
    ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"))
    step, state, meta = ckpts.restore_latest(sweep.init())
    ckpts.close()
    return cfg, sweep, step, state, meta


def test_outputs_are_present_and_well_formed(smoke_run):
    cfg = load_config(os.path.join(smoke_run, "config.toml"))
    assert cfg == load_config(SMOKE)  # the resolved config is saved as it ran
    from jaxlc.cli.train import DESCRIPTION

    for name in os.listdir(smoke_run):  # jaxlc train --help names every file a run writes
        assert (name + "/" if os.path.isdir(os.path.join(smoke_run, name)) else name) in DESCRIPTION, name
    with open(os.path.join(smoke_run, "train_metrics.csv")) as f:
        header = next(csv.reader(f))
    assert tuple(header) == COLUMNS
    rows = read_csv(os.path.join(smoke_run, "train_metrics.csv"))
    assert {(r["method"], r["seed"]) for r in rows} <= {(m, s) for m in ("d3qn_demo", "d3qn") for s in (0, 1)}
    for r in rows:
        assert r["collision"] in (0, 1) and r["success"] in (0, 1) and not (r["collision"] and r["success"])
        assert 1 <= r["length"] <= 120 and 0 < r["env_steps"] <= cfg.train.env_steps
    for member in {(r["method"], r["seed"]) for r in rows}:  # episodes numbered 1.. in order
        eps = [r["episode"] for r in rows if (r["method"], r["seed"]) == member]
        assert eps == list(range(1, len(eps) + 1))

    evaluation = json.loads(Path(smoke_run, "eval.json").read_text())
    assert set(evaluation["methods"]) == {"d3qn_demo", "d3qn", "bc"}
    for name, r in {**evaluation["methods"], **evaluation["baselines"]}.items():
        assert r["episodes"] == cfg.eval_episodes_per_seed * cfg.run.seeds >= cfg.eval.episodes, name
        assert r["seeds"] == [0, 1]
        for key in ("collision_rate", "success_rate"):
            lo, hi = r[key.replace("rate", "ci95")]
            assert 0 <= lo <= r[key] <= hi <= 1
        assert r["traffic_speed_mean"] > 0 and r["traffic_speed_std"] >= 0
        for key in ("collision", "success"):  # the seed bootstrap's interval spans the seeds' spread
            lo, hi = r[f"{key}_ci_seeds"]
            spread = r[f"{key}_rate_seed_range"]
            assert 0 <= lo <= spread[0] <= spread[1] <= hi <= 1, name
            assert spread == [
                min(v[f"{key}_rate"] for v in r["per_seed"].values()),
                max(v[f"{key}_rate"] for v in r["per_seed"].values()),
            ]
        assert 0 < r["ego_speed_p5"] and 0 < r["ego_speed_mean"] < 20 and 0 <= r["ego_slow_share"] <= 1
        assert r["decisions_per_episode"] == r["length_mean"] >= 1
    assert evaluation["baselines"]["maintain"]["success_rate"] == 0.0  # never changes lane
    assert evaluation["split"] == "test" and evaluation["eval_seed"] == 10_000_000
    assert evaluation["ci_seeds"].startswith("stratified bootstrap over seeds")
    # Each Q-network method's two seed networks deciding together, by each rule of eval.ensembles.
    assert {m: list(e) for m, e in evaluation["ensembles"].items()} == {
        m: ["unanimous", "mean"] for m in ("d3qn_demo", "d3qn")
    }
    for rules in evaluation["ensembles"].values():
        for r in rules.values():
            assert r["episodes"] == cfg.eval_episodes_per_seed * 2 and r["seeds"] == [0, 1]
            assert "success_ci_seeds" not in r and 0 <= r["success_ci95"][0] <= r["success_rate"]

    report = Path(smoke_run, "report.md").read_text()
    assert "| policy | collision %" in report and "curves.png" in report
    assert "| seed CI |" in report and "| d3qn_demo, 2 seeds together (unanimous) |" in report
    assert "| method | success % per seed |" in report and "ego speed m/s, mean" in report
    # Only what is true of this run: its methods and reference policies, and why its episode was shown.
    assert "d3qn_dagger" not in report and "`random`" not in report and "`maintain` never changes lane" in report
    assert "earlier sessions" not in report and "best method" not in report
    best = max(evaluation["methods"].values(), key=lambda r: r["success_rate"])["success_rate"]
    assert ("highest held-out success rate" in report) == (best > 0), best
    for name in ("curves.png", "trace.png"):
        with Image.open(os.path.join(smoke_run, name)) as im:
            assert im.format == "PNG" and im.size[0] > 300
    with Image.open(os.path.join(smoke_run, "episode.gif")) as im:
        assert im.format == "GIF" and im.n_frames >= 2


def test_seeds_differ_and_methods_share_a_start(smoke_run):
    cfg, sweep, step, state, meta = final_state(smoke_run)
    assert step == cfg.num_chunks
    assert meta["env_steps"] == (cfg.vector_steps + cfg.warmup_steps) * cfg.train.num_envs
    init = sweep.init()
    leaves = jax.tree.leaves(init.agent.params)
    i0, i1 = sweep.members.index(("d3qn_demo", 0)), sweep.members.index(("d3qn_demo", 1))
    j0 = sweep.members.index(("d3qn", 0))
    assert not all(np.array_equal(x[i0], x[i1]) for x in leaves)  # seed 0 != seed 1 (no PRNGKey(0) trap)
    assert all(np.array_equal(x[i0], x[j0]) for x in leaves)  # paired start: same seed, same weights
    trained = jax.tree.leaves(state.agent.params)
    assert not all(np.array_equal(x[i0], y[i0]) for x, y in zip(leaves, trained))  # training changed them
    assert not np.array_equal(np.asarray(state.obs[i0]), np.asarray(state.obs[i1]))  # different scenarios


def test_run_directory_is_never_overwritten_or_mixed(smoke_run, capsys):
    assert jaxlc(["train", "--config", SMOKE, "--out", smoke_run]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert jaxlc(["train", "--resume", smoke_run, "--config", SMOKE]) == 2
    assert "continues the run with its own config" in capsys.readouterr().err
    before = Path(smoke_run, "config.toml").read_text()
    assert jaxlc(["train", "--resume", smoke_run, "--set", "train.batch_size=8"]) == 2  # on the run's config
    assert "train.batch_size would change what it trains" in capsys.readouterr().err
    assert Path(smoke_run, "config.toml").read_text() == before
    with pytest.raises(RunError, match="not a jaxlc run directory"):
        run_experiment(None, os.path.dirname(smoke_run), resume=True)


@pytest.mark.slow
def test_evaluate_cli_reevaluates_a_saved_run(smoke_run):
    assert jaxlc(["evaluate", smoke_run, "--episodes", "3"]) == 0
    evaluation = json.loads(Path(smoke_run, "eval.json").read_text())
    assert evaluation["episodes_per_seed"] == 2  # 3 per method over 2 seeds, rounded up
    assert all(r["episodes"] == 4 for r in evaluation["methods"].values())
    assert jaxlc(["evaluate", os.path.dirname(smoke_run)]) == 2


def test_evaluate_out_leaves_the_run_directory_untouched(smoke_run, tmp_path, capsys):
    before = {f: Path(smoke_run, f).read_bytes() for f in ("eval.json", "report.md")}
    out = tmp_path / "validation"
    # The shapes and policies of the random-roads test's one-road evaluation: one program for both.
    argv = ["evaluate", smoke_run, "--episodes", "3", "--eval-seed", "123"]
    argv += ["--set", "eval.baselines=[]", "--set", "eval.ensembles=[]"]
    assert jaxlc([*argv, "--out", str(out)]) == 0
    assert {f: Path(smoke_run, f).read_bytes() for f in before} == before
    evaluation = json.loads((out / "eval.json").read_text())
    assert evaluation["eval_seed"] == 123 and evaluation["split"] == "custom" and evaluation["episodes_per_seed"] == 2
    assert evaluation["baselines"] == {} and "ensembles" not in evaluation  # --set, over the run's maintain and rules
    assert evaluation["evaluated_run"] == os.path.abspath(smoke_run)
    assert (out / "report.md").exists()
    capsys.readouterr()
    assert jaxlc(["evaluate", smoke_run, "--out", str(out)]) == 2  # never overwrites an earlier result
    assert "--out" in capsys.readouterr().err
    assert jaxlc(["evaluate", smoke_run, "--split", "validation", "--eval-seed", "5", "--out", str(out)]) == 2
    assert "name one" in capsys.readouterr().err
    assert json.loads((out / "eval.json").read_text()) == evaluation


def test_a_run_trained_on_random_roads_plays_them_or_with_fixed_road_the_one_road(smoke_run, tmp_path, capsys):
    """The smoke run's networks, its config given a lane-width range: a re-evaluation draws
    the lanes (eval.json's "roads"), and --fixed-road plays exactly the one-road run's
    scenarios, with the same outcomes."""
    run_dir = tmp_path / "random-roads"
    shutil.copytree(smoke_run, run_dir)
    config = run_dir / "config.toml"
    config.write_text(config.read_text() + "\n[scenario.randomize]\nlane_width = [3.0, 3.75]\n")
    from jaxlc.demos import format as demo_format  # the demos say which roads they were recorded on

    cfg, demos = load_config(str(config)), demo_format.load(run_dir / "demos.npz")
    meta = demo_format.make_metadata(cfg.make_env().config, cfg.env_params(), demos.metadata["source"])
    demo_format.save(dataclasses.replace(demos, metadata=meta), run_dir / "demos.npz")
    argv = ["--episodes", "3", "--set", "eval.baselines=[]", "--set", "eval.ensembles=[]"]
    for name, extra in [("one-road", []), ("drawn", []), ("fixed", ["--fixed-road"])]:
        source = smoke_run if name == "one-road" else str(run_dir)
        assert jaxlc(["evaluate", source, *argv, *extra, "--out", str(tmp_path / name)]) == 0
    read = lambda name: json.loads((tmp_path / name / "eval.json").read_text())
    one_road, drawn, fixed = read("one-road"), read("drawn"), read("fixed")
    assert (one_road["roads"], drawn["roads"], fixed["roads"]) == ("fixed", "randomized", "fixed")
    assert fixed["randomize_left_out"] == ["lane_width"] and "randomize_left_out" not in drawn
    for method, result in one_road["methods"].items():
        for key in ("success_rate", "collision_rate", "return_mean", "length_mean"):
            assert fixed["methods"][method][key] == pytest.approx(result[key], abs=1e-6), (method, key)
    assert "`lane_width`" in (tmp_path / "drawn" / "report.md").read_text()
    assert "--fixed-road" in (tmp_path / "fixed" / "report.md").read_text()
    capsys.readouterr()
    path = os.path.join(smoke_run, "policies", "d3qn_demo_seed1.msgpack")
    assert jaxlc(["evaluate", "--policy", path, "--fixed-road"]) == 2
    assert "--fixed-road" in capsys.readouterr().err


@pytest.mark.slow
def test_collision_diagnosis_replays_the_evaluation(smoke_run, tmp_path):
    run_dir = str(tmp_path / "copy")  # a copy: the 2-process test compares the smoke run's file list
    shutil.copytree(smoke_run, run_dir)
    assert jaxlc(["analyse", "collisions", run_dir]) == 0
    evaluation = json.loads(Path(run_dir, "eval.json").read_text())
    result = json.loads(Path(run_dir, "collisions.json").read_text())
    assert set(result["policies"]) == set(evaluation["methods"]) | {"expert"}
    for name, r in evaluation["methods"].items():
        assert result["policies"][name]["episodes"] == r["episodes"]
        assert result["policies"][name]["collisions"] == round(r["collision_rate"] * r["episodes"])
    # The reference expert's own changes all pass its gap check (it began some).
    expert = result["policies"]["expert"]
    assert expert["changes_the_expert_would_refuse"]["changes"] == 0
    assert expert["changes_the_expert_would_begin"]["changes"] > 0
    assert "| expert |" in Path(run_dir, "collisions.md").read_text()
    assert jaxlc(["analyse", "collisions", run_dir, "--episodes", "0"]) == 2


@pytest.mark.slow
def test_a_change_margin_is_recorded_and_leaves_bc_alone(smoke_run, tmp_path):
    run_dir = str(tmp_path / "copy")
    shutil.copytree(smoke_run, run_dir)
    from jaxlc.analysis.collisions import diagnose_collisions
    from jaxlc.harness.results import evaluate_run, reevaluate
    from jaxlc.harness.trained import load_trained

    plain = reevaluate(run_dir, episodes=3, out_dir=str(tmp_path / "plain"))  # the shapes of the tests above
    plain_bc = diagnose_collisions(run_dir, episodes=3)["policies"]["bc"]
    cautious = reevaluate(run_dir, episodes=3, change_margin=1e6)  # in place: eval.json records the margin
    assert plain["change_margin"] == 0.0 and cautious["change_margin"] == 1e6
    assert plain["methods"]["bc"]["episodes"] == 4
    assert cautious["methods"]["bc"] == plain["methods"]["bc"]  # BC keeps its argmax
    # ... also where its argmax is a lane change (these smoke networks never leave lane 0).
    run = load_trained(run_dir)
    cfg = dataclasses.replace(run.cfg, eval=dataclasses.replace(run.cfg.eval, change_margin=1e6))
    leaning = evaluate_run(cfg, None, prefer_lane_right(run.bc_params, 5.0), 2, [])["methods"]["bc"]
    assert leaning["lateral_mean"] != pytest.approx(ego_start_lateral(run_dir), abs=1e-3)
    result = diagnose_collisions(run_dir, episodes=3)  # replays eval.json's margin (its effect: test_ablation)
    assert result["change_margin"] == 1e6 and result["policies"]["bc"] == plain_bc
    assert "lane by 1e+06 (`eval.change_margin`" in Path(run_dir, "collisions.md").read_text()


def test_bad_command_line_values_are_reported(tmp_path, capsys):
    assert jaxlc(["train", "--config", SMOKE, "--methods", "d3qn,ppo", "--out", str(tmp_path / "x")]) == 2
    assert "run.methods" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x")
    assert jaxlc(["train", "--config", SMOKE, "--coordinator", "localhost:1", "--out", str(tmp_path / "x")]) == 2
    assert "need all of --coordinator, --num-processes and --process-id" in capsys.readouterr().err
    multi = ["--coordinator", "localhost:1", "--num-processes", "2", "--process-id"]
    assert jaxlc(["train", "--config", SMOKE, *multi, "0"]) == 2
    assert "need --out" in capsys.readouterr().err
    assert jaxlc(["train", "--config", SMOKE, *multi, "2", "--out", str(tmp_path / "x")]) == 2
    assert "--process-id must be in [0, 2)" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x")


def test_chunks_compile_once_and_vanilla_takes_no_demos(smoke_run):
    from jaxlc.harness.sweep import run_members

    cfg, sweep, _, state, _ = final_state(smoke_run)
    shares = np.asarray(sweep.hyper.demo_share)
    for (method, _), share in zip(sweep.members, shares):
        assert share == (cfg.replay.demo_share if method == "d3qn_demo" else 0.0)
    state, _ = sweep.chunk(state)  # compiled by the run already (same Program, same shapes)
    size = run_members._cache_size()
    state, logs = sweep.chunk(state)
    state, logs = sweep.chunk(state)
    assert run_members._cache_size() == size  # no retracing from chunk to chunk
    assert np.isfinite(np.asarray(logs.loss)).all()


@pytest.mark.slow
def test_make_train_in_one_call_trains_as_the_chunked_run(smoke_run):
    """The core's whole training as one jitted function (``Sweep.make_train``, the notebook's
    first cell) reaches the run's final state: every env step, episode and network weight of
    the harness's chunk-by-chunk loop (float sums compiled in one program differ in rounding)."""
    cfg, sweep, _, state, _ = final_state(smoke_run)
    trained, logs = jax.jit(sweep.make_train())(*sweep.inputs())
    chex.assert_shape(logs.done, (cfg.num_chunks, sweep.size, cfg.train.chunk_steps, cfg.train.num_envs))
    np.testing.assert_array_equal(trained.env_steps, state.env_steps)
    rows = read_csv(os.path.join(smoke_run, "train_metrics.csv"))
    done = np.asarray(logs.done)
    warmup = [r for r in rows if r["env_steps"] <= cfg.warmup_steps * cfg.train.num_envs]
    assert done.sum() == len(rows) - len(warmup) and done.sum() > 0
    assert np.asarray(logs.success)[done].sum() == sum(r["success"] for r in rows if r not in warmup)
    chex.assert_trees_all_close(trained.agent.params, state.agent.params, atol=1e-4, rtol=1e-4)


def test_a_sweep_that_cannot_fit_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "huge"
    assert jaxlc(["train", "--config", SMOKE, "--set", "replay.capacity=100000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "replay.capacity" in err and "GiB" in err and "lower" in err
    assert not out.exists()  # refused before the run directory was made


def test_no_room_for_the_first_checkpoint_is_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("jaxlc.harness.memory.free_bytes", lambda path: 1000)
    out = tmp_path / "small-disk"
    assert jaxlc(["train", "--config", SMOKE, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "free on its disk" in err and "first checkpoint" in err
    assert not out.exists()


def test_a_full_disk_stops_the_run_with_its_last_checkpoint_and_resume_finishes_it(
    smoke_run, tmp_path, capsys, monkeypatch
):
    """The newest checkpoint's save fails as orbax fails on a full disk: one line with the
    --resume command, the older checkpoint intact. That command then resumes in this process
    from the older checkpoint (the newest one and the outputs gone, as after a crash between
    them) and ends like the uninterrupted run: the same metrics, networks and evaluation.
    The real kill -9 of a subprocess is in the slow tier."""
    run_dir = str(tmp_path / "full")
    shutil.copytree(smoke_run, run_dir)
    ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"))
    older, newest = ckpts.steps()
    ckpts.close()
    shutil.rmtree(os.path.join(run_dir, "checkpoints", str(newest)))
    for name in ("eval.json", "report.md"):  # the CSV holds rows past the older checkpoint: resume drops them
        os.remove(os.path.join(run_dir, name))
    import orbax.checkpoint as ocp

    save = ocp.CheckpointManager.save

    def save_into_a_full_disk(self, step, *args, **kwargs):  # what orbax raises on a full disk
        if step == newest:
            try:
                raise OSError(28, "No space left on device")
            except OSError as err:
                raise ValueError("RESOURCE_EXHAUSTED: Error writing local file: No space left on device") from err
        return save(self, step, *args, **kwargs)

    monkeypatch.setattr(ocp.CheckpointManager, "save", save_into_a_full_disk)
    assert jaxlc(["train", "--resume", run_dir]) == 2
    out, err = capsys.readouterr()
    assert len(messages(err)) == 1 and "Traceback" not in err
    assert "chunk/s" in err and "chunk/s" not in out  # the progress bar on stderr: stdout keeps the stage lines
    assert f"checkpoint {newest}" in err and f"jaxlc train --resume {run_dir}" in err
    assert Checkpoints(os.path.join(run_dir, "checkpoints")).steps() == [older]
    assert not os.path.exists(os.path.join(run_dir, "eval.json"))
    monkeypatch.setattr(ocp.CheckpointManager, "save", save)
    assert jaxlc(["train", "--resume", run_dir]) == 0
    csv_name = "train_metrics.csv"
    assert read_csv(os.path.join(run_dir, csv_name)) == read_csv(os.path.join(smoke_run, csv_name))
    learned = [learning_log.read_csv(os.path.join(d, learning_log.FILE)) for d in (run_dir, smoke_run)]
    untimed = lambda rows: [{k: v for k, v in r.items() if k != "env_steps_per_s"} for r in rows]
    assert untimed(learned[0]) == untimed(learned[1]) and len(learned[0]) > 0  # every chunk's row, once
    for x, y in zip(jax.tree.leaves(final_state(run_dir)[3]), jax.tree.leaves(final_state(smoke_run)[3])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    ea, eb = (json.loads(Path(d, "eval.json").read_text()) for d in (run_dir, smoke_run))
    assert ea["methods"] == eb["methods"] and ea["baselines"] == eb["baselines"]
    assert Path(run_dir, "report.md").exists()


def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    run_dir = str(tmp_path / "nan")
    # Adam steps of size 1e30 overflow the network at once: the loss becomes inf / nan.
    args = ["--set", "hyper.learning_rate=1e30", "--set", "train.pretrain_updates=0"]  # pre-training: test_pretrain.py
    assert jaxlc(["train", "--config", SMOKE, *args, "--out", run_dir]) == 3
    err = capsys.readouterr().err
    assert "non-finite loss" in err and "seed" in err and "env step" in err
    assert Checkpoints(os.path.join(run_dir, "checkpoints")).steps() == [0]  # the warm-up checkpoint, intact
    assert not os.path.exists(os.path.join(run_dir, "eval.json"))


def test_default_run_directory_never_collides(tmp_path):
    base = tmp_path / "runs" / "smoke"
    assert fresh_run_dir(str(base)) == str(base)
    (base).mkdir(parents=True)
    assert fresh_run_dir(str(base)) == str(base)  # new or empty
    (base / "config.toml").write_text("")
    assert fresh_run_dir(str(base)) == str(base) + "-2"
    (tmp_path / "runs" / "smoke-2").mkdir()
    (tmp_path / "runs" / "smoke-2" / "notes.txt").write_text("mine")
    assert fresh_run_dir(str(base)) == str(base) + "-3"


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def test_out_on_foreign_files_or_a_file_is_refused_and_changes_nothing(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.md").write_text("my notes")
    (mine / "train_metrics.csv").write_text("a,b\n1,2\n")
    before = _tree(tmp_path)
    assert jaxlc(["train", "--config", SMOKE, "--out", str(mine)]) == 2
    err = capsys.readouterr().err
    assert "holds files but no jaxlc run" in err and "report.md" in err and len(err.strip().splitlines()) == 1
    for out in (mine / "report.md", mine / "report.md" / "run"):  # a file; a path under a file
        assert jaxlc(["train", "--config", SMOKE, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--out" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert _tree(tmp_path) == before


def test_a_bad_demo_file_is_refused_before_the_run_folder_exists(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    for demos, words in [(bad, "not a demo file"), (tmp_path / "missing.npz", "no such demo file")]:
        out = tmp_path / "run"
        assert jaxlc(["train", "--config", SMOKE, "--demos", str(demos), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert words in err and str(demos) in err and len(err.strip().splitlines()) == 1
        assert not out.exists()  # the same command, corrected, can run


# The interrupted runs' config: long enough to be signalled between checkpoints; its programs
# are the smoke run's (the same shapes and policies), so the uninterrupted run compiles none.
INTERRUPTED = ["--set", "train.env_steps=400", "--set", "train.checkpoint_every=1"]


@pytest.fixture(scope="module")
def uninterrupted(smoke_run, tmp_path_factory):
    """The interrupted runs' config run through once, in this process (its compiled programs
    shared with the smoke run): what both signals' resumed runs must end like."""
    whole = str(tmp_path_factory.mktemp("uninterrupted") / "whole")
    assert jaxlc(["train", "--config", SMOKE, *INTERRUPTED, "--out", whole]) == 0
    return whole


@pytest.mark.slow
@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGINT"])
def test_a_killed_or_interrupted_run_resumes_like_an_uninterrupted_one(uninterrupted, tmp_path, capsys, signal_name):
    """A real kill -9 (or Ctrl-C) of `python -m jaxlc train` after its first checkpoints, then --resume."""
    import signal
    import subprocess
    import sys
    import time

    killed = str(tmp_path / "killed")
    root = os.path.dirname(os.path.dirname(SMOKE))
    # The process inherits the session's persistent compilation cache (conftest.py): it loads
    # the programs compiled here for the uninterrupted run instead of compiling them again.
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "jaxlc", "train", "--config", SMOKE, *INTERRUPTED]
    # A child inherits an ignored SIGINT (pytest started as a background job) and Python then
    # leaves Ctrl-C ignored; a handler is not inherited, so the run starts with Ctrl-C working.
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    previous = signal.signal(signal.SIGINT, signal.default_int_handler) if ignored else None
    try:
        proc = subprocess.Popen(
            [*cmd, "--out", killed], cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
    finally:
        if ignored:
            signal.signal(signal.SIGINT, previous)
    ckpt_dir = os.path.join(killed, "checkpoints")
    t_start = time.time()
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        done = [d for d in os.listdir(ckpt_dir) if d.isdigit()] if os.path.isdir(ckpt_dir) else []
        if any(int(d) >= 2 for d in done):
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be killed"
    t_kill = time.time()
    os.kill(proc.pid, getattr(signal, signal_name))
    err = proc.communicate()[1]
    # What the run had done when the signal landed, for a failure's message.
    seen = (
        f"exit status {proc.returncode}, {time.time() - t_kill:.1f} s after the signal and {t_kill - t_start:.1f} s "
        f"after the start; the run directory held {sorted(os.listdir(killed))}, its checkpoints "
        f"{sorted(os.listdir(ckpt_dir))}; stderr ends {err[-2000:]!r}"
    )
    assert not os.path.exists(os.path.join(killed, "eval.json")), f"the run finished before the signal: {seen}"
    if signal_name == "SIGINT":  # one line saying how to continue, no traceback
        assert proc.returncode == 130 and "Traceback" not in err, seen
        assert f"continue from the last checkpoint with: jaxlc train --resume {killed}" in err
    # Resumed in this process: the signal's effect on the files is what a resume must survive,
    # and the programs compiled here for the uninterrupted run are reused.
    capsys.readouterr()
    assert jaxlc(["train", "--resume", killed]) == 0
    assert "resumed from checkpoint" in capsys.readouterr().out

    whole = uninterrupted
    assert read_csv(os.path.join(killed, "train_metrics.csv")) == read_csv(os.path.join(whole, "train_metrics.csv"))
    for x, y in zip(jax.tree.leaves(final_state(killed)[3]), jax.tree.leaves(final_state(whole)[3])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    ea, eb = (json.loads(Path(d, "eval.json").read_text()) for d in (killed, whole))
    assert ea["methods"] == eb["methods"]


def test_a_damaged_checkpoint_is_reported_and_skipped(smoke_run, tmp_path, capsys):
    import shutil

    run_dir = str(tmp_path / "copy")
    shutil.copytree(smoke_run, run_dir)
    cfg, sweep, newest, _, _ = final_state(run_dir)
    ckpts = Checkpoints(os.path.join(run_dir, "checkpoints"))
    steps = ckpts.steps()
    assert steps[-1] == newest and len(steps) == 2
    for folder, _, files in os.walk(os.path.join(ckpts.directory, str(newest))):
        for name in files:  # damage every array file of the newest checkpoint
            if "state" in folder:
                with open(os.path.join(folder, name), "r+b") as f:
                    f.truncate(max(os.path.getsize(os.path.join(folder, name)) // 3, 1))
    step, state, _ = ckpts.restore_latest(sweep.init())
    ckpts.close()
    assert step == steps[0] < newest  # the older, intact one
    assert "cannot be read" in capsys.readouterr().err
    assert int(np.asarray(state.env_steps)[0]) < cfg.train.env_steps
    # --resume continues from the older one, sets the damaged one aside, and ends like the
    # uninterrupted run (a second save of the damaged step used to fail: it already existed)
    os.remove(os.path.join(run_dir, "eval.json"))
    assert jaxlc(["train", "--resume", run_dir]) == 0
    assert os.path.isdir(os.path.join(ckpts.directory, f"{newest}.damaged"))
    assert Checkpoints(ckpts.directory).steps()[-1] == newest
    csv_of = lambda d: read_csv(os.path.join(d, "train_metrics.csv"))
    assert csv_of(run_dir) == csv_of(smoke_run)
    ea, eb = (json.loads(Path(d, "eval.json").read_text()) for d in (run_dir, smoke_run))
    assert ea["methods"] == eb["methods"]


@pytest.mark.parametrize(
    "edit",
    [(("hidden = [16]", "hidden = [32]"), "agent.hidden"), (("gamma = 0.9", "gamma = 0.5"), "hyper.gamma")],
)
def test_resume_refuses_a_changed_config_and_changes_nothing(smoke_run, tmp_path, capsys, edit):
    run_dir = tmp_path / "copy"
    shutil.copytree(smoke_run, run_dir)
    config = run_dir / "config.toml"
    assert edit[0][0] in config.read_text()
    config.write_text(config.read_text().replace(*edit[0], 1))
    before = _tree(run_dir)
    assert jaxlc(["train", "--resume", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert edit[1] in err and "Traceback" not in err, err
    assert _tree(run_dir) == before


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_like_one(smoke_run, tmp_path):
    """`python -m jaxlc train` as two jax.distributed processes (one CPU device each, the
    members split between them) ends like the same run in one process (the smoke run)."""
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(SMOKE))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""), JAX_PLATFORMS="cpu")
    multi, single = str(tmp_path / "multi"), smoke_run
    port = _free_port()
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaxlc",
                "train",
                "--config",
                SMOKE,
                "--out",
                multi,
                "--coordinator",
                f"localhost:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            cwd=root,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(o[-3000:] for o in outs)
    assert "process 1 of 2" in outs[1] and "process 0 evaluates" in outs[1]
    a, b = (read_csv(os.path.join(d, "train_metrics.csv")) for d in (multi, single))
    assert len(a) == len(b) > 0
    for ra, rb in zip(a, b):  # the same episodes; returns and positions equal up to float rounding
        floats = [k for k, v in ra.items() if isinstance(v, float)]
        assert {k: v for k, v in ra.items() if k not in floats} == {k: v for k, v in rb.items() if k not in floats}
        assert all(abs(ra[k] - rb[k]) < 1e-4 for k in floats), (ra, rb)
    ea, eb = (json.loads(Path(d, "eval.json").read_text()) for d in (multi, single))
    for m in ("d3qn_demo", "d3qn", "bc"):
        assert ea["methods"][m]["success_rate"] == eb["methods"][m]["success_rate"]
        assert ea["methods"][m]["collision_rate"] == eb["methods"][m]["collision_rate"]
    assert sorted(os.listdir(multi)) == sorted(os.listdir(single))


def test_learning_metrics_have_a_row_per_member_and_chunk(smoke_run):
    cfg, sweep, _, _, _ = final_state(smoke_run)
    with open(os.path.join(smoke_run, learning_log.FILE)) as f:
        assert tuple(next(csv.reader(f))) == learning_log.COLUMNS
    rows = learning_log.read_csv(os.path.join(smoke_run, learning_log.FILE))
    assert sorted((r["method"], r["seed"], r["chunk"]) for r in rows) == sorted(
        (m, s, c) for m, s in sweep.members for c in range(1, cfg.num_chunks + 1)
    )
    for r in rows:
        assert np.isfinite(r["loss"]) and r["loss"] >= 0 and r["td_error"] >= 0 and r["grad_norm"] > 0
        assert cfg.hyper.epsilon_end <= r["epsilon"] <= cfg.hyper.epsilon_start
        assert r["learning_rate"] == pytest.approx(cfg.hyper.learning_rate) and r["env_steps_per_s"] > 0
    steps = [r["env_steps"] for r in rows if (r["method"], r["seed"]) == sweep.members[0]]
    chunk = cfg.train.chunk_steps * cfg.train.num_envs
    assert steps == [(cfg.warmup_steps * cfg.train.num_envs) + chunk * c for c in range(1, cfg.num_chunks + 1)]
    epsilons = [r["epsilon"] for r in rows if (r["method"], r["seed"]) == sweep.members[0]]
    assert epsilons == sorted(epsilons, reverse=True) and epsilons[0] > epsilons[-1]  # it decays
    if learning_log.tensorboard_available():
        assert sorted(os.listdir(os.path.join(smoke_run, learning_log.TENSORBOARD_DIR))) == sorted(
            f"{m}_seed{s}" for m, s in sweep.members
        )


def _size(path) -> int:
    return (
        sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())
        if os.path.isdir(path)
        else os.path.getsize(path)
    )


def test_exported_policies_are_small_and_act_like_the_trained_networks(smoke_run):
    import jaxlc
    from jaxlc.agent import d3qn
    from jaxlc.demos import format as demo_format
    from jaxlc.harness.trained import load_trained

    cfg, sweep, newest, state, _ = final_state(smoke_run)
    run = load_trained(smoke_run)
    expected = {(m, s) for m in cfg.run.methods for s in cfg.seeds}
    files = sorted(os.listdir(os.path.join(smoke_run, "policies")))
    assert files == sorted(f"{m}_seed{s}.msgpack" for m, s in expected)
    checkpoint = _size(os.path.join(smoke_run, "checkpoints", str(newest)))
    obs = np.asarray(demo_format.load(os.path.join(smoke_run, "demos.npz")).observations()[:64])
    for method, seed in expected:
        path = os.path.join(smoke_run, "policies", f"{method}_seed{seed}.msgpack")
        assert os.path.getsize(path) < checkpoint / 10
        loaded = jaxlc.load_policy(path)
        assert (loaded.method, loaded.seed, loaded.cfg) == (method, seed, cfg)
        assert loaded.env.observation_shape == obs.shape[1:] and loaded.jaxlc_version == jaxlc.__version__
        if method == "bc":
            i, stacked, agent = cfg.seeds.index(seed), run.bc_params, loaded.agent
            assert not agent.twin
        else:
            i, stacked, agent = sweep.members.index((method, seed)), state.agent.params, cfg.agent_config()
            assert loaded.agent == agent
        net = jax.tree.map(lambda x, i=i: x[i], stacked)
        for a, b in zip(jax.tree.leaves(loaded.params), jax.tree.leaves(net), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(loaded.actions(obs)), np.asarray(d3qn.greedy(net, obs, agent)))


def test_evaluate_and_viz_play_an_exported_policy(smoke_run, tmp_path, capsys):
    evaluation = json.loads(Path(smoke_run, "eval.json").read_text())
    for method in ("d3qn_demo", "bc"):
        path = os.path.join(smoke_run, "policies", f"{method}_seed1.msgpack")
        assert jaxlc(["evaluate", "--policy", path, "--out", str(tmp_path)]) == 0
        assert "success" in capsys.readouterr().out
        result = json.loads((tmp_path / f"eval_{method}_seed1.json").read_text())
        # The run's own evaluation of that seed: the same scenarios, the same outcomes.
        ran = evaluation["methods"][method]["per_seed"]["1"]
        assert result["result"]["success_rate"] == ran["success_rate"]
        assert result["result"]["collision_rate"] == ran["collision_rate"]
        assert result["result"]["return_mean"] == pytest.approx(ran["return_mean"], abs=1e-5)
        assert result["episodes"] == 2 and result["seed"] == 1
    assert jaxlc(["evaluate", "--policy", path, "--out", str(tmp_path)]) == 2  # never overwrites a result
    assert "exists" in capsys.readouterr().err
    assert jaxlc(["evaluate", smoke_run, "--policy", path]) == 2
    capsys.readouterr()
    assert jaxlc(["viz", "--policy", path, "--scenario-seed", "2", "--out", str(tmp_path)]) == 0
    with Image.open(tmp_path / "episode_bc_seed1_2.gif") as im:
        assert im.format == "GIF" and im.n_frames >= 2
    assert jaxlc(["evaluate", "--policy", "maintain", "--change-margin", "0.1"]) == 2  # a name, as in viz
    assert "reference policy" in capsys.readouterr().err


@pytest.mark.slow
def test_a_reference_policy_alone_plays_seed_0s_episodes_of_the_run(smoke_run):
    """``jaxlc evaluate --policy NAME``'s evaluation: the run's scenarios of seed 0, the same outcomes."""
    from jaxlc.harness.results import evaluate_reference

    evaluation = json.loads(Path(smoke_run, "eval.json").read_text())
    cfg = load_config(os.path.join(smoke_run, "config.toml"))
    alone = evaluate_reference("maintain", cfg, evaluation["episodes_per_seed"], cfg.eval.scenario_seed)
    ran = evaluation["baselines"]["maintain"]["per_seed"]["0"]
    assert (alone["success_rate"], alone["collision_rate"]) == (ran["success_rate"], ran["collision_rate"])
    assert alone["return_mean"] == pytest.approx(ran["return_mean"], abs=1e-5)


def test_a_damaged_policy_file_is_one_line_naming_it(smoke_run, tmp_path, capsys):
    from flax import serialization

    from jaxlc.harness.policy_file import PolicyFileError, load_policy

    good = Path(smoke_run, "policies", "d3qn_seed0.msgpack").read_bytes()
    cases = {
        "truncated.msgpack": good[: len(good) // 2],
        "garbage.msgpack": b"not a policy at all",
        "other.msgpack": serialization.msgpack_serialize({"format": "something else"}),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    for name in [*cases, "missing.msgpack"]:
        path = str(tmp_path / name)
        with pytest.raises(PolicyFileError, match=name):
            load_policy(path)
        for argv in (["evaluate", "--policy", path], ["viz", "--policy", path, "--out", str(tmp_path)]):
            assert jaxlc(argv) == 2
            err = capsys.readouterr().err
            assert path in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert jaxlc(["viz", "--policy", "no-such-policy"]) == 2
    assert "expected one of" in capsys.readouterr().err


def test_the_progress_bar_shows_no_nan_before_a_methods_first_episode():
    from jaxlc.harness.sweep_loop import _recent_outcomes

    assert _recent_outcomes("d3qn_demo", []) == "d3qn_demo: no episode yet"
    rows = [{"return": 1.0, "success": 1, "collision": 0}, {"return": -2.0, "success": 0, "collision": 1}]
    assert _recent_outcomes("d3qn", rows) == "d3qn: R -0.50 succ 0.50 coll 0.50"
