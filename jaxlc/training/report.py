"""Figures and the markdown report of a run: curves.png (Fig. 3), trace.png (Fig. 4), report.md."""

from __future__ import annotations

import os

import numpy as np

from jaxlc.config import Config
from jaxlc.files import atomic_write, write_text
from jaxlc.stats import wilson
from jaxlc.training.metrics import curves

COLOURS = {"d3qn_demo": "#d62728", "d3qn": "#1f77b4", "bc": "#2ca02c", "expert": "#7f7f7f", "maintain": "#bcbd22",
           "random": "#9467bd", "d3qn_dagger": "#ff7f0e"}  # fmt: skip
TARGET_SUCCESS = 0.95  # issue 9's target for the greedy policy: no collision and at least 95 % success
LABELS = {"d3qn_demo": "D3QN + demonstrations (proposed)", "d3qn": "vanilla D3QN", "bc": "imitation learning (BC)",
          "d3qn_dagger": "D3QN + demonstrations + expert labels (DAgger-style)"}  # fmt: skip


def _colour(name: str, i: int) -> str:
    return COLOURS.get(name, f"C{i}")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; no display needed
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"), binary=True)


def plot_curves(rows: list[dict], methods: list[str], seeds: list[int], path: str, window: int = 20,
                bc_eval: dict | None = None) -> None:  # fmt: skip
    """Episode reward, lateral position at the episode's end and collision rate over
    training episodes: mean over seeds of a trailing ``window``-episode average, +- std.
    BC has no training episodes; its held-out evaluation is drawn as a dashed level."""
    plt = _pyplot()
    panels = [("return", "episode reward"), ("lateral_position", "lateral position at the end (m)"),
              ("collision", "collision rate")]  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, (key, title) in zip(axes, panels):
        for i, m in enumerate(methods):
            colour = _colour(m, i)
            if m == "bc":
                if bc_eval is not None:
                    level = {"return": bc_eval["return_mean"], "lateral_position": bc_eval["lateral_mean"],
                             "collision": bc_eval["collision_rate"]}[key]  # fmt: skip
                    ax.axhline(level, color=colour, ls="--", label=LABELS[m] + " (held-out)")
                continue
            mean, std = curves(rows, m, key, seeds, window)
            x = np.arange(1, mean.size + 1)
            ax.plot(x, mean, color=colour, label=LABELS.get(m, m))
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.2)
        ax.set_xlabel("training episode (per seed)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"training curves: mean +- std over {len(seeds)} seeds, {window}-episode moving average")
    _save(fig, path)
    plt.close(fig)


def plot_trace(hud: list[dict], path: str, title: str) -> None:
    """Lateral displacement, lateral speed and longitudinal speed over one episode."""
    plt = _pyplot()
    t = np.array([h["time_s"] for h in hud])
    series = [("lateral_m", "lateral displacement (m)", 1.0), ("lateral_speed", "lateral speed (m/s)", 1.0),
              ("speed", "longitudinal speed (km/h)", 3.6)]  # fmt: skip
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, (key, label, scale) in zip(axes, series):
        ax.plot(t, scale * np.array([h[key] for h in hud]), marker=".", color="#d62728")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].axhline(1.3, color="grey", ls=":", label="1.3 m/s (the paper's bound)")
    axes[1].axhline(-1.3, color="grey", ls=":")
    axes[1].legend(fontsize=8)
    axes[2].set_xlabel("time (s), one point per 0.5 s decision")
    axes[0].invert_yaxis()  # y grows toward the shoulder: draw the shoulder at the bottom, as on a map
    fig.suptitle(title)
    _save(fig, path)
    plt.close(fig)


def plot_rates(results: dict[str, dict], path: str, title: str) -> None:
    """Held-out success and collision rates (95 % Wilson intervals) of named policies,
    side by side: the ablation and robustness figures."""
    plt = _pyplot()
    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(names) + 4), 4))
    for ax, (key, label) in zip(axes, [("success", "success %"), ("collision", "collision %")]):
        rate = np.array([100 * results[n][f"{key}_rate"] for n in names])
        ci = np.array([[100 * v for v in results[n][f"{key}_ci95"]] for n in names]).reshape(len(names), 2)
        err = np.stack([rate - ci[:, 0], ci[:, 1] - rate])
        ax.bar(np.arange(len(names)), rate, yerr=err, capsize=4, color=[_colour(n, i) for i, n in enumerate(names)])
        for x, r in enumerate(rate):
            ax.annotate(f"{r:.1f}", (x, r), textcoords="offset points", xytext=(8, 2), fontsize=8)
        ax.set_xticks(np.arange(len(names)), names, rotation=20, ha="right")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title)
    _save(fig, path)
    plt.close(fig)


