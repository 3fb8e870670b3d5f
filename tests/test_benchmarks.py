import json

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
