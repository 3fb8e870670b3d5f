"""Ablation studies (one vmapped sweep of arms x seeds) and robustness evaluation."""

import json
import os
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ego_start_lateral, prefer_lane_right
from PIL import Image

from jaxlc.analysis.ablation import learning_summary, parse_arms, parse_values, study_arms, study_config
from jaxlc.analysis.caution import caution_curve
from jaxlc.analysis.robustness import ROAD_GRID, evaluate_robustness
from jaxlc.cli import main as jaxlc
from jaxlc.config import ConfigError, load_config
from jaxlc.demos import format as demo_format
from jaxlc.errors import RunError
from jaxlc.evaluation import heldout as ev
from jaxlc.evaluation.decisions import cautious_argmax, ensemble_argmax
from jaxlc.harness.metrics import read_csv
from jaxlc.harness.results import reevaluate
from jaxlc.harness.sweep import Variant, build_sweep
from jaxlc.harness.trained import load_trained

SMOKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "smoke.toml")


@pytest.fixture(scope="module")
def study_run(tmp_path_factory):
    """demo_episodes 1 vs 3 on the smoke config through the command line (2 arms x 2
    seeds: the smoke run's shapes, so its compiled programs are reused)."""
    run_dir = str(tmp_path_factory.mktemp("ablate") / "episodes")
    # Without the smoke config's pre-training: its few env steps then end an episode on every seed.
    argv = ["ablate", "demo_episodes", "--values", "1,3", "--config", SMOKE, "--set", "train.pretrain_updates=0"]
    argv += ["--out", run_dir]
    assert jaxlc(argv) == 0
    return run_dir


def test_study_values_are_checked():
    assert parse_values("demo_share", None) == (0.0, 0.1, 0.25, 0.5)
    assert parse_values("sampling", "ratio, uniform") == ("ratio", "uniform")
    expected = ((), ("hyper.gamma=0.95", "hyper.learning_rate=1e-3"))
    assert parse_arms([["config"], ["hyper.gamma = 0.95", "hyper.learning_rate=1e-3"]]) == expected
    assert [a.name for a in study_arms("hyper", expected)] == ["config", "hyper.gamma=0.95 hyper.learning_rate=1e-3"]
    for study, text, match in [
        ("nope", None, "unknown study 'nope'"),
        ("demo_share", "0.1,1.5", r"\[1.5\] not in \[0, 1\]"),
        ("demo_episodes", "0,5", r"\[0\] not >= 1"),
        ("demo_episodes", "a,b", "cannot read"),
        ("sampling", "ratio,greedy", "'greedy'.*one of uniform, ratio, prioritized"),
        ("demo_share", "0.1,0.1", "repeats"),
        ("hyper", None, "no default arms: give each with --arm"),
        ("hyper", "gamma=0.9", "--values is not for the hyper study"),
    ]:
        with pytest.raises(RunError, match=match):
            parse_values(study, text)
    for arms, match in [
        (None, "no default arms"),
        ([["hyper.gamma=0.9"], ["hyper.gamma=0.9"]], "repeats an arm"),
        ([["hyper.gamma=0.9", "hyper.gamma=0.95"]], "sets a key twice"),
        ([["config", "hyper.gamma=0.9"]], "'config' is an arm of its own"),
        ([["train.env_steps=100"]], r"--arm train.env_steps=100: only \[hyper\] and \[teacher\]"),
    ]:
        with pytest.raises(RunError, match=match):
            parse_arms(arms)
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_arms([["gamma=0.9"]])


