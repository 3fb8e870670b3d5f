"""What every figure of jaxlc shares: the methods' colours and labels, matplotlib on the
file-only backend, and atomic PNG writes."""

from __future__ import annotations

from jaxlc.files import atomic_write

COLOURS = {
    "d3qn_demo": "#d62728",
    "d3qn": "#1f77b4",
    "bc": "#2ca02c",
    "expert": "#7f7f7f",
    "planner": "#17becf",
    "teacher": "#3f3f3f",  # d3qn_dagger's labelling expert: a darker grey than the expert
    "maintain": "#bcbd22",
    "random": "#9467bd",
    "d3qn_dagger": "#ff7f0e",
}
LABELS = {
    "d3qn_demo": "D3QN + demonstrations",
    "d3qn": "vanilla D3QN",
    "bc": "imitation learning (BC)",
    "d3qn_dagger": "D3QN + demonstrations + expert labels (DAgger-style)",
    "planner": "planning demonstrator (reference)",
    "expert": "scripted rule (reference)",
}


def policy_colour(name: str, i: int) -> str:
    """A method's or policy's colour in every figure (matplotlib's cycle for other names)."""
    return COLOURS.get(name, f"C{i}")


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend, imported on first use (keeps imports fast)."""
    import matplotlib

    matplotlib.use("Agg")  # files only; no display needed
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str) -> None:
    """Write a figure atomically (jaxlc.files.atomic_write)."""
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"), binary=True)
