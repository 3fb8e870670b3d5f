"""Per-episode training metrics: from the compiled program's step logs to ``train_metrics.csv``."""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from jaxlc.files import write_text

# train_metrics.csv's columns and the type each is read back as.
TYPES = {
    "method": str,
    "seed": int,
    "episode": int,
    "return": float,
    "lateral_position": float,
    "collision": int,
    "success": int,
    "length": int,
    "env_steps": int,
}
COLUMNS = tuple(TYPES)


def episode_rows(logs, members: list[tuple[str, int]], episodes_so_far: dict[tuple[str, int], int]) -> list[dict]:
    """Rows of every episode that ended in a chunk. ``logs``: a StepLog of numpy arrays,
    (members, steps, envs); episodes are numbered per member in the order they ended
    (step, then environment). ``episodes_so_far`` is updated in place."""
    rows = []
    for m, member in enumerate(members):
        steps, envs = np.nonzero(logs.done[m])  # row-major: ordered by step, then env
        for t, e in zip(steps, envs):
            episodes_so_far[member] = episodes_so_far.get(member, 0) + 1
            rows.append(
                {
                    "method": member[0],
                    "seed": member[1],
                    "episode": episodes_so_far[member],
                    "return": float(logs.episode_return[m, t, e]),
                    "lateral_position": float(logs.lateral_position[m, t, e]),
                    "collision": int(logs.collision[m, t, e]),
                    "success": int(logs.success[m, t, e]),
                    "length": int(logs.length[m, t, e]),
                    "env_steps": int(logs.env_steps[m, t]),
                }
            )
    return rows


def write_rows(path: str | os.PathLike, rows: list[dict], columns: tuple[str, ...]) -> None:
    """A CSV of ``rows`` (floats to 6 significant digits), written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{row[k]:.6g}" if isinstance(row[k], float) else row[k]) for k in columns})
    write_text(path, buf.getvalue())


def read_rows(path: str | os.PathLike, types: dict[str, type]) -> list[dict]:
    """The rows of a CSV, each column converted by ``types``; a missing column is an error naming it."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in types if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{os.fspath(path)}: missing columns {missing}; expected {list(types)}")
        return [{k: kind(row[k]) for k, kind in types.items()} for row in reader]


def write_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    write_rows(path, rows, COLUMNS)


def read_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a train_metrics.csv with their types."""
    return read_rows(path, TYPES)


def curves(rows: list[dict], method: str, key: str, seeds: list[int], window: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std over seeds of a moving average (over ``window`` episodes) of ``key``,
    per episode index, up to the episode count every seed reached."""
    per_seed = []
    for s in seeds:
        values = np.array([r[key] for r in rows if r["method"] == method and r["seed"] == s], float)
        if values.size == 0:
            return np.zeros(0), np.zeros(0)
        c = np.cumsum(np.insert(values, 0, 0.0))
        w = np.minimum(np.arange(1, values.size + 1), window)
        per_seed.append((c[1:] - c[np.arange(1, values.size + 1) - w]) / w)  # trailing mean
    n = min(len(p) for p in per_seed)
    stacked = np.stack([p[:n] for p in per_seed])
    return stacked.mean(0), stacked.std(0)