def test_arms_change_only_their_field_and_share_their_start():
    cfg = study_config(load_config(SMOKE), "demo_episodes", (1, 3))
    from jaxlc.demos.generate import generate_demos

    env, params = cfg.make_env(), cfg.env_params()
    demos = generate_demos(env, params, jax.random.PRNGKey(cfg.demos.seed), 3)
    arms = study_arms("demo_episodes", (1, 3)) + [Variant("share 0", demo_share=0.0)]
    sweep = build_sweep(cfg, demos, arms)
    assert sweep.members == [(a.name, s) for a in arms for s in cfg.seeds]
    limits = np.asarray(sweep.hyper.demo_limit)
    np.testing.assert_array_equal(limits, np.repeat([demos.lengths[0], demos.lengths.sum(), demos.lengths.sum()], 2))
    np.testing.assert_allclose(np.asarray(sweep.hyper.demo_share), np.repeat([cfg.replay.demo_share] * 2 + [0.0], 2))
    state = jax.jit(sweep.init)()
    first = max(jax.tree.leaves(state.agent.params), key=lambda x: x.size)  # a kernel, not a zero bias
    np.testing.assert_array_equal(first[0], first[2])  # arm 1 and arm 2 of seed 0: the same weights
    assert not np.array_equal(first[0], first[1])  # seeds differ
    with pytest.raises(ValueError, match="asks for 9 demo episodes; the run has 3"):
        build_sweep(cfg, demos, study_arms("demo_episodes", (9,)))
    with pytest.raises(ValueError, match="distinct names"):
        build_sweep(cfg, demos, [Variant("a"), Variant("a")])
    sampling = study_config(load_config(SMOKE), "sampling", ("uniform", "ratio", "prioritized"))
    assert sampling.replay.mode == "prioritized" and sampling.run.methods == ("d3qn_demo",)
    hyper = build_sweep(sampling, demos, study_arms("sampling", ("uniform", "ratio", "prioritized"))).hyper
    np.testing.assert_array_equal(np.asarray(hyper.pool_share), np.repeat([True, False, False], 2))
    np.testing.assert_allclose(np.asarray(hyper.alpha), np.repeat([0.0, 0.0, sampling.replay.alpha], 2))
    tuning_arms = [["config"], ["hyper.gamma=0.95", "hyper.learning_rate=1e-3", "hyper.lr_decay_fraction=0.5"]]
    tuning = build_sweep(cfg, demos, study_arms("hyper", parse_arms(tuning_arms)))
    np.testing.assert_allclose(np.asarray(tuning.hyper.d3qn.gamma), np.repeat([cfg.hyper.gamma, 0.95], 2), rtol=1e-6)
    lr = np.repeat([cfg.hyper.learning_rate, 1e-3], 2)
    np.testing.assert_allclose(np.asarray(tuning.hyper.d3qn.learning_rate), lr, rtol=1e-6)
    # A schedule's fraction becomes the arm's count of this run (Config.hyper_params; the
    # arms sample demos, so their step-size decay counts the pre-training updates too).
    updates = cfg.num_updates + cfg.train.pretrain_updates
    decay = np.repeat([cfg.hyper.lr_decay_fraction * updates, 0.5 * updates], 2)
    np.testing.assert_allclose(np.asarray(tuning.hyper.d3qn.lr_decay_steps), decay, rtol=1e-6)
    # [teacher] keys change the labelling expert; a teacher weight turns the labels on.
    spec = [["config"], ["hyper.teacher_margin_weight=2", "teacher.min_ttc=4"]]
    taught = build_sweep(cfg, demos, study_arms("hyper", parse_arms(spec)))
    assert taught.program.agent.teacher_margin and not tuning.program.agent.teacher_margin
    np.testing.assert_allclose(np.asarray(taught.hyper.d3qn.teacher_margin_weight), np.repeat([0.0, 2.0], 2))
    np.testing.assert_allclose(np.asarray(taught.hyper.teacher.min_ttc), np.repeat([3.0, 4.0], 2))
    with pytest.raises(RunError, match="needs replay.mode 'ratio' or 'uniform'"):
        study_config(sampling, "demo_episodes", (1,))


def test_the_learning_summary_leaves_out_a_seed_that_finished_no_training_episode():
    rows = [{"method": "a", "seed": 0, "success": s, "collision": 0.0} for s in (1.0, 0.0, 1.0, 1.0)]
    summary = learning_summary(rows, ["a", "b"], [0, 1])["a"]
    assert summary["success_all"] == {"mean": 0.75, "std": 0.0, "per_seed": [0.75]}  # seed 1: no episode
    assert summary["success_first_quarter"]["per_seed"] == [1.0]
    assert np.isnan(learning_summary(rows, ["b"], [0, 1])["b"]["collision_all"]["mean"])  # no seed at all


