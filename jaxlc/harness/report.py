"""Figures and the markdown report of a run: curves.png (Fig. 3), trace.png (Fig. 4), report.md,
and the held-out table the analyses' reports share."""

from __future__ import annotations

import os

import numpy as np

from jaxlc.config import DEMO_METHODS, Config
from jaxlc.evaluation.decisions import ensemble_name
from jaxlc.files import write_text
from jaxlc.harness.metrics import curves
from jaxlc.plotting import LABELS, policy_colour, pyplot, save_figure


def plot_curves(
    rows: list[dict], methods: list[str], seeds: list[int], path: str, window: int = 20, bc_eval: dict | None = None
) -> None:
    """Episode reward, lateral position at the episode's end and collision rate over
    training episodes: mean over seeds of a trailing ``window``-episode average, +- std.
    BC has no training episodes; its held-out evaluation is drawn as a dashed level."""
    plt = pyplot()
    n_episodes = lambda m, s: sum(1 for r in rows if r["method"] == m and r["seed"] == s)
    panels = [
        ("return", "episode reward"),
        ("lateral_position", "lateral position at the end (m, + toward the shoulder)"),
        ("collision", "collision rate"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, (key, title) in zip(axes, panels):
        longest = 0  # the most episodes a curve of this panel shows
        for i, m in enumerate(methods):
            colour = policy_colour(m, i)
            if m == "bc":
                if bc_eval is not None:
                    level = {
                        "return": bc_eval["return_mean"],
                        "lateral_position": bc_eval["lateral_mean"],
                        "collision": bc_eval["collision_rate"],
                    }[key]
                    ax.axhline(level, color=colour, ls="--", label=LABELS[m] + " (held-out)")
                continue
            mean, std = curves(rows, m, key, seeds, window)
            x = np.arange(1, mean.size + 1)
            longest = max(longest, mean.size)
            marker = "o" if mean.size < 30 else None  # a short run's few episodes show as points
            ax.plot(x, mean, color=colour, marker=marker, label=LABELS.get(m, m))
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.2)
            shortest = min(n_episodes(m, s) for s in seeds)
            if shortest < 2:
                note = f"{LABELS.get(m, m)}: {shortest} training episode(s) in its shortest seed"
                ax.text(0.02, 0.95 - 0.07 * i, note, transform=ax.transAxes, fontsize=8, va="top", color=colour)
        ax.set_xlabel("training episode (per seed)")
        if longest < 30:  # a short run: its few episodes on whole-number ticks, not an axis around one point
            ax.set_xlim(0.5, max(longest, 1) + 0.5)
            ax.set_xticks(range(1, max(longest, 1) + 1, max(1, longest // 10)))
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"training curves: mean +- std over {len(seeds)} seeds, {window}-episode moving average")
    save_figure(fig, path)
    plt.close(fig)


def plot_trace(hud: list[dict], path: str, title: str) -> None:
    """Lateral displacement, lateral speed and longitudinal speed over one episode."""
    plt = pyplot()
    t = np.array([h["time_s"] for h in hud])
    series = [
        ("lateral_m", "lateral displacement (m)", 1.0),
        ("lateral_speed", "lateral speed (m/s)", 1.0),
        ("speed", "longitudinal speed (km/h)", 3.6),
    ]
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
    axes[0].text(0.01, 0.04, "shoulder lane side (down)", transform=axes[0].transAxes, fontsize=8, color="grey")
    axes[0].text(0.01, 0.9, "leftmost lane side (up)", transform=axes[0].transAxes, fontsize=8, color="grey")
    fig.suptitle(title)
    save_figure(fig, path)
    plt.close(fig)


def margin_note(margin: float) -> str:
    """The sentence a report adds when its Q-network policies were cautious (eval.change_margin > 0)."""
    if not margin:
        return ""
    return (
        f" Decision-time caution: the Q-network methods take a lane-change action only where its Q-value "
        f"beats the best decision in lane by {margin:g} (`eval.change_margin`; BC keeps its argmax)."
    )


def _pct(rate: float, ci: list[float]) -> str:
    return f"{100 * rate:.1f} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _ci(ci: list[float] | None) -> str:
    return "-" if ci is None else f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _rows(evaluation: dict):
    """(label, summary) of every method, every seed ensemble and every reference policy, in table order."""
    for name, r in evaluation.get("methods", {}).items():
        yield LABELS.get(name, name), r
        for rule, e in evaluation.get("ensembles", {}).get(name, {}).items():
            yield ensemble_name(name, rule, len(e["seeds"])), e
    for name, r in evaluation.get("baselines", {}).items():
        yield f"{name} (reference)", r


def table(evaluation: dict) -> str:
    """Markdown table of methods, seed ensembles and baselines: collision %, success % (each with
    its Wilson interval and its seed-bootstrap interval), traffic speed."""
    lines = [
        (
            "| policy | collision % [95 % CI] | seed CI | success % [95 % CI] | seed CI | traffic speed m/s "
            "| return | episodes x seeds |"
        ),
        "| --- | --- | --- | --- | --- | --- | ---: | --- |",
    ]
    for label, r in _rows(evaluation):
        lines.append(
            f"| {label} | {_pct(r['collision_rate'], r['collision_ci95'])} | {_ci(r.get('collision_ci_seeds'))} "
            f"| {_pct(r['success_rate'], r['success_ci95'])} | {_ci(r.get('success_ci_seeds'))} "
            f"| {r['traffic_speed_mean']:.2f} +- {r['traffic_speed_std']:.2f} | {r['return_mean']:.2f} "
            f"| {r['episodes'] // max(len(r['seeds']), 1)} x {len(r['seeds'])} |"
        )
    return "\n".join(lines)


def driving_table(evaluation: dict) -> str:
    """Markdown table of how every policy drives: the ego's speed after its decisions and decisions per episode."""
    lines = [
        (
            "| policy | ego speed m/s, mean | 5th percentile | decisions slower than the traffic's minimum desired "
            "speed % | decisions per episode |"
        ),
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for label, r in _rows(evaluation):
        if "ego_speed_mean" in r:
            lines.append(
                f"| {label} | {r['ego_speed_mean']:.2f} | {r['ego_speed_p5']:.2f} "
                f"| {100 * r['ego_slow_share']:.1f} | {r['decisions_per_episode']:.1f} |"
            )
    return "\n".join(lines)


def per_seed_table(evaluation: dict) -> str:
    """Markdown table of every method's success and collision rates per seed and their range over seeds."""
    lines = [
        "| method | success % per seed | spread (max - min) | collision % per seed | spread (max - min) |",
        "| --- | --- | ---: | --- | ---: |",
    ]
    for name, r in evaluation.get("methods", {}).items():
        cells = []
        for key in ("success_rate", "collision_rate"):
            values = [v[key] for v in r["per_seed"].values()]
            cells.append(", ".join(f"{s}: {100 * v:.1f}" for s, v in zip(r["per_seed"], values)))
            cells.append(f"{100 * (max(values) - min(values)):.1f}")
        lines.append(f"| {LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def roads_note(cfg: Config, evaluation: dict) -> str:
    """report.md's sentence on the roads played: drawn per episode, or the fixed road of a
    run trained on random ones (``jaxlc evaluate --fixed-road``); none for a one-road run."""
    if evaluation.get("roads") == "randomized":
        drawn = ", ".join(f"`{name}`" for name, _ in cfg.randomize)
        return f" Every episode draws its road and traffic from `[scenario.randomize]` ({drawn}), as in training."
    left_out = evaluation.get("randomize_left_out")
    if left_out:
        return (
            f" Roads: `[scenario]`'s one road; the run trained on roads drawn from `[scenario.randomize]` "
            f"({', '.join(f'`{n}`' for n in left_out)}), left out here (`--fixed-road`)."
        )
    return ""


# report.md's words for the reference policies (jaxlc.evaluation.policies.POLICIES) a run may play.
REFERENCE_NOTES = {
    "maintain": "never changes lane",
    "random": "is uniform over the 5 actions",
    "right": "changes lane right at every decision",
    "expert": "is the scripted one-decision rule (privileged state)",
    "human_like": "is the scripted rule with a human's hesitation and noise",
    "planner": "is the planning demonstrator (privileged state)",
    "teacher": "is d3qn_dagger's labelling rule",
}


def _references_note(evaluation: dict) -> str:
    """The sentence naming the reference policies this run played, each with what it is."""
    names = list(evaluation.get("baselines", {}))
    if not names:
        return ""
    notes = [f"`{n}` {REFERENCE_NOTES[n]}" if n in REFERENCE_NOTES else f"`{n}`" for n in names]
    return " Reference policies: " + ", ".join(notes) + "."


def _best_note(evaluation: dict, best: str) -> str:
    """Why ``best`` (results.best_method) was chosen, true also when no method succeeded."""
    if evaluation["methods"][best]["success_rate"] > 0:
        return "the method with the highest held-out success rate"
    return "no method succeeded in a held-out episode; the one with the fewest collisions"


def write_report(run_dir: str, cfg: Config, evaluation: dict, timings: dict, best: str | None) -> None:
    t = cfg.train
    demo_methods = [m for m in cfg.rl_methods if m in DEMO_METHODS]
    share = f", demo share {cfg.replay.demo_share} for {' and '.join(demo_methods)}" if demo_methods else ""
    lines = [
        f"# jaxlc run `{cfg.run.name}`",
        "",
        (
            f"Methods {', '.join(cfg.run.methods)}; seeds {list(cfg.seeds)}; {t.env_steps} environment steps per "
            f"D3QN member ({t.num_envs} environments each, batch {t.batch_size}, replay mode `{cfg.replay.mode}`"
            f"{share}); demonstrations: "
            f"{evaluation.get('demos', {}).get('summary', 'none')}."
        ),
        "",
        "## Held-out evaluation (the paper's Table 3)",
        "",
        (
            f"Greedy policies on {cfg.eval_episodes_per_seed} held-out episodes per seed (seed s of every policy plays the same "
            "scenarios); rates pooled over seeds with 95 % Wilson intervals; traffic speed is the mean speed of the "
            "surrounding vehicles, mean +- std over episodes."
            + _references_note(evaluation)
            + margin_note(evaluation.get("change_margin", 0.0))
            + roads_note(cfg, evaluation)
        ),
        "",
        (
            f'"seed CI": {evaluation.get("ci_seeds", "none")} (10,000 resamples): it counts the spread between '
            'seeds, which the Wilson interval, treating every episode as independent, does not. "S seeds '
            "together\": the method's seed networks as one policy on the same scenarios (`eval.ensembles`): "
            '"mean" takes the argmax of their mean Q-values, "unanimous" also lets any network veto a lane '
            "change; one policy, so Wilson intervals only."
        ),
        "",
        table(evaluation),
        "",
        "Per seed: a method carried or sunk by one seed shows here.",
        "",
        per_seed_table(evaluation),
        "",
        (
            "How they drive: the ego's speed after each decision, over all decisions of all episodes (the 5th "
            "percentile to 0.125 m/s), the share of decisions it was slower than the traffic's slowest desired speed "
            "(`traffic_speed_min`), and decisions per episode (0.5 s each)."
        ),
        "",
        driving_table(evaluation),
    ]
    lines += ["", "## Training curves (Fig. 3)", "", "![training curves](curves.png)", ""]
    if best is not None:
        lines += [
            "## One held-out episode (Fig. 4)",
            "",
            f"`{best}` ({_best_note(evaluation, best)}), seed {cfg.seeds[0]}: ![trace](trace.png)",
            "",
            "![episode](episode.gif)",
            "",
        ]
    lines += ["## Wall-clock time", "", "| stage | seconds |", "| --- | ---: |"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    lines += [
        "",
        "The resolved configuration is in `config.toml`; per-episode training metrics in `train_metrics.csv`.",
    ]
    write_text(os.path.join(run_dir, "report.md"), "\n".join(lines) + "\n")
