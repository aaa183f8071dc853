"""``perturb-robot --help`` (and each command's ``--help``) stays instant: it loads none of the
heavy layers. Checked by what gets imported, not by a clock (speed goals are benchmarks)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numba", "numpy", "scipy", "matplotlib", "mujoco", "dm_control", "serial", "pocketsphinx",
         "starlette", "uvicorn", "pettingzoo", "gymnasium")  # fmt: skip
COMMANDS = ["", "train", "compare", "reproduce", "bench", "session", "sweep-comm", "study",
            "demo", "serve", "hear", "hardware", "analyze"]  # fmt: skip

PROBE = """
import json, sys
from perturb_robot.cli import main
try:
    main(sys.argv[1:] + ["--help"])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in {heavy})), file=sys.stderr)
"""


@pytest.mark.parametrize("command", COMMANDS)
def test_help_loads_no_heavy_layer(command):
    code = PROBE.replace("{heavy}", repr(set(HEAVY)))
    argv = [sys.executable, "-c", code, *([command] if command else [])]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert "usage:" in out.stdout
    loaded = json.loads(out.stderr.strip().splitlines()[-1])
    assert loaded == [], f"--help of {command or 'perturb-robot'} imported {loaded}"
