"""``compare --cluster ray`` through the real command line: the runs go to a local Ray instance
(started by the command) and the result equals the serial run's, number for number."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["compare", "--domain", "fire", "--tasks", "7,3", "--runs", "2", "--episodes", "200",
        "--train-episodes", "3000", "--eval-episodes", "10", "--algorithms", "adapt",
        "q_learning", "--seed", "3"]  # fmt: skip


def _compare(tmp_path: Path, name: str, *extra: str) -> dict:
    out = tmp_path / f"{name}.json"
    env = {**os.environ, "RAY_ADDRESS": "", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot", *ARGS, "--json", str(out), *extra],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(out.read_text())
    doc.pop("seconds", None)
    for t in doc["tasks"]:
        t.pop("seconds", None)
    return doc


def test_compare_on_a_local_ray_cluster_equals_the_serial_run(tmp_path):
    serial = _compare(tmp_path, "serial", "--jobs", "1")
    on_ray = _compare(tmp_path, "ray", "--cluster", "ray")
    assert on_ray["tasks"] == serial["tasks"]
    assert on_ray["summary"] == serial["summary"]


def test_an_unreachable_cluster_is_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot", *ARGS, "--cluster", "ray://127.0.0.1:1"],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "ray://127.0.0.1:1" in lines[0], proc.stderr[-2000:]
