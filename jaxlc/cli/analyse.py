"""``jaxlc analyse``: analyses of trained runs (caution, collisions, robustness) and of
several runs together (tradeoff); none retrains."""

from __future__ import annotations

import argparse
import os
import time

from jaxlc.cli.common import (
    SPLIT_NAMES,
    add_ensemble_flag,
    add_episodes_flag,
    add_out_flag,
    comma_list,
    ensemble_rules,
    numbers,
)

HELP = "analyses of trained runs: caution, collisions, robustness, tradeoff, fisher"
EXAMPLES = """examples:
  jaxlc analyse caution runs/default --margins 0,0.05,0.1 --eval-seeds 6000000,7000000
  jaxlc analyse collisions runs/default
  jaxlc analyse tradeoff --setting demos runs/default --setting BC runs/default:bc
"""

CAUTION = """Decision-time caution on a trained run: its Q-networks, without retraining, take a lane-change
action only where its Q-value beats the best decision in lane by the margin (and that
decision otherwise); every margin plays the same scenarios, by default the tuning split's
(--split tuning, where settings are chosen). Pick a margin there, check it with --split
validation, then report it on the test split with `jaxlc evaluate RUN_DIR --change-margin M --out DIR`.
Each method's seed networks deciding together also play (--ensemble, default the run's
eval.ensembles; none for none), as one policy on the same scenarios: the argmax of their
mean Q, with the margin on the mean ("mean"), or a lane change only where every network
leads with it by the margin ("unanimous"). Writes caution.json, caution.md and
caution.png."""
CAUTION_EXAMPLES = """examples:
  jaxlc analyse caution runs/default --margins 0,0.05,0.1,0.2 --eval-seeds 6000000,7000000 --methods d3qn_demo
  jaxlc analyse caution runs/default --margins 0,0.1 --ensemble none --out caution
"""
COLLISIONS = """Where a trained run's collisions come from: every policy replays the held-out scenarios of the
run's eval.json, and each collision is classified (during the ego's own lane change or not,
the decision that change began at, the vehicle hit ahead or behind, whether the scripted
expert would have begun that change). Writes collisions.json and collisions.md."""
COLLISIONS_EXAMPLES = """examples:
  jaxlc analyse collisions runs/default
  jaxlc analyse collisions runs/default --episodes 200 --out collisions
"""
ROBUSTNESS = """A trained run on scenarios it was not trained on, without retraining: denser traffic (25
vehicles) and slower or faster traffic, or (--conditions road) other roads: lane widths,
long vehicles, goal distances, vehicle counts, IDM headways and MOBIL politeness. Every
policy plays: the D3QN and BC networks, each method's seeds deciding together (the run's
eval.ensembles unless --ensemble), and the scripted expert; for a run with d3qn_dagger,
its teacher too (the expert whose labels it learns). Writes robustness.json,
robustness.png and robustness.md."""
ROBUSTNESS_EXAMPLES = """examples:
  jaxlc analyse robustness runs/default
  jaxlc analyse robustness runs/default --episodes 600 --out robustness
  jaxlc analyse robustness runs/default --conditions road --out robustness-road
  jaxlc analyse robustness runs/default --conditions road --ensemble none --out robustness-road-single
"""
TRADEOFF = """Compare trained settings on the safety / success plane. Each --setting is a LABEL and one or
more RUN_DIR[:METHOD]: the eval.json (or a study's ablation.json) of each RUN_DIR, for the
method or arm METHOD (default d3qn_demo, or the directory's only one), pooled. Prints a
markdown table and writes it (tradeoff.md) with the figure (tradeoff.png)."""
TRADEOFF_EXAMPLES = """examples:
  jaxlc analyse tradeoff --setting "D3QN + demos" runs/default validation --setting BC runs/default:bc
  jaxlc analyse tradeoff --setting "share 0.5" "runs/ablate-demo_share:share 0.5" --out figures
"""


FISHER = """One-sided Fisher exact test that policy A's event rate (collisions, say) exceeds policy B's,
from counts K/N (events / episodes) of each, as docs/results.md quotes. The counts are taken as
independent samples (two policies on the same scenarios are paired: then it is conservative
in the usual case)."""
FISHER_EXAMPLES = """examples:
  jaxlc analyse fisher 12/2004 4/2004   # collisions of a method without and with a change margin
  jaxlc analyse fisher 9/2004 0/4008
"""


def add_parser(sub) -> None:
    p = sub.add_parser("analyse", help=HELP, description=HELP, epilog=EXAMPLES)
    analyses = p.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")
    add_caution(analyses)
    add_collisions(analyses)
    add_robustness(analyses)
    add_tradeoff(analyses)
    add_fisher(analyses)


def _run_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (jaxlc train or jaxlc ablate)")


# --- caution ---------------------------------------------------------------------------------
def add_caution(sub) -> None:
    p = sub.add_parser(
        "caution",
        help="a run's Q-networks under several decision-time change margins",
        description=CAUTION,
        epilog=CAUTION_EXAMPLES,
    )
    _run_dir(p)
    p.add_argument(
        "--margins",
        required=True,
        type=numbers(float, "--margins"),
        metavar="M1,M2,...",
        help="comma-separated change margins (Q-value units; 0 is the plain argmax)",
    )
    p.add_argument(
        "--eval-seeds",
        default=None,
        type=numbers(int, "--eval-seeds"),
        metavar="S1,S2,...",
        help="comma-separated custom scenario seeds, pooled (instead of --split)",
    )
    p.add_argument(
        "--split", default=None, choices=SPLIT_NAMES, help="the scenario stream (eval.split; default: tuning)"
    )
    p.add_argument("--methods", default=None, metavar="a,b", help="Q-network methods (default: all of the run's)")
    add_episodes_flag(p, "episodes per method and scenario seed, split over its seeds (default: eval.episodes)")
    add_ensemble_flag(p)
    add_out_flag(p, "caution.json, caution.md and caution.png", default_text="RUN_DIR")
    p.set_defaults(func=caution)


