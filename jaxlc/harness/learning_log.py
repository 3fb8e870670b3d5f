"""Learning metrics per chunk: ``learning_metrics.csv`` and, where tensorboardX is installed, TensorBoard.

One row per (member, chunk) of the D3QN sweep: the means over the chunk's steps with
updates of the compiled program's per-step logs (loss, |TD error|, Q, epsilon, step size,
gradient norm) and the member's throughput. The host loop keeps the rows like the episode
rows of ``train_metrics.csv``: the CSV is rewritten at every checkpoint, and a resumed run
keeps the rows up to its checkpoint's env steps (the rest are recomputed exactly, but
``env_steps_per_s``, a wall-clock figure).

TensorBoard: with ``pip install -e ".[tensorboard]"`` the same scalars go to
``<run>/tensorboard/<method>_seed<seed>/`` (one run per member, so TensorBoard overlays the
members), at the member's env steps; a resumed run purges what came after its checkpoint.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from jaxlc.harness.metrics import read_rows, write_rows

FILE = "learning_metrics.csv"
TENSORBOARD_DIR = "tensorboard"
# Means over a chunk's steps with updates; env_steps_per_s is the member's env steps over the chunk's wall time.
SCALARS = ("loss", "td_error", "q_mean", "epsilon", "learning_rate", "grad_norm", "env_steps_per_s")
TYPES = {"method": str, "seed": int, "chunk": int, "env_steps": int, **dict.fromkeys(SCALARS, float)}
COLUMNS = tuple(TYPES)


def chunk_rows(logs, members: list[tuple[str, int]], chunk: int, seconds: float) -> list[dict]:
    """One row per member of a chunk's StepLog (numpy arrays, (members, steps, ...)).
    Steps without updates (loss nan) are left out of the means; a chunk without any
    update gets nan, and its epsilon the mean over all its steps."""
    steps, envs = logs.done.shape[1:3]
    rows = []
    for m, (method, seed) in enumerate(members):
        updated = np.isfinite(logs.loss[m])
        pick = updated if updated.any() else np.ones_like(updated)
        row = {"method": method, "seed": seed, "chunk": chunk, "env_steps": int(logs.env_steps[m, -1])}
        for name in SCALARS[:-1]:
            values = np.asarray(getattr(logs, name)[m], np.float64)[pick]
            with warnings.catch_warnings():  # all nan: the chunk had no update
                warnings.simplefilter("ignore", RuntimeWarning)
                row[name] = float(np.nanmean(values))
        row["env_steps_per_s"] = steps * envs / seconds if seconds > 0 else float("nan")
        rows.append(row)
    return rows


def write_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    write_rows(path, rows, COLUMNS)


def read_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a learning_metrics.csv with their types."""
    return read_rows(path, TYPES)


def tensorboard_available() -> bool:
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        return False
    return True


class LearningLog:
    """The sweep's learning rows and their files (``write``: this process writes them;
    on several processes, process 0 only)."""

    def __init__(self, run_dir: str, members: list[tuple[str, int]], write: bool = True):
        self.path = os.path.join(run_dir, FILE)
        self.tensorboard_dir = os.path.join(run_dir, TENSORBOARD_DIR)
        self.members = list(members)
        self.write = write
        self.rows: list[dict] = []
        self._purge_step = 0  # TensorBoard drops the events from this step on that an earlier session wrote
        self._writers = None  # {member: SummaryWriter}, opened at the first chunk

    def resume(self, env_steps: int) -> None:
        """Keep the saved rows up to a checkpoint's env steps (per member)."""
        self.rows = [r for r in read_csv(self.path) if r["env_steps"] <= env_steps] if os.path.exists(self.path) else []
        self._purge_step = env_steps + 1

    def add(self, logs, chunk: int, seconds: float) -> list[dict]:
        """The rows of one chunk (``chunk`` counts from 1), added and sent to TensorBoard."""
        new = chunk_rows(logs, self.members, chunk, seconds)
        self.rows += new
        if self.write and self._tensorboard():
            for row in new:
                writer = self._writers[(row["method"], row["seed"])]
                for name in SCALARS:
                    writer.add_scalar(f"learning/{name}", row[name], global_step=row["env_steps"])
        return new

    def save(self) -> None:
        """Rewrite the CSV (at a checkpoint, before the checkpoint itself) and flush TensorBoard."""
        if not self.write:
            return
        write_csv(self.path, self.rows)
        for writer in (self._writers or {}).values():
            writer.flush()

    def close(self) -> None:
        for writer in (self._writers or {}).values():
            writer.close()
        self._writers = None

    def _tensorboard(self) -> bool:
        if self._writers is None:
            if not tensorboard_available():
                self._writers = {}
            else:
                from tensorboardX import SummaryWriter

                folder = lambda method, seed: os.path.join(self.tensorboard_dir, f"{method}_seed{seed}")
                self._writers = {
                    (m, s): SummaryWriter(folder(m, s), purge_step=self._purge_step) for m, s in self.members
                }
        return bool(self._writers)
