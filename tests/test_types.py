"""The package type-checks: ``mypy perturb_robot`` with the configuration in pyproject.toml
(``[tool.mypy]``) reports nothing. The wheel ships ``perturb_robot/py.typed`` (tests/test_wheel.py),
so these signatures are what a user's type checker sees."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None,
    reason="mypy is not installed (pip install -e '.[dev]')",
)
def test_mypy_clean_on_the_package(tmp_path):
    config = ["--config-file", str(ROOT / "pyproject.toml")]
    cache = ["--cache-dir", str(tmp_path / "mypy-cache")]  # a fresh check, nothing in the tree
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "perturb_robot", *config, *cache],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"mypy found errors:\n{proc.stdout}{proc.stderr}"