def caution(args: argparse.Namespace) -> int:
    from jaxlc.analysis.caution import caution_curve, table

    t0 = time.time()
    result = caution_curve(
        args.run_dir,
        args.margins,
        args.eval_seeds,
        comma_list(args.methods),
        args.episodes,
        args.out,
        ensemble_rules(args.ensemble),
        split=args.split,
    )
    print(table(result))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.out or args.run_dir, 'caution.md')}")
    return 0


# --- collisions ------------------------------------------------------------------------------
def add_collisions(sub) -> None:
    p = sub.add_parser(
        "collisions", help="classify a run's held-out collisions", description=COLLISIONS, epilog=COLLISIONS_EXAMPLES
    )
    _run_dir(p)
    add_episodes_flag(p, "held-out episodes per policy, split over its seeds (default: those of eval.json)")
    add_out_flag(p, "collisions.json and collisions.md, a new or empty one", default_text="RUN_DIR")
    p.set_defaults(func=collisions)


def collisions(args: argparse.Namespace) -> int:
    from jaxlc.analysis.collisions import collision_table, diagnose_collisions, expert_table, failed_check_table

    t0 = time.time()
    result = diagnose_collisions(args.run_dir, args.episodes, args.out)
    print("\n\n".join([collision_table(result), expert_table(result), failed_check_table(result)]))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.out or args.run_dir, 'collisions.md')}")
    return 0


# --- robustness ------------------------------------------------------------------------------
def add_robustness(sub) -> None:
    p = sub.add_parser(
        "robustness",
        help="a run's policies in other traffic and on other roads",
        description=ROBUSTNESS,
        epilog=ROBUSTNESS_EXAMPLES,
    )
    _run_dir(p)
    add_episodes_flag(p, "held-out episodes per policy and condition, split over its seeds (default: eval.episodes)")
    p.add_argument(
        "--conditions",
        choices=("traffic", "road", "all"),
        default="traffic",
        help="traffic: denser, slower, faster; road: lane width, long vehicles, goal distance, vehicle count, "
        "IDM headway, MOBIL politeness (default: traffic)",
    )
    add_ensemble_flag(p)
    add_out_flag(p, "robustness.json, robustness.png and robustness.md, a new or empty one", default_text="RUN_DIR")
    p.set_defaults(func=robustness)


def robustness(args: argparse.Namespace) -> int:
    from jaxlc.analysis.figures import robustness_table
    from jaxlc.analysis.robustness import CONDITION_SETS, evaluate_robustness

    t0 = time.time()
    rules = ensemble_rules(args.ensemble)
    result = evaluate_robustness(
        args.run_dir, args.episodes, CONDITION_SETS[args.conditions], out_dir=args.out, ensemble_rules=rules
    )
    print(robustness_table(result))
    print(f"\n{time.time() - t0:.0f} s; report: {os.path.join(args.out or args.run_dir, 'robustness.md')}")
    return 0


# --- tradeoff --------------------------------------------------------------------------------
def add_tradeoff(sub) -> None:
    p = sub.add_parser(
        "tradeoff",
        help="several runs' settings on the safety / success plane",
        description=TRADEOFF,
        epilog=TRADEOFF_EXAMPLES,
    )
    p.add_argument(
        "--setting",
        dest="settings",
        action="append",
        nargs="+",
        required=True,
        metavar=("LABEL", "RUN_DIR[:METHOD]"),
        help="a label, then the evaluations to pool (repeatable: one per setting)",
    )
    add_out_flag(p, "tradeoff.png and tradeoff.md", default=".")
    p.add_argument("--title", default="held-out collision and success rates", metavar="T", help="the figure's title")
    p.set_defaults(func=tradeoff)


def tradeoff(args: argparse.Namespace) -> int:
    from jaxlc.analysis.figures import plot_tradeoff
    from jaxlc.analysis.tradeoff import read_setting, table
    from jaxlc.files import write_text

    settings = [read_setting(label, sources) for label, *sources in args.settings]
    text = table(settings)
    print(text)
    os.makedirs(args.out, exist_ok=True)
    write_text(os.path.join(args.out, "tradeoff.md"), text + "\n")
    plot_tradeoff(settings, os.path.join(args.out, "tradeoff.png"), args.title)
    print(f"\ntable and figure: {os.path.join(args.out, 'tradeoff.md')}, {os.path.join(args.out, 'tradeoff.png')}")
    return 0


# --- fisher ----------------------------------------------------------------------------------
def _count(text: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected EVENTS/EPISODES, e.g. 12/2004") from None
    if not 0 <= k <= n or n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 <= EVENTS <= EPISODES and EPISODES >= 1")
    return k, n


def add_fisher(sub) -> None:
    p = sub.add_parser(
        "fisher", help="one-sided Fisher exact test of two event counts", description=FISHER, epilog=FISHER_EXAMPLES
    )
    p.add_argument("a", metavar="K_A/N_A", type=_count, help="policy A's events / episodes")
    p.add_argument("b", metavar="K_B/N_B", type=_count, help="policy B's events / episodes")
    p.set_defaults(func=fisher)


def fisher(args: argparse.Namespace) -> int:
    from jaxlc.evaluation.stats import fisher_one_sided

    (ka, na), (kb, nb) = args.a, args.b
    print(f"{ka}/{na} against {kb}/{nb}: one-sided Fisher p = {fisher_one_sided(ka, na, kb, nb):.2g}")
    return 0