@pytest.mark.slow
def test_study_outputs(study_run):
    result = json.loads(Path(study_run, "ablation.json").read_text())
    assert result["study"] == "demo_episodes" and result["values"] == [1, 3]
    assert list(result["arms"]) == ["1 episodes", "3 episodes"]
    cfg = load_config(os.path.join(study_run, "config.toml"))
    assert cfg.run.methods == ("d3qn_demo",) and cfg.run.seeds == 2
    for r in result["arms"].values():
        assert r["episodes"] == cfg.eval.episodes and r["seeds"] == [0, 1]
        lo, hi = r["success_ci95"]
        assert 0 <= lo <= r["success_rate"] <= hi <= 1
    rates = [r["success_rate"] for r in result["arms"].values()]
    assert result["spread_success"] == pytest.approx(max(rates) - min(rates))
    assert demo_format.load(os.path.join(study_run, "demos.npz")).num_episodes == 3
    for name in ("ablation.png", "curves.png"):
        with Image.open(os.path.join(study_run, name)) as im:
            assert im.format == "PNG"
    assert "| 1 episodes |" in Path(study_run, "report.md").read_text()
    for arm, t in result["training"].items():  # training-episode rates, from the CSV
        rows = [r for r in read_csv(os.path.join(study_run, "train_metrics.csv")) if r["method"] == arm]
        seeds = sorted({r["seed"] for r in rows})  # a seed that finished no training episode is left out
        per_seed = [np.mean([r["success"] for r in rows if r["seed"] == s]) for s in seeds]
        assert t["success_all"]["mean"] == pytest.approx(np.mean(per_seed))
    os.remove(os.path.join(study_run, "report.md"))
    assert jaxlc(["ablate", "--report", study_run]) == 0  # rewritten from the saved results
    assert json.loads(Path(study_run, "ablation.json").read_text())["arms"] == result["arms"]
    assert os.path.exists(os.path.join(study_run, "report.md"))
    assert jaxlc(["ablate", "--resume", study_run, "--seeds", "2"]) == 2  # resume takes no other arguments
    assert jaxlc(["ablate", "demo_share", "--values", "2"]) == 2


