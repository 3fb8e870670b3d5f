"""The analyses' figures and tables: ablation and robustness rates, the safety / success
plane, the change-margin curves (the main run's own figures are ``jaxlc.harness.report``'s)."""

from __future__ import annotations

import numpy as np

from jaxlc.evaluation.stats import wilson
from jaxlc.plotting import LABELS, policy_colour, pyplot, save_figure

TARGET_SUCCESS = 0.95  # issue 9's target for the greedy policy: no collision and at least 95 % success


def plot_rates(results: dict[str, dict], path: str, title: str) -> None:
    """Held-out success and collision rates (95 % Wilson intervals) of named policies,
    side by side: the ablation and robustness figures."""
    plt = pyplot()
    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(names) + 4), 4))
    for ax, (key, label) in zip(axes, [("success", "success %"), ("collision", "collision %")]):
        rate = np.array([100 * results[n][f"{key}_rate"] for n in names])
        ci = np.array([[100 * v for v in results[n][f"{key}_ci95"]] for n in names]).reshape(len(names), 2)
        err = np.stack([rate - ci[:, 0], ci[:, 1] - rate])
        colours = [policy_colour(n, i) for i, n in enumerate(names)]
        ax.bar(np.arange(len(names)), rate, yerr=err, capsize=4, color=colours)
        for x, r in enumerate(rate):
            ax.annotate(f"{r:.1f}", (x, r), textcoords="offset points", xytext=(8, 2), fontsize=8)
        ax.set_xticks(np.arange(len(names)), names, rotation=20, ha="right")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title)
    save_figure(fig, path)
    plt.close(fig)


def plot_tradeoff(settings: list, path: str, title: str) -> None:
    """Success against collision rate of jaxlc.analysis.tradeoff's settings, 95 % Wilson
    intervals on both axes; the target is the corner of no collision and at least 95 %
    success."""

    plt = pyplot()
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
        ax.errorbar(
            x,
            y,
            xerr=[[x - 100 * c_lo], [100 * c_hi - x]],
            yerr=[[y - 100 * s_lo], [100 * s_hi - y]],
            fmt=marker,
            color=colour,
            capsize=3,
            label=f"{s.label} ({s.collisions}/{s.episodes})",
        )
    ax.set_xlabel("collision % (pooled episodes, 95 % Wilson interval)")
    ax.set_ylabel("success %")
    ax.set_xlim(left=-0.05)
    ax.set_ylim(top=100.2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title)
    save_figure(fig, path)
    plt.close(fig)


def plot_robustness(result: dict, path: str) -> None:
    """Success and collision rates of every policy under every condition (grouped bars;
    a method's seeds deciding together hatched in its colour)."""
    plt = pyplot()
    conditions = list(result["conditions"])
    policies = [k for k in result["conditions"][conditions[0]] if k != "overrides"]
    ensembles = result.get("ensembles", {})
    fig, axes = plt.subplots(1, 2, figsize=(max(14.0, 1.6 * len(conditions)), 4.8))
    width = 0.8 / len(policies)
    for ax, (key, label) in zip(axes, [("success", "success %"), ("collision", "collision %")]):
        for j, p in enumerate(policies):
            rows = [result["conditions"][c][p] for c in conditions]
            rate = np.array([100 * r[f"{key}_rate"] for r in rows])
            ci = np.array([[100 * v for v in r[f"{key}_ci95"]] for r in rows])
            x = np.arange(len(conditions)) + (j - (len(policies) - 1) / 2) * width
            method = ensembles.get(p)  # a method's seeds deciding together: its colour, hatched
            ax.bar(
                x,
                rate,
                width,
                yerr=np.stack([rate - ci[:, 0], ci[:, 1] - rate]),
                capsize=3,
                color=policy_colour(method or p, j),
                hatch="//" if method else None,
                edgecolor="white" if method else None,
                label=LABELS.get(p, p),
            )
        ax.set_xticks(np.arange(len(conditions)), conditions, rotation=12 if len(conditions) <= 5 else 30, ha="right")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[1].legend(fontsize=8, loc="upper left")  # the collision bars leave that corner free
    fig.suptitle("held-out rates without retraining (95 % intervals)")
    save_figure(fig, path)
    plt.close(fig)


def plot_caution(result: dict, path: str) -> None:
    """Success against collision rate as the change margin grows, one panel per method
    (each on its own scale: vanilla D3QN's rates are an order of magnitude apart)."""
    plt = pyplot()
    methods = list(result["methods"])
    fig, axes = plt.subplots(1, len(methods), figsize=(5.5 * len(methods), 4.2), squeeze=False)
    ensembles = result.get("ensembles", {})
    for j, (ax, method) in enumerate(zip(axes[0], methods)):
        rows = result["methods"][method]
        curves = [("one network per seed", rows, "o", "-", policy_colour(method, j))]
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
    save_figure(fig, path)
    plt.close(fig)


def robustness_table(result: dict) -> str:
    conditions = list(result["conditions"])
    policies = [k for k in result["conditions"][conditions[0]] if k != "overrides"]
    lines = [
        "| condition | " + " | ".join(f"{p} collision % / success %" for p in policies) + " |",
        "| --- |" + " --- |" * len(policies),
    ]
    for c in conditions:
        cells = [
            f"{100 * r['collision_rate']:.1f} / {100 * r['success_rate']:.1f}"
            for r in (result["conditions"][c][p] for p in policies)
        ]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
