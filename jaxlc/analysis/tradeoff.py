"""Settings on the safety / success plane: held-out rates of several runs, pooled and plotted.

A *setting* is one trained policy family (a method of a run, or an arm of a study) and
the evaluations of it to pool: its held-out eval.json and, say, a validation one from
``jaxlc evaluate RUN --split validation --out DIR``. Counts are pooled over the
evaluations (collisions and successes out of all their episodes), with 95 % Wilson
intervals, so two settings compare on every episode they were judged on.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

from jaxlc.evaluation.stats import wilson


class TradeoffError(ValueError):
    """A setting that cannot be read; the message names the directory or key."""


@dataclass(frozen=True)
class Setting:
    label: str
    sources: tuple[str, ...]  # "RUN_DIR:METHOD" of each pooled evaluation
    episodes: int
    collisions: int
    successes: int

    @property
    def collision_rate(self) -> float:
        return self.collisions / self.episodes

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes


def _entries(run_dir: str) -> dict:
    """The evaluated policies of a directory: eval.json's methods, else ablation.json's arms."""
    for name, field in (("eval.json", "methods"), ("ablation.json", "arms")):
        path = os.path.join(run_dir, name)
        if os.path.exists(path):
            try:
                with open(path) as f:
                    entries = json.load(f)[field]
            except (json.JSONDecodeError, KeyError, TypeError) as err:
                raise TradeoffError(f"{path}: expected a JSON object with {field!r} ({err})") from None
            if not isinstance(entries, dict) or not entries:
                raise TradeoffError(f"{path}: {field!r} should name at least one evaluated policy")
            return entries
    raise TradeoffError(f"{run_dir!r} has neither eval.json nor ablation.json")


def split_source(source: str) -> tuple[str, str]:
    """``RUN_DIR[:METHOD]`` -> (RUN_DIR, METHOD or ""); a directory whose name holds ":" stays whole."""
    run_dir, sep, key = source.rpartition(":")
    if not sep or os.path.isdir(source):
        return source, ""
    return run_dir, key


def read_setting(label: str, sources) -> Setting:
    """A setting named ``label``, pooled over ``sources``, each ``RUN_DIR[:METHOD]``; METHOD
    is a method or arm name, by default d3qn_demo where the directory has it, or its only entry."""
    if not label.strip():
        raise TradeoffError("--setting: the label (its first value) is empty")
    if not sources:
        raise TradeoffError(f"--setting {label}: name at least one RUN_DIR[:METHOD] after the label")
    episodes = collisions = successes = 0
    used = []
    for source in sources:
        run_dir, key = split_source(source.strip())
        entries = _entries(run_dir)
        if not key:
            key = "d3qn_demo" if "d3qn_demo" in entries else (next(iter(entries)) if len(entries) == 1 else "")
        if key not in entries:
            raise TradeoffError(
                f"{run_dir!r}: no policy {key!r} to read; it has {sorted(entries)} (name one as RUN_DIR:METHOD)"
            )
        e = entries[key]
        try:
            n = int(e["episodes"])
            collisions += round(float(e["collision_rate"]) * n)
            successes += round(float(e["success_rate"]) * n)
        except (KeyError, TypeError, ValueError) as err:
            raise TradeoffError(
                f"{run_dir!r}: {key!r} lacks a number for {err} (episodes, collision_rate, success_rate)"
            ) from None
        episodes += n
        used.append(f"{run_dir}:{key}")
    return Setting(label.strip(), tuple(used), episodes, collisions, successes)


def table(settings: list[Setting]) -> str:
    rows = [
        "| setting | collisions / episodes | collision % [95 % CI] | success % [95 % CI] | pooled |",
        "| --- | --- | --- | --- | --- |",
    ]
    for s in settings:
        c_lo, c_hi = wilson(s.collisions, s.episodes)
        s_lo, s_hi = wilson(s.successes, s.episodes)
        rows.append(
            f"| {s.label} | {s.collisions} / {s.episodes} | {100 * s.collision_rate:.2f} [{100 * c_lo:.2f}, "
            f"{100 * c_hi:.2f}] | {100 * s.success_rate:.1f} [{100 * s_lo:.1f}, {100 * s_hi:.1f}] | "
            f"{', '.join(f'`{u}`' for u in s.sources)} |"
        )
    return "\n".join(rows)