@pytest.mark.slow
def test_a_hyper_study_records_its_arms(tmp_path, capsys):
    """The hyper study through the command line (the study fixture's shapes: 2 arms x 2
    seeds): arms named by their overrides, kept in study.json for --report and load_trained."""
    run_dir = str(tmp_path / "hyper")
    arms = ["--arm", "config", "--arm", "hyper.gamma=0.9", "hyper.lr_decay_fraction=0.5"]
    assert jaxlc(["ablate", "hyper", *arms, "--config", SMOKE, "--out", run_dir]) == 0
    labels = ["config", "hyper.gamma=0.9 hyper.lr_decay_fraction=0.5"]
    study = json.loads(Path(run_dir, "study.json").read_text())
    assert study["study"] == "hyper" and study["values"] == [[], ["hyper.gamma=0.9", "hyper.lr_decay_fraction=0.5"]]
    assert [a["name"] for a in study["arms"]] == labels and study["arms"][1]["overrides"] == study["values"][1]
    assert list(json.loads(Path(run_dir, "ablation.json").read_text())["arms"]) == labels
    os.remove(os.path.join(run_dir, "report.md"))
    assert jaxlc(["ablate", "--report", run_dir]) == 0
    assert f"# Ablation `hyper`: {', '.join(labels)}" in Path(run_dir, "report.md").read_text()
    run = load_trained(run_dir)
    assert [m for m, _ in run.members] == [labels[0]] * 2 + [labels[1]] * 2
    # A study.json of another format is refused in one line, naming the file, and left alone.
    Path(run_dir, "study.json").write_text(json.dumps({**study, "format": 0}))
    before = {p.name: p.read_bytes() for p in Path(run_dir).iterdir() if p.is_file()}
    capsys.readouterr()
    assert jaxlc(["ablate", "--report", run_dir]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "study.json: study file format 0" in err and "reads format 1" in err, err
    assert {p.name: p.read_bytes() for p in Path(run_dir).iterdir() if p.is_file()} == before


@pytest.mark.slow
def test_collision_diagnosis_of_a_study_replays_its_evaluation(study_run, tmp_path):
    """jaxlc analyse collisions on a study directory: one policy per arm, on the scenarios
    the study evaluated (so the same collision counts as its ablation.json); --out DIR
    gets the outputs and the study directory none."""
    from jaxlc.analysis.collisions import diagnose_collisions

    with open(os.path.join(study_run, "ablation.json")) as f:
        arms = json.load(f)["arms"]
    out = tmp_path / "collisions"
    result = diagnose_collisions(study_run, out_dir=str(out))
    assert sorted(os.listdir(out)) == ["collisions.json", "collisions.md"]
    assert not os.path.exists(os.path.join(study_run, "collisions.json"))
    assert list(result["policies"]) == [*arms, "expert"]
    for name, arm in arms.items():
        got = result["policies"][name]
        assert got["episodes"] == arm["episodes"]
        assert got["collisions"] == round(arm["collision_rate"] * arm["episodes"])


@pytest.mark.slow
def test_robustness_on_unseen_traffic(study_run, tmp_path, capsys):
    conditions = {"as trained": (), "dense (25 vehicles)": ("env.num_vehicles=25",)}
    conditions |= {name: ROAD_GRID[name] for name in ("lanes 3.0 m", "short headways (IDM T = 1 s)")}
    out = str(tmp_path / "robustness")
    # the study's eval size; each arm's 2 seeds deciding together by the mean rule too
    result = evaluate_robustness(study_run, episodes=4, conditions=conditions, out_dir=out, ensemble_rules=["mean"])
    assert list(result["conditions"]) == list(conditions)
    together = {f"{arm}, 2 seeds together (mean)": arm for arm in ("1 episodes", "3 episodes")}
    assert result["ensembles"] == together
    for cond in result["conditions"].values():
        assert list(cond) == [
            "overrides",
            "1 episodes",
            *list(together)[:1],
            "3 episodes",
            *list(together)[1:],
            "expert",
        ]
        for name in ("1 episodes", "3 episodes", "expert", *together):
            assert cond[name]["episodes"] == 4 and 0 <= cond[name]["collision_rate"] <= 1
    assert result["conditions"]["dense (25 vehicles)"]["overrides"] == ["env.num_vehicles=25"]
    assert os.path.exists(os.path.join(out, "robustness.png"))
    assert not os.path.exists(os.path.join(study_run, "robustness.png"))  # --out: the study directory keeps none
    assert "| dense (25 vehicles) |" in Path(out, "robustness.md").read_text()
    with pytest.raises(RunError, match="env.num_vehicles"):
        evaluate_robustness(study_run, 2, {"too dense": ("env.num_vehicles=500",)})
    assert jaxlc(["analyse", "robustness", study_run, "--episodes", "0"]) == 2
    assert jaxlc(["analyse", "robustness", study_run, "--ensemble", "median", "--out", str(tmp_path / "x")]) == 2
    assert jaxlc(["analyse", "robustness", study_run, "--out", out]) == 2  # never overwrites an earlier result


def test_cautious_argmax_is_the_argmax_at_margin_zero_and_never_changes_lane_at_a_huge_one():
    q = jax.random.normal(jax.random.PRNGKey(0), (256, 5))
    np.testing.assert_array_equal(cautious_argmax(q, 0.0), np.argmax(q, axis=-1))
    huge = np.asarray(cautious_argmax(q, 1e9))
    np.testing.assert_array_equal(huge, np.argmax(q[:, :3], axis=-1))  # the best decision in lane
    # maintain 0.1, accelerate 0.3; lane_right leads accelerate by 0.2: kept at 0.1, refused at 0.25
    row = jnp.array([0.1, 0.3, -1.0, -2.0, 0.5])
    assert int(cautious_argmax(row, 0.1)) == 4 and int(cautious_argmax(row, 0.25)) == 1
    assert jax.jit(cautious_argmax)(q, jnp.float32(0.0)).dtype == jnp.int32


@pytest.mark.slow
def test_caution_curve_replays_the_evaluation_at_margin_zero_and_compiles_once(study_run, tmp_path):
    with open(os.path.join(study_run, "ablation.json")) as f:
        saved = json.load(f)["arms"]
    out = str(tmp_path / "caution")
    result = caution_curve(study_run, (0.0, 1e6), out_dir=out)  # the study's eval seed and size
    assert result["margins"] == [0.0, 1e6] and list(result["methods"]) == list(saved)
    lane_0 = ego_start_lateral(study_run)
    for arm, (plain, never) in result["methods"].items():
        assert plain["episodes"] == saved[arm]["episodes"] == 4
        for key in ("success_rate", "collision_rate", "return_mean", "lateral_mean", "length_mean"):
            assert plain[key] == pytest.approx(saved[arm][key]), (arm, key)
        assert never["lateral_mean"] == pytest.approx(lane_0, abs=1e-3), arm  # no change ever begun
    # These untrained networks never leave lane 0, but one arm's lane actions there (which
    # only hold the speed) give way to its best decision in lane: the margin reaches the policy.
    moved = [
        (r[0]["return_mean"], r[0]["length_mean"]) != (r[1]["return_mean"], r[1]["length_mean"])
        for r in result["methods"].values()
    ]
    assert any(moved)
    compiled = ev.networks_program._cache_size()
    again = caution_curve(study_run, (0.05, 0.1), methods=["3 episodes"], out_dir=out)
    assert ev.networks_program._cache_size() <= compiled + 1  # a smaller member set; the margin is traced
    assert list(again["methods"]) == ["3 episodes"] and len(again["methods"]["3 episodes"]) == 2
    with open(os.path.join(out, "caution.md")) as f:
        assert "| 3 episodes | 0.1 |" in f.read()
    assert Image.open(os.path.join(out, "caution.png")).size[0] > 300
    for margins, methods, match in [
        ((), None, "at least one"),
        ((0.1, -1.0), None, r"\[-1.0\]"),
        ((0.1, 0.1), None, "repeats"),
        ((0.1,), ["bc"], r"\['bc'\].*Q-network methods"),
        ((0.1,), ["3 episodes"] * 2, "repeats a name"),
    ]:
        with pytest.raises(RunError, match=match):
            caution_curve(study_run, margins, methods=methods, out_dir=out)
    for seeds in ([], [5, 5]):  # --eval-seeds
        with pytest.raises(RunError, match="distinct scenario seeds"):
            caution_curve(study_run, (0.1,), eval_seeds=seeds, out_dir=out)
    assert jaxlc(["analyse", "caution", study_run, "--margins", "0,-2", "--eval-seeds", "1,2", "--out", out]) == 2


@pytest.mark.slow
def test_a_network_that_leads_with_a_change_keeps_to_its_lane_under_a_larger_margin(study_run):
    from jaxlc.analysis.collisions import trace_networks
    from jaxlc.demos.expert import ExpertParams

    run = load_trained(study_run)
    cfg = run.cfg
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    keys = jnp.stack([ev.eval_key(cfg.eval.scenario_seed, s) for _, s in run.members])
    nets = prefer_lane_right(run.rl_params, 5.0)
    lane_0 = ego_start_lateral(study_run)
    left_lane_0, alone = {}, {}
    for margin in (0.0, 4.0, 6.0):
        o = ev.evaluate_networks(env, params, agent, nets, keys, cfg.eval_episodes_per_seed, margin)
        alone[margin] = np.asarray(o.lateral_position[0])
        left_lane_0[margin] = bool(np.any(np.abs(np.asarray(o.lateral_position) - lane_0) > 1.0))
    assert left_lane_0 == {0.0: True, 4.0: True, 6.0: False}
    # One margin per network in one program (how BC's argmax joins the Q-networks'):
    # network 0 twice, each copy playing exactly as it does alone under its own margin.
    twice = jax.tree.map(lambda x: jnp.concatenate([x[:1], x[:1]]), nets)
    margins = jnp.array([0.0, 6.0])
    both = ev.evaluate_networks(env, params, agent, twice, keys[jnp.array([0, 0])], cfg.eval_episodes_per_seed, margins)
    np.testing.assert_allclose(np.asarray(both.lateral_position), np.stack([alone[0.0], alone[6.0]]), atol=1e-5)
    # The collision diagnosis traces the same policy: changes begun at 0, none at 6.
    per_seed, steps = cfg.eval_episodes_per_seed, int(params.max_steps)
    for margin, changes in ((0.0, True), (6.0, False)):
        t = trace_networks(env, params, agent, nets, keys, per_seed, steps, ExpertParams.default(), margin)
        assert bool(np.any(t.ego_changing)) == changes, margin


def test_an_ensemble_takes_the_mean_argmax_and_a_unanimous_one_lets_any_member_veto_a_change():
    q = jax.random.normal(jax.random.PRNGKey(1), (64, 5))
    for rule in ("mean", "unanimous"):  # one member, or identical ones: that network's cautious argmax
        for margin in (0.0, 0.3):
            expected = np.asarray(cautious_argmax(q, margin))
            for members in (1, 3):
                same = jnp.broadcast_to(q[:, None], (64, members, 5))
                got = jax.vmap(lambda x, rule=rule, margin=margin: ensemble_argmax(x, margin, rule))(same)
                np.testing.assert_array_equal(got, expected)
    # A leads with lane right by 0.6, B would rather accelerate: the mean (right 0.35 over
    # accelerate 0.3) changes lane, a unanimous ensemble keeps to the lane and accelerates.
    pair = jnp.array([[0.0, 0.1, -1.0, -2.0, 0.7], [0.0, 0.5, -1.0, -2.0, 0.0]])
    assert int(ensemble_argmax(pair, 0.0, "mean")) == 4 and int(ensemble_argmax(pair, 0.1, "mean")) == 1
    assert int(ensemble_argmax(pair, 0.0, "unanimous")) == 1
    assert int(ensemble_argmax(pair.at[1, 4].set(0.6), 0.0, "unanimous")) == 4  # B now leads with it too
    with pytest.raises(ValueError, match="ensemble rule 'vote'"):
        ensemble_argmax(pair, 0.0, "vote")


@pytest.mark.slow
def test_an_ensemble_plays_the_scenarios_of_its_members_and_a_veto_keeps_it_in_lane(study_run):
    run = load_trained(study_run)
    cfg = run.cfg
    env, params, agent = cfg.make_env(), cfg.env_params(), cfg.agent_config()
    one = jax.tree.map(lambda x: x[:1], run.rl_params)  # member 0
    key = jnp.stack([ev.eval_key(cfg.eval.scenario_seed, run.members[0][1])])
    per_seed = cfg.eval_episodes_per_seed
    # Lane right +30 and -20: the mean is the network with +5, which leaves lane 0 (previous test).
    pair = jax.tree.map(lambda *xs: jnp.concatenate(xs), prefer_lane_right(one, 30.0), prefer_lane_right(one, -20.0))
    pair = jax.tree.map(lambda x: x[None], pair)  # one ensemble of two networks
    rules = ("mean", "unanimous")
    plays = ev.evaluate_policies(env, params, key, per_seed, ensembles=pair, agent_config=agent, rules=rules)
    by_rule = ev.split_policies(jax.tree.map(np.asarray, plays), methods=("pair",), rules=rules)[1]["pair"]
    mean, vetoed = by_rule["mean"], by_rule["unanimous"]
    single = ev.evaluate_networks(env, params, agent, prefer_lane_right(one, 5.0), key, per_seed, 0.0)
    chex.assert_trees_all_close(jax.tree.map(np.asarray, mean), jax.tree.map(np.asarray, single), atol=1e-4)
    lane_0 = ego_start_lateral(study_run)
    assert np.any(np.abs(np.asarray(mean.lateral_position) - lane_0) > 1.0)
    np.testing.assert_allclose(np.asarray(vetoed.lateral_position), lane_0, atol=1e-3)


@pytest.mark.slow
def test_caution_adds_each_methods_seeds_deciding_together(study_run, tmp_path):
    out = str(tmp_path / "together")
    result = caution_curve(
        study_run, (0.0, 1e6), methods=["3 episodes"], out_dir=out, ensemble_rules=("mean", "unanimous")
    )
    rows = result["ensembles"]["3 episodes"]
    assert list(rows) == ["mean", "unanimous"]
    lane_0 = ego_start_lateral(study_run)
    for rule, (plain, never) in rows.items():
        assert plain["episodes"] == result["methods"]["3 episodes"][0]["episodes"] == 4, rule
        assert plain["seeds"] == result["methods"]["3 episodes"][0]["seeds"]
        assert never["lateral_mean"] == pytest.approx(lane_0, abs=1e-3), rule  # a sanity check: these never change
    # The rows are this arm's networks together on this arm's scenario sets (not another arm's).
    run = load_trained(study_run)
    cfg = run.cfg
    arm = np.array([i for i, (m, _) in enumerate(run.members) if m == "3 episodes"])
    keys = jnp.stack([ev.eval_key(cfg.eval.scenario_seed, run.members[i][1]) for i in arm])
    nets = jax.tree.map(lambda x: x[arm], run.rl_params)
    rules = ("mean", "unanimous")
    plays = ev.evaluate_policies(
        cfg.make_env(),
        cfg.env_params(),
        keys,
        cfg.eval_episodes_per_seed,
        ensembles=jax.tree.map(lambda x: x[None], nets),
        agent_config=cfg.agent_config(),
        rules=rules,
    )
    by_rule = ev.split_policies(jax.tree.map(np.asarray, plays), methods=("3 episodes",), rules=rules)[1]["3 episodes"]
    for rule, direct in by_rule.items():
        assert rows[rule][0]["return_mean"] == pytest.approx(float(np.mean(direct.episode_return)), abs=1e-5), rule
        assert rows[rule][0]["length_mean"] == pytest.approx(float(np.mean(direct.length)), abs=1e-5), rule
    with open(os.path.join(out, "caution.md")) as f:
        text = f.read()
    assert "| 3 episodes, 2 seeds together (unanimous) | 0 |" in text and "seeds together" in text
    with open(os.path.join(out, "caution.json")) as f:
        assert json.load(f)["ensembles"]["3 episodes"]["mean"][1]["change_margin"] == 1e6
    for rules, match in [(("vote",), r"\['vote'\].*mean"), (("mean", "mean"), "repeats a rule")]:
        with pytest.raises(RunError, match=match):
            caution_curve(study_run, (0.0,), out_dir=out, ensemble_rules=rules)
    assert jaxlc(["analyse", "caution", study_run, "--margins", "0", "--ensemble", "vote", "--out", out]) == 2


@pytest.mark.slow
def test_evaluate_with_a_change_margin_records_it(study_run, tmp_path):
    out = str(tmp_path / "cautious")
    evaluation = reevaluate(study_run, out_dir=out, change_margin=1e6)
    assert evaluation["change_margin"] == 1e6
    lane_0 = ego_start_lateral(study_run)
    assert all(r["lateral_mean"] == pytest.approx(lane_0, abs=1e-3) for r in evaluation["methods"].values())
    with open(os.path.join(out, "report.md")) as f:
        assert "Decision-time caution" in f.read()
    with pytest.raises(RunError, match="--change-margin"):
        reevaluate(study_run, out_dir=str(tmp_path / "bad"), change_margin=-1.0)
