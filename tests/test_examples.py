"""The three examples run as a user would run them (a subprocess, small step counts)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(script: str, *args: str, tmp_path: Path) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}  # fmt: skip
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_random_pettingzoo_agents_on_the_fire_task(tmp_path):
    text = _run("pettingzoo_random_fire.py", "--episodes", "3", tmp_path=tmp_path)
    lines = [ln for ln in text.splitlines() if ln.startswith("episode")]
    assert len(lines) == 3
    for ln in lines:
        m = re.search(r"return (-?\d+) in (\d+) env steps \((\d+) MDP steps\)", ln)
        assert m and int(m[1]) <= -10 * int(m[3]) and int(m[2]) == int(m[3])
    talk = _run("pettingzoo_random_fire.py", "--episodes", "2", "--communication",
                tmp_path=tmp_path)  # fmt: skip
    for ln in talk.splitlines():
        m = re.search(r"in (\d+) env steps \((\d+) MDP steps\)", ln)
        assert m and int(m[1]) >= 2 * int(m[2])  # an opening and a reply per MDP step


def test_q_learning_on_the_gymnasium_env_beats_a_random_robot(tmp_path):
    text = _run("gymnasium_q_learning.py", "--episodes", "500", tmp_path=tmp_path)
    m = re.search(r"learned (-?[\d.]+), random robot (-?[\d.]+)", text)
    assert m, text
    assert float(m[1]) > float(m[2])  # everything is seeded: this is a fixed outcome


def test_stepping_the_dm_control_table(tmp_path):
    text = _run("dm_control_table.py", "--steps", "2", "--still", "still.png", tmp_path=tmp_path)
    steps = [ln for ln in text.splitlines() if ln.startswith("both on")]
    assert len(steps) == 2
    for ln in steps:
        fires, lights = re.search(r"fires \[([\d ]+)\] lights \[([\d ]+)\]", ln).groups()
        shown = [x if 1 <= x <= 3 else 0 for x in map(int, fires.split())]
        assert list(map(int, lights.split())) == shown
        assert "['robot'," in ln and "['human'," in ln
    assert (tmp_path / "still.png").stat().st_size > 1000
