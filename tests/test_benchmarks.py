import json

import pytest

from benchmarks import env_throughput


def test_env_throughput_quick_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert env_throughput.main(["--quick", "--no-peer", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["machine"]["backend"] in {"cpu", "gpu", "tpu", "cuda", "rocm"}
    assert [r["num_envs"] for r in data["env"]] == [1, 8]
    assert all(r["steps_per_s"]["median"] > 0 for r in data["env"])
    assert data["render"]["frames_per_s"]["median"] > 0
    assert "| jaxlc, 8 envs |" in capsys.readouterr().out


@pytest.mark.slow
def test_suite_quick_runs_every_section(tmp_path, capsys):
    from benchmarks import suite

    assert suite.main(["--quick", "--no-peer", "--out", str(tmp_path)]) == 0
    backend = json.loads((tmp_path / next(p.name for p in tmp_path.glob("suite_*.json"))).read_text())
    assert backend["machine"]["backend"] and backend["machine"]["cpu_count"] >= 1
    assert set(backend["sections"]) == set(suite.SECTIONS) - {"peer"}
    assert backend["train"]["runs"][0]["env_steps_per_s"]["median"] > 0
    assert [r["seeds"] for r in backend["scaling"]["runs"]] == [1, 2]
    assert backend["scaling"]["runs"][0]["cost_vs_1_seed"] == 1.0
    assert backend["ttr"]["history"], "time to result evaluated at least once"
    mem = backend["memory"]["runs"][0]
    assert mem["state_bytes"] > mem["replay_bytes"] > 0
    assert backend["replay"]["bytes_per_transition"][0]["bytes"] > 0
    out = capsys.readouterr().out
    assert "## Sweep scaling" in out and "## Training program memory" in out
    assert list(tmp_path.glob("sweep_scaling_*.png")) and list(tmp_path.glob("suite_*.md"))


def test_suite_rejects_unknown_sections():
    from benchmarks import suite

    with pytest.raises(SystemExit):
        suite.main(["--quick", "--only", "env,warp"])


def test_floor_counts_the_updates_flops_and_the_runs_stages(tmp_path):
    from benchmarks import floor
    from jaxlc.config import load_config

    cfg = load_config("smoke")
    r = floor.floor(cfg, repeats=1, matmul_n=64)
    assert r["flops_per_update"] > r["flops_per_act_step"] > 0
    assert r["member_updates"] == cfg.num_updates * len(cfg.rl_methods) * len(cfg.seeds)
    assert r["floor_s"] == r["member_updates"] * r["flops_per_update"] / r["matmul_flops_per_s"]
    (tmp_path / "eval.json").write_text(json.dumps({"timings_s": {"demonstrations": 1.0, "evaluation": 3.0}}))
    text = floor.markdown("smoke", r, floor.run_stages(str(tmp_path)))
    assert "| evaluation | 3.0 | 75 % |" in text and "floor:" in text
    rows = floor.cheaper(cfg, 0, [("the config's", ()), ("batch 2", ("train.batch_size=2",))])
    assert rows[1]["flops_per_update"] < rows[0]["flops_per_update"] == r["flops_per_update"]
    assert "| batch 2 |" in floor.cheaper_markdown(rows, r["members"], cfg.train.batch_size)


def test_floor_takes_the_update_apart_into_its_network_passes():
    from benchmarks import floor
    from jaxlc.config import load_config

    cfg = load_config("smoke")
    r = floor.update_parts(cfg, members=2, steps=3, repeats=1, matmul_n=64)
    update, forward_backward, forward = (p["flops"] for p in r["parts"])
    assert update == pytest.approx(floor.update_flops(cfg)["update"], rel=0.02)
    # the update is the online network's pass on s with its gradient and two passes on s' (the
    # parts' own parameter nudges and Adam's arithmetic are the difference)
    assert forward_backward + 2 * forward == pytest.approx(update, rel=0.15)
    assert forward_backward > forward > 0
    assert all(p["seconds"] > 0 and p["flops_per_s"] > 0 for p in r["parts"])
    assert "| forward (s') |" in floor.update_parts_markdown(r)


@pytest.mark.slow  # seven programs compiled: over two minutes on 2 CPU cores
def test_step_parts_take_the_training_step_apart(tmp_path, capsys):
    from benchmarks import step_parts

    assert step_parts.main(["--quick", "--out", str(tmp_path)]) == 0
    data = json.loads(next(tmp_path.glob("step_parts_*_quick.json")).read_text())
    ms, derived = data["ms_per_step"], data["derived_ms_per_step"]
    assert set(ms) == set(step_parts.MEASURED) and all(v > 0 for v in ms.values())
    assert data["members"] == 4 and data["config"] == "smoke"  # 2 methods x 2 seeds
    assert derived["store"] == pytest.approx(ms["collect"] - ms["act"] - ms["env"])
    assert derived["rest"] == pytest.approx(ms["step"] - ms["collect"] - ms["learn"])
    assert derived["new batches"] == pytest.approx(ms["sample+update"] - ms["sample"] - ms["update"])
    out = capsys.readouterr().out
    assert "| update: d3qn.update on one fixed batch |" in out and "| **the step (measured)** |" in out
    with pytest.raises(SystemExit):  # a usage error, before anything compiles
        step_parts.main(["--repeats", "0"])


@pytest.mark.slow  # two training programs compiled: over a minute on 2 CPU cores
def test_gpu_benchmark_quick_measures_every_section_and_skips_past_its_budget(tmp_path, capsys):
    from benchmarks import gpu

    assert gpu.main(["--quick", "--out", str(tmp_path), "--budget-s", "3600"]) == 0
    data = json.loads(next(tmp_path.glob("gpu_*_quick.json")).read_text())
    assert data["machine"]["device"] and data["quick"]
    assert [r["size"] for r in data["env"]] == [4] and [r["size"] for r in data["members"]] == [1, 2]
    for row in [*data["env"], *data["members"], data["paper"]]:
        assert row["status"] == "ok", row
        assert row["rate"]["min"] > 0 and row["compile_s"] > 0 and len(row["rate"]["samples"]) >= 3
    assert data["members"][0]["vs_1_member"] == 1.0
    paper = data["paper"]
    assert paper["run_member_updates"] == paper["run_members"] * paper["run_updates_per_member"] > 0
    assert paper["run_hours"]["min"] <= paper["run_hours"]["median"] <= paper["run_hours"]["max"]
    out = capsys.readouterr()
    assert "| paper protocol" in out.out and "would take" in out.out and "paper protocol:" in out.err

    # no time left: every size is recorded as skipped, nothing compiled
    assert gpu.main(["--quick", "--out", str(tmp_path), "--budget-s", "0"]) == 0
    data = json.loads(next(tmp_path.glob("gpu_*_quick.json")).read_text())
    assert {r["status"] for r in [*data["env"], *data["members"], data["paper"]]} == {"skipped"}
    assert "| skipped |" in capsys.readouterr().out


@pytest.mark.slow
def test_eval_rollout_quick_times_both_environment_counts(capsys):
    from benchmarks import eval_rollout

    assert eval_rollout.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "| greedy Q-network | 8 |" in out and "| maintain | 1 |" in out
    assert "the same for every environment count: yes" in out


@pytest.mark.slow  # the planner and the rule compiled in one episode program each
def test_demonstrator_benchmark_plays_both_demonstrators(capsys):
    from benchmarks import demonstrator

    assert demonstrator.main(["--split", "tuning", "--seeds", "1", "--episodes", "2", "--no-ceiling"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert [r.split(" | ")[0] for r in rows[2:]] == [
        "| planner (the demonstrator)",
        "| scripted rule (expert_far_lane)",
    ]
    assert all(r.count("[") == 2 for r in rows[2:])  # a collision and a success rate, each with its interval