def plot_tradeoff(settings: list, path: str, title: str) -> None:
    """Success against collision rate of jaxlc.training.tradeoff's settings, 95 % Wilson
    intervals on both axes; the target is the corner of no collision and at least 95 %
    success."""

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


def plot_robustness(result: dict, path: str) -> None:
    """Success and collision rates of every policy under every condition (grouped bars)."""
    plt = _pyplot()
    conditions = list(result["conditions"])
    policies = [k for k in result["conditions"][conditions[0]] if k != "overrides"]
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.5))
    width = 0.8 / len(policies)
    for ax, (key, label) in zip(axes, [("success", "success %"), ("collision", "collision %")]):
        for j, p in enumerate(policies):
            rows = [result["conditions"][c][p] for c in conditions]
            rate = np.array([100 * r[f"{key}_rate"] for r in rows])
            ci = np.array([[100 * v for v in r[f"{key}_ci95"]] for r in rows])
            x = np.arange(len(conditions)) + (j - (len(policies) - 1) / 2) * width
            ax.bar(x, rate, width, yerr=np.stack([rate - ci[:, 0], ci[:, 1] - rate]), capsize=3,
                   color=_colour(p, j), label=LABELS.get(p, p))  # fmt: skip
        ax.set_xticks(np.arange(len(conditions)), conditions, rotation=12, ha="right")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[1].legend(fontsize=8, loc="upper left")  # the collision bars leave that corner free
    fig.suptitle("held-out rates without retraining (95 % intervals)")
    _save(fig, path)
    plt.close(fig)


def margin_note(margin: float) -> str:
    """The sentence a report adds when its Q-network policies were cautious (eval.change_margin > 0)."""
    if not margin:
        return ""
    return (
        f" Decision-time caution: the Q-network methods take a lane-change action only where its Q-value "
        f"beats the best decision in lane by {margin:g} (`eval.change_margin`; BC keeps its argmax)."
    )


def plot_caution(result: dict, path: str) -> None:
    """Success against collision rate as the change margin grows, one panel per method
    (each on its own scale: vanilla D3QN's rates are an order of magnitude apart)."""
    plt = _pyplot()
    methods = list(result["methods"])
    fig, axes = plt.subplots(1, len(methods), figsize=(5.5 * len(methods), 4.2), squeeze=False)
    ensembles = result.get("ensembles", {})
    for j, (ax, method) in enumerate(zip(axes[0], methods)):
        rows = result["methods"][method]
        curves = [("one network per seed", rows, "o", "-", _colour(method, j))]
        for k, (rule, ens_rows) in enumerate(ensembles.get(method, {}).items()):
            curves.append((f"{len(rows[0]['seeds'])} seeds together ({rule})", ens_rows, "sD^v"[k % 4], "--", "0.3"))
        for label, rs, marker, ls, colour in curves:
            c = np.array([100 * r["collision_rate"] for r in rs])
            s = np.array([100 * r["success_rate"] for r in rs])
            c_ci = np.array([[100 * v for v in r["collision_ci95"]] for r in rs])
            s_ci = np.array([[100 * v for v in r["success_ci95"]] for r in rs])
            xerr, yerr = np.stack([c - c_ci[:, 0], c_ci[:, 1] - c]), np.stack([s - s_ci[:, 0], s_ci[:, 1] - s])
            ax.errorbar(c, s, xerr=xerr, yerr=yerr, marker=marker, ls=ls, capsize=2, color=colour, label=label)
            for r, x, y in zip(rs, c, s):
                ax.annotate(f"{r['change_margin']:g}", (x, y), textcoords="offset points", xytext=(5, -10), fontsize=8)
        if len(curves) > 1:
            ax.legend(fontsize=7)
        ax.set_title(LABELS.get(method, method), fontsize=9)
        ax.set_xlabel("collision % (95 % interval)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success %")
    fig.suptitle(f"change margin (labels) without retraining; scenario seeds {result['eval_seeds']}", fontsize=10)
    _save(fig, path)
    plt.close(fig)


