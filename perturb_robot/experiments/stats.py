"""Counting "A ≥ B on k of n tasks" with standard errors (issue 9): one home for the sweep's and
the comparison's counts."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: A difference counts as a win or a loss beyond this many standard errors.
SE_MARGIN = 2.0


def standard_error(x: np.ndarray) -> float:
    """Standard error of the mean of ``x`` (0 for a single value)."""
    return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else 0.0


def outcome(diff: float, se: float, margin: float = SE_MARGIN) -> str:
    """'win' if ``diff`` > margin·SE, 'loss' if < −margin·SE, else 'tie'."""
    if diff > margin * se:
        return "win"
    if diff < -margin * se:
        return "loss"
    return "tie"


def count_tasks(diffs: Sequence[float], ses: Sequence[float], margin: float = SE_MARGIN) -> dict:
    """ "A ≥ B on k of n tasks" from per-task differences A − B and their standard errors: k, its
    standard error (task t counts with probability Φ(d_t / SE_t)), and wins / ties / losses."""
    d, se = np.asarray(diffs, dtype=float), np.asarray(ses, dtype=float)
    p = np.array([
        (1.0 if x >= 0 else 0.0) if e == 0 else 0.5 * (1 + math.erf(x / (e * math.sqrt(2))))
        for x, e in zip(d, se, strict=True)
    ])  # fmt: skip
    outs = [outcome(float(x), float(e), margin) for x, e in zip(d, se, strict=True)]
    return {
        "k": int((d >= 0).sum()),
        "n": len(d),
        "k_se": float(np.sqrt((p * (1 - p)).sum())),
        "wins": outs.count("win"),
        "ties": outs.count("tie"),
        "losses": outs.count("loss"),
        "margin_se": margin,
    }
