"""Team MDPs: the fire-extinguishing task (§5.1) and the collaborative GridWorld (§5.2)."""

from __future__ import annotations

import math

from perturb_robot.domains.base import START_MODES, TeamMDP
from perturb_robot.domains.fire import FireTask
from perturb_robot.domains.gridworld import GridTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.vocabulary import DOMAINS

__all__ = ["DOMAINS", "START_MODES", "FireTask", "GridTask", "TeamMDP", "make_task", "parse_task"]


def check_domain(domain: object) -> str:
    if not isinstance(domain, str) or domain not in DOMAINS:
        raise InvalidParameterError(
            f"unknown domain {domain!r}: expected one of {', '.join(DOMAINS)}"
        )
    return domain


def make_task(domain: str, key, **options) -> TeamMDP:
    """A task from its key: fire ``(wind, dryness)``, grid goal ``(row, col)``."""
    check_domain(domain)
    what = "(wind, dryness)" if domain == "fire" else "(row, col) of the goal"
    try:
        a, b = key
    except (TypeError, ValueError):
        raise InvalidParameterError(f"task key {key!r} is not a pair {what}") from None
    if domain == "fire":
        return FireTask(a, b, **options)
    return GridTask((a, b), **options)


def parse_task(domain: str, text: str) -> tuple:
    """Parse ``"W,D"`` (fire) or ``"ROW,COL"`` (grid) into a task key."""
    check_domain(domain)
    what = "W,D (wind,dryness)" if domain == "fire" else "ROW,COL (goal cell)"
    parts = text.replace("[", "").replace("]", "").replace("(", "").replace(")", "").split(",")
    if len(parts) != 2:
        raise InvalidParameterError(f"task {text!r} is not of the form {what}")
    try:
        values = tuple(float(p) if domain == "fire" else int(p) for p in parts)
    except ValueError:
        raise InvalidParameterError(f"task {text!r} is not of the form {what}") from None
    if domain == "fire":
        if not all(math.isfinite(v) for v in values):
            raise InvalidParameterError(f"task {text!r}: wind and dryness must be numbers in 0..9")
        values = tuple(int(v) if v == int(v) else v for v in values)
    make_task(domain, values)  # validates ranges
    return values