def robustness_table(result: dict) -> str:
    conditions = list(result["conditions"])
    policies = [k for k in result["conditions"][conditions[0]] if k != "overrides"]
    lines = ["| condition | " + " | ".join(f"{p} collision % / success %" for p in policies) + " |",
             "| --- |" + " --- |" * len(policies)]  # fmt: skip
    for c in conditions:
        cells = [f"{100 * r['collision_rate']:.1f} / {100 * r['success_rate']:.1f}"
                 for r in (result["conditions"][c][p] for p in policies)]  # fmt: skip
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _pct(rate: float, ci: list[float]) -> str:
    return f"{100 * rate:.1f} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def table(evaluation: dict) -> str:
    """Markdown table of methods and baselines: collision %, success %, traffic speed."""
    lines = ["| policy | collision % [95 % CI] | success % [95 % CI] | traffic speed m/s | return | episodes x seeds |",
             "| --- | --- | --- | --- | ---: | --- |"]  # fmt: skip
    for group in ("methods", "baselines"):
        for name, r in evaluation.get(group, {}).items():
            label = LABELS.get(name, name if group == "methods" else f"{name} (reference)")
            lines.append(
                f"| {label} | {_pct(r['collision_rate'], r['collision_ci95'])} | {_pct(r['success_rate'], r['success_ci95'])} "
                f"| {r['traffic_speed_mean']:.2f} +- {r['traffic_speed_std']:.2f} | {r['return_mean']:.2f} "
                f"| {r['episodes'] // max(len(r['seeds']), 1)} x {len(r['seeds'])} |"
            )
    return "\n".join(lines)


def write_report(run_dir: str, cfg: Config, evaluation: dict, timings: dict, best: str | None) -> None:
    t = cfg.train
    lines = [
        f"# jaxlc run `{cfg.run.name}`",
        "",
        (
            f"Methods {', '.join(cfg.run.methods)}; seeds {list(cfg.seeds)}; {t.env_steps} environment steps per "
            f"D3QN member ({t.num_envs} environments each, batch {t.batch_size}, replay mode `{cfg.replay.mode}`, "
            f"demo share {cfg.replay.demo_share} for d3qn_demo and d3qn_dagger); demonstrations: "
            f"{evaluation.get('demos', {}).get('summary', 'none')}."
        ),
        "",
        "## Held-out evaluation (the paper's Table 3)",
        "",
        (
            f"Greedy policies on {cfg.eval_episodes_per_seed} held-out episodes per seed (seed s of every policy plays the same "
            "scenarios); rates pooled over seeds with 95 % Wilson intervals; traffic speed is the mean speed of the "
            "surrounding vehicles, mean +- std over episodes. Reference policies: `maintain` never changes lane, "
            "`random` is uniform over the 5 actions, `expert` is the scripted demonstrator (privileged state)."
            + margin_note(evaluation.get("change_margin", 0.0))
        ),
        "",
        table(evaluation),
        "",
        "Per seed (success %):",
        "",
    ]
    for name, r in evaluation.get("methods", {}).items():
        per = ", ".join(f"seed {s}: {100 * v['success_rate']:.1f}" for s, v in r["per_seed"].items())
        lines.append(f"- {name}: {per}")
    lines += ["", "## Training curves (Fig. 3)", "", "![training curves](curves.png)", ""]
    if best is not None:
        lines += [
            "## One held-out episode of the best method (Fig. 4)", "",
            f"`{best}`, seed {cfg.seeds[0]}: ![trace](trace.png)", "", "![episode](episode.gif)", "",
        ]  # fmt: skip
    lines += ["## Wall-clock time", "", "| stage | seconds |", "| --- | ---: |"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    lines += [
        "",
        "The resolved configuration is in `config.toml`; per-episode training metrics in `train_metrics.csv`.",
    ]
    write_text(os.path.join(run_dir, "report.md"), "\n".join(lines) + "\n")
