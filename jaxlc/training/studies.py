"""The ablation studies' arms as sweep variants (``jaxlc.analysis.ablation`` runs them).

A study's directory holds ``study.json`` (the study and its values); ``saved_arms``
rebuilds its arms from it, so that ``load_trained`` restores a study's sweep like a run's.
"""

from __future__ import annotations

import json
import os

from jaxlc.training.sweep import Variant

STUDIES = ("demo_share", "demo_episodes", "sampling", "hyper")
DEFAULT_VALUES = {
    "demo_share": (0.0, 0.1, 0.25, 0.5),
    "demo_episodes": (5, 20, 50),
    "sampling": ("uniform", "ratio", "prioritized"),
    "hyper": None,
}
SAMPLING = {
    "uniform": {"pool_share": True, "alpha": 0.0, "beta": 0.0},
    "ratio": {"pool_share": False, "alpha": 0.0, "beta": 0.0},
    "prioritized": {"pool_share": False},
}
STUDY_FILE = "study.json"


def arm_label(arm) -> str:
    """A hyper arm's name in reports: its overrides joined, or "config" for none."""
    return " ".join(arm) or "config"


def saved_values(study: str, values: list) -> tuple:
    """A study's values as study.json holds them (lists) back as parse_values / parse_arms give them."""
    return tuple(tuple(v) for v in values) if study == "hyper" else tuple(values)


def study_arms(study: str, values: tuple) -> list[Variant]:
    if study == "demo_share":
        return [Variant(f"share {v:g}", demo_share=float(v)) for v in values]
    if study == "demo_episodes":
        return [Variant(f"{n} episodes", demo_episodes=int(n)) for n in values]
    if study == "hyper":
        return [Variant(arm_label(arm), overrides=tuple(arm)) for arm in values]
    return [Variant(v, **SAMPLING[v]) for v in values]


def saved_arms(run_dir: str) -> list[Variant] | None:
    """The ablation arms of a study's directory (None for a training run)."""
    path = os.path.join(run_dir, STUDY_FILE)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        study = json.load(f)
    return study_arms(study["study"], saved_values(study["study"], study["values"]))
