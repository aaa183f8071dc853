"""Figures: bar charts like the paper's Figs. 6 and 8 (matplotlib, headless), and the one
figure saver, which writes atomically (:mod:`perturb_robot.outputs`)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.compare import ALGORITHMS, LABELS
from perturb_robot.outputs import check_output, write_atomic

COLORS = {"adapt": "#1b9e77", "prql": "#7570b3", "prql_rbdist": "#d95f02", "q_learning": "#666666"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_format(path: str | os.PathLike, what: str = "--plot") -> str:
    """The format ``path``'s suffix names (``png`` without one); refuse one matplotlib lacks."""
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(path).suffix[1:].lower() or "png"
    known = FigureCanvasBase.get_supported_filetypes()
    if fmt not in known:
        raise InvalidParameterError(
            f"{what} {os.fspath(path)!r}: matplotlib cannot write {fmt!r} figures; use a file "
            f"name ending in one of {', '.join('.' + k for k in sorted(known))}"
        )
    return fmt


def check_figure_path(
    path: str | os.PathLike, *, inputs: Iterable[str | os.PathLike] = (), what: str = "--plot"
) -> Path:
    """:func:`~perturb_robot.outputs.check_output` plus a format matplotlib can write."""
    figure_format(path, what)
    return check_output(path, inputs=inputs, what=what, kind="figure")


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Lay out, write atomically (creating the folder) and close a matplotlib figure; the
    suffix picks the format (png without one)."""
    try:
        fmt = figure_format(path, "figure")
        fig.tight_layout()
        return write_atomic(path, lambda fh: fig.savefig(fh, format=fmt))
    finally:
        fig.clf()
        _pyplot().close(fig)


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
