"""Settings on the safety / success plane: held-out rates of several runs, pooled and plotted.

A *setting* is one trained policy family (a method of a run, or an arm of a study) and
the evaluations of it to pool: its held-out eval.json and, say, a validation one from
``python -m jaxlc.evaluate RUN --seed S --out DIR``. Counts are pooled over the
evaluations (collisions and successes out of all their episodes), with 95 % Wilson
intervals, so two settings compare on every episode they were judged on.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

from jaxlc.stats import wilson
from jaxlc.training.report import _pyplot, _save

TARGET_SUCCESS = 0.95  # the target: no collision and at least 95 % success


class TradeoffError(ValueError):
    """A setting that cannot be read; the message names the directory or key."""


@dataclass(frozen=True)
class Setting:
    label: str
    sources: tuple[str, ...]  # "DIR:KEY" of each pooled evaluation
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


def read_setting(spec: str) -> Setting:
    """``LABEL=DIR[:KEY][,DIR[:KEY]...]``; KEY is a method or arm name, by default
    d3qn_demo where the directory has it, or its only entry."""
    label, sep, sources = spec.partition("=")
    if not sep or not label.strip() or not sources.strip():
        raise TradeoffError(f"setting {spec!r} must look like LABEL=DIR[:KEY][,DIR[:KEY]...]")
    episodes = collisions = successes = 0
    used = []
    for source in sources.split(","):
        run_dir, _, key = source.strip().partition(":")
        entries = _entries(run_dir)
        if not key:
            key = "d3qn_demo" if "d3qn_demo" in entries else (next(iter(entries)) if len(entries) == 1 else "")
        if key not in entries:
            raise TradeoffError(f"{run_dir!r}: no policy {key!r} to read; it has {sorted(entries)} "
                                "(name one as DIR:KEY)")  # fmt: skip
        e = entries[key]
        try:
            n = int(e["episodes"])
            collisions += round(float(e["collision_rate"]) * n)
            successes += round(float(e["success_rate"]) * n)
        except (KeyError, TypeError, ValueError) as err:
            raise TradeoffError(f"{run_dir!r}: {key!r} lacks a number for {err} (episodes, collision_rate, "
                                "success_rate)") from None  # fmt: skip
        episodes += n
        used.append(f"{run_dir}:{key}")
    return Setting(label.strip(), tuple(used), episodes, collisions, successes)


def table(settings: list[Setting]) -> str:
    rows = ["| setting | collisions / episodes | collision % [95 % CI] | success % [95 % CI] | pooled |",
            "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for s in settings:
        c_lo, c_hi = wilson(s.collisions, s.episodes)
        s_lo, s_hi = wilson(s.successes, s.episodes)
        rows.append(
            f"| {s.label} | {s.collisions} / {s.episodes} | {100 * s.collision_rate:.2f} [{100 * c_lo:.2f}, "
            f"{100 * c_hi:.2f}] | {100 * s.success_rate:.1f} [{100 * s_lo:.1f}, {100 * s_hi:.1f}] | "
            f"{', '.join(f'`{u}`' for u in s.sources)} |"
        )
    return "\n".join(rows)


def plot(settings: list[Setting], path: str, title: str) -> None:
    """Success against collision rate, 95 % intervals on both axes; the target is the
    corner of no collision and at least 95 % success."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ax.axhspan(100 * TARGET_SUCCESS, 100.5, color="#2ca02c", alpha=0.08)
    ax.axvline(0.0, color="#2ca02c", lw=1, ls="--")
    ax.annotate("target: 0 collisions, >= 95 % success", (0.02, 99.5), fontsize=8, color="#2ca02c")
    palette = plt.get_cmap("tab20").colors  # 20 colours: the darker ten, then the lighter ten
    for i, s in enumerate(settings):
        colour, marker = palette[(2 * i) % 20 + (i // 10) % 2], "osD^v"[i % 5]
        c_lo, c_hi = wilson(s.collisions, s.episodes)
        s_lo, s_hi = wilson(s.successes, s.episodes)
        x, y = 100 * s.collision_rate, 100 * s.success_rate
        ax.errorbar(x, y, xerr=[[x - 100 * c_lo], [100 * c_hi - x]], yerr=[[y - 100 * s_lo], [100 * s_hi - y]],
                    fmt=marker, color=colour, capsize=3, label=f"{s.label} ({s.collisions}/{s.episodes})")  # fmt: skip
    ax.set_xlabel("collision % (pooled episodes, 95 % Wilson interval)")
    ax.set_ylabel("success %")
    ax.set_xlim(left=-0.05)
    ax.set_ylim(top=100.2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title)
    _save(fig, path)
    plt.close(fig)
