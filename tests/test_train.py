"""The main job end to end on the smoke config: train, checkpoint, resume, evaluate, report."""

import csv
import json
import os

import jax
import numpy as np
import pytest
from PIL import Image

from jaxlc import evaluate as evaluate_cli
from jaxlc import train as train_cli
from jaxlc.config import load_config
from jaxlc.training.checkpoint import Checkpoints
from jaxlc.training.metrics import COLUMNS, read_csv
from jaxlc.training.run import RunError, run_experiment
from jaxlc.training.sweep import build_sweep

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """One uninterrupted smoke run through the command line."""
    run_dir = str(tmp_path_factory.mktemp("runs") / "smoke")
    assert train_cli.main(["--config", SMOKE, "--out", run_dir]) == 0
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

    evaluation = json.load(open(os.path.join(smoke_run, "eval.json")))
    assert set(evaluation["methods"]) == {"d3qn_demo", "d3qn", "bc"}
    for name, r in {**evaluation["methods"], **evaluation["baselines"]}.items():
        assert r["episodes"] == cfg.eval_episodes_per_seed * cfg.run.seeds >= cfg.eval.episodes, name
        assert r["seeds"] == [0, 1]
        for key in ("collision_rate", "success_rate"):
            lo, hi = r[key.replace("rate", "ci95")]
            assert 0 <= lo <= r[key] <= hi <= 1
        assert r["traffic_speed_mean"] > 0 and r["traffic_speed_std"] >= 0
    assert evaluation["baselines"]["maintain"]["success_rate"] == 0.0  # never changes lane

    report = open(os.path.join(smoke_run, "report.md")).read()
    assert "| policy | collision %" in report and "curves.png" in report
    for name in ("curves.png", "trace.png"):
        with Image.open(os.path.join(smoke_run, name)) as im:
            assert im.format == "PNG" and im.size[0] > 300
    with Image.open(os.path.join(smoke_run, "episode.gif")) as im:
        assert im.format == "GIF" and im.n_frames >= 2


def test_seeds_differ_and_methods_share_a_start(smoke_run):
    cfg, sweep, step, state, meta = final_state(smoke_run)
    assert step == cfg.num_chunks and meta["env_steps"] == cfg.vector_steps * cfg.train.num_envs + cfg.warmup_steps * cfg.train.num_envs
    init = sweep.init()
    leaves = jax.tree.leaves(init.agent.params)
    i0, i1 = sweep.members.index(("d3qn_demo", 0)), sweep.members.index(("d3qn_demo", 1))
    j0 = sweep.members.index(("d3qn", 0))
    assert not all(np.array_equal(x[i0], x[i1]) for x in leaves)  # seed 0 != seed 1 (no PRNGKey(0) trap)
    assert all(np.array_equal(x[i0], x[j0]) for x in leaves)  # paired start: same seed, same weights
    trained = jax.tree.leaves(state.agent.params)
    assert not all(np.array_equal(x[i0], y[i0]) for x, y in zip(leaves, trained))  # training changed them
    assert not np.array_equal(np.asarray(state.obs[i0]), np.asarray(state.obs[i1]))  # different scenarios


def test_resume_after_a_stop_gives_the_same_run(smoke_run, tmp_path):
    run_dir = str(tmp_path / "killed")
    cfg = load_config(SMOKE)
    # Stop after chunk 3; the newest checkpoint is chunk 2, so chunk 3 is recomputed on resume.
    assert run_experiment(cfg, run_dir, stop_after=3) == {"stopped_after_chunks": 3}
    assert not os.path.exists(os.path.join(run_dir, "eval.json"))
    assert train_cli.main(["--resume", run_dir]) == 0
    assert read_csv(os.path.join(run_dir, "train_metrics.csv")) == read_csv(os.path.join(smoke_run, "train_metrics.csv"))
    a, b = final_state(run_dir)[3], final_state(smoke_run)[3]
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    ea, eb = (json.load(open(os.path.join(d, "eval.json"))) for d in (run_dir, smoke_run))
    assert ea["methods"] == eb["methods"]


def test_run_directory_is_never_overwritten_or_mixed(smoke_run, capsys):
    assert train_cli.main(["--config", SMOKE, "--out", smoke_run]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert train_cli.main(["--resume", smoke_run, "--config", SMOKE, "--set", "train.batch_size=8"]) == 2
    assert "another config" in capsys.readouterr().err
    with pytest.raises(RunError, match="not a jaxlc run directory"):
        run_experiment(None, os.path.dirname(smoke_run), resume=True)


def test_evaluate_cli_reevaluates_a_saved_run(smoke_run):
    assert evaluate_cli.main([smoke_run, "--episodes", "3"]) == 0
    evaluation = json.load(open(os.path.join(smoke_run, "eval.json")))
    assert evaluation["episodes_per_seed"] == 2  # 3 per method over 2 seeds, rounded up
    assert all(r["episodes"] == 4 for r in evaluation["methods"].values())
    assert evaluate_cli.main([os.path.dirname(smoke_run)]) == 2


def test_bad_command_line_values_are_reported(tmp_path, capsys):
    assert train_cli.main(["--config", SMOKE, "--methods", "d3qn,ppo", "--out", str(tmp_path / "x")]) == 2
    assert "run.methods" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x")


def test_chunks_compile_once_and_vanilla_takes_no_demos(smoke_run):
    from jaxlc.training.sweep import run_members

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


def test_a_sweep_that_cannot_fit_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "huge"
    assert train_cli.main(["--config", SMOKE, "--set", "replay.capacity=100000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "replay.capacity" in err and "GiB" in err and "lower" in err
    assert not out.exists()  # refused before the run directory was made


def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    run_dir = str(tmp_path / "nan")
    # Adam steps of size 1e30 overflow the network at once: the loss becomes inf / nan.
    assert train_cli.main(["--config", SMOKE, "--set", "hyper.learning_rate=1e30", "--out", run_dir]) == 3
    err = capsys.readouterr().err
    assert "non-finite loss" in err and "seed" in err and "env step" in err
    assert Checkpoints(os.path.join(run_dir, "checkpoints")).steps() == [0]  # the warm-up checkpoint, intact
    assert not os.path.exists(os.path.join(run_dir, "eval.json"))
