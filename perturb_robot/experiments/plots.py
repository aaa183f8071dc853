"""Figures: bar charts like the paper's Figs. 6 and 8 (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perturb_robot.experiments.compare import ALGORITHMS, LABELS

COLORS = {"adapt": "#1b9e77", "prql": "#7570b3", "prql_rbdist": "#d95f02", "q_learning": "#666666"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Lay out, write (creating the folder) and close a matplotlib figure."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    fig.clf()
    _pyplot().close(fig)
    return path


def plot_compare(result: dict, path: str | Path, title: str | None = None) -> Path:
    """Grouped bars per test task; PRQL and PRQL-RBDist carry min–max error bars."""
    plt = _pyplot()
    tasks = result["tasks"]
    algos = [a for a in ALGORITHMS if a in tasks[0]["algorithms"]]
    x = np.arange(len(tasks))
    width = 0.8 / len(algos)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(tasks) + 2), 4.2), dpi=120)
    for i, a in enumerate(algos):
        means = np.array([t["algorithms"][a]["mean"] for t in tasks])
        err = None
        if "min" in tasks[0]["algorithms"][a]:
            lo = np.array([t["algorithms"][a]["min"] for t in tasks])
            hi = np.array([t["algorithms"][a]["max"] for t in tasks])
            err = np.vstack([means - lo, hi - means])
        ax.bar(x + (i - (len(algos) - 1) / 2) * width, means, width, yerr=err, capsize=2,
               label=LABELS[a], color=COLORS[a])  # fmt: skip
    ax.set_xticks(x, [t["label"] for t in tasks])
    ax.set_xlabel(
        "test task (wind, dryness)" if result["domain"] == "fire" else "test goal (row, col)"
    )
    ax.set_ylabel("average accumulated reward")
    ax.axhline(0, color="black", lw=0.6)
    ep = result["config"]["episodes"]
    ax.set_title(title or f"{result['domain']}: after {ep:,} test episodes, "
                 f"{result['config']['runs']} runs (bars: PRQL priors / RBDist hidden units)",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=8, ncols=len(algos), loc="lower left")
    return save_figure(fig, path)
