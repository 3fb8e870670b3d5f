"""learning_metrics.csv rows and TensorBoard scalars from step logs (numpy only: nothing compiles)."""

import os
import struct
import types

import numpy as np
import pytest

from jaxlc.harness import learning_log as ll

MEMBERS = [("d3qn_demo", 0), ("d3qn", 0)]


def fake_logs(steps=4, envs=2, first_env_steps=0, no_updates=0):
    """A StepLog-like namespace: (members, steps, ...) arrays; the first ``no_updates`` steps without updates."""
    m = len(MEMBERS)
    grid = np.arange(m * steps, dtype=np.float32).reshape(m, steps)
    loss = grid.copy()
    loss[:, :no_updates] = np.nan
    nan_like = lambda x: np.where(np.isnan(loss), np.nan, x).astype(np.float32)
    return types.SimpleNamespace(
        done=np.zeros((m, steps, envs), bool),
        env_steps=np.broadcast_to(first_env_steps + envs * np.arange(1, steps + 1), (m, steps)).astype(np.int32),
        loss=loss,
        q_mean=nan_like(-grid),
        td_error=nan_like(grid / 2),
        learning_rate=nan_like(np.full_like(grid, 1e-3)),
        grad_norm=nan_like(grid + 1),
        epsilon=np.linspace(1.0, 0.5, m * steps, dtype=np.float32).reshape(m, steps),
    )


def test_chunk_rows_are_means_over_the_steps_with_updates():
    logs = fake_logs(no_updates=2)
    rows = ll.chunk_rows(logs, MEMBERS, chunk=3, seconds=2.0)
    assert [(r["method"], r["seed"], r["chunk"]) for r in rows] == [(m, s, 3) for m, s in MEMBERS]
    for m, row in enumerate(rows):
        assert row["env_steps"] == 8
        assert row["loss"] == pytest.approx(np.mean(logs.loss[m, 2:]))
        assert row["q_mean"] == pytest.approx(-row["loss"]) and row["td_error"] == pytest.approx(row["loss"] / 2)
        assert row["epsilon"] == pytest.approx(np.mean(logs.epsilon[m, 2:]))  # the steps with updates only
        assert row["learning_rate"] == pytest.approx(1e-3) and row["grad_norm"] == pytest.approx(row["loss"] + 1)
        assert row["env_steps_per_s"] == 4 * 2 / 2.0
    (none,) = ll.chunk_rows(fake_logs(no_updates=4), MEMBERS[:1], chunk=1, seconds=1.0)
    assert np.isnan(none["loss"]) and none["epsilon"] == pytest.approx(np.mean(fake_logs().epsilon[0]))


def test_csv_round_trips_and_resume_keeps_rows_up_to_the_checkpoint(tmp_path):
    log = ll.LearningLog(str(tmp_path), MEMBERS)
    for c in range(3):
        log.add(fake_logs(first_env_steps=8 * c), c + 1, 1.5)
    log.save()
    log.close()
    rows = ll.read_csv(tmp_path / ll.FILE)
    assert len(rows) == 3 * len(MEMBERS) and rows[0].keys() == set(ll.COLUMNS)
    assert [r["env_steps"] for r in rows[::2]] == [8, 16, 24]
    again = ll.LearningLog(str(tmp_path), MEMBERS)
    again.resume(16)
    assert again.rows == rows[:4]
    (tmp_path / "bad.csv").write_text("method,seed\nx,0\n")
    with pytest.raises(ValueError, match="bad.csv: missing columns"):
        ll.read_csv(tmp_path / "bad.csv")


def read_scalars(folder):
    """{tag: [(step, value), ...]} of every event file in ``folder`` (TFRecord framing, in file order)."""
    from tensorboardX.proto import event_pb2

    out = {}
    for name in sorted(os.listdir(folder)):
        data = open(os.path.join(folder, name), "rb").read()  # noqa: SIM115
        i = 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            for v in event.summary.value:
                out.setdefault(v.tag, []).append((event.step, v.simple_value))
    return out


def test_tensorboard_gets_the_same_scalars_per_member(tmp_path):
    pytest.importorskip("tensorboardX")
    log = ll.LearningLog(str(tmp_path), MEMBERS)
    rows = [r for c in range(2) for r in log.add(fake_logs(first_env_steps=8 * c), c + 1, 1.0)]
    log.save()
    log.close()
    assert sorted(os.listdir(tmp_path / ll.TENSORBOARD_DIR)) == sorted(f"{m}_seed{s}" for m, s in MEMBERS)
    scalars = read_scalars(tmp_path / ll.TENSORBOARD_DIR / "d3qn_seed0")
    assert set(scalars) == {f"learning/{name}" for name in ll.SCALARS}
    mine = [r for r in rows if r["method"] == "d3qn"]
    assert scalars["learning/loss"] == [(r["env_steps"], pytest.approx(r["loss"])) for r in mine]
    assert len(ll.LearningLog(str(tmp_path / "other"), MEMBERS, write=False).add(fake_logs(), 1, 1.0)) == 2
    assert not os.path.exists(tmp_path / "other")  # a process that does not write writes nothing
