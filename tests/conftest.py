"""Shared domain fixtures (fire task and GridWorld). Session-scoped so hypothesis tests may use
them; every fixture is immutable in use (tests never modify a task)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from importlib import resources

import pytest
from _ray_lock import ray_exclusive

import perturb_robot.tabletop  # noqa: F401  (chooses the headless GL backend before any test loads MuJoCo)
from perturb_robot.domains import FireTask, GridTask


@pytest.fixture(scope="session")
def fire_base() -> FireTask:
    """The base fire task: no wind, no dryness."""
    return FireTask(0, 0)


@pytest.fixture(scope="session")
def fire_windy_dry() -> FireTask:
    """The harshest test task: wind 9, dryness 9."""
    return FireTask(9, 9)


@pytest.fixture(scope="session")
def grid_task() -> GridTask:
    """The shipped 10×10 layout with the goal in the bottom-right corner."""
    return GridTask((9, 9))


@pytest.fixture(scope="session")
def grid_layout() -> dict:
    """The layout JSON file, read straight from disk (not through the package's loader)."""
    path = resources.files("perturb_robot.domains").joinpath("data/gridworld_layout.json")
    return json.loads(path.read_text())


@pytest.fixture
def one_ray_at_a_time() -> Iterator[None]:
    with ray_exclusive():
        yield
