"""``perturb-robot --help`` (and each command's ``--help``) stays instant: it loads none of the
heavy layers. Checked by what gets imported, not by a clock (speed goals are benchmarks)."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numba", "numpy", "scipy", "matplotlib", "mujoco", "dm_control", "serial", "pocketsphinx",
         "starlette", "uvicorn", "pettingzoo", "gymnasium", "ray")  # fmt: skip
COMMANDS = ["", "train", "compare", "reproduce", "bench", "session", "sweep-comm", "study",
            "demo", "serve", "hear", "hardware", "analyze"]  # fmt: skip

# One interpreter per command (a fresh sys.modules each), all started from one test.
PROBE = """
import contextlib, io, json, sys
from perturb_robot.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        main(sys.argv[1:] + ["--help"])
    except SystemExit:
        pass
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {heavy})
print(json.dumps({"usage": "usage:" in out.getvalue(), "heavy": heavy}))
"""


def test_help_loads_no_heavy_layer():
    code = PROBE.replace("{heavy}", repr(set(HEAVY)))
    procs = {
        c: subprocess.Popen(
            [sys.executable, "-c", code, *([c] if c else [])], stdout=subprocess.PIPE, text=True
        )
        for c in COMMANDS
    }
    problems = []
    for command, proc in procs.items():
        out, _ = proc.communicate(timeout=120)
        doc = json.loads(out.strip().splitlines()[-1])
        name = command or "perturb-robot"
        if not doc["usage"]:
            problems.append(f"{name} --help printed no usage")
        if doc["heavy"]:
            problems.append(f"{name} --help imported {doc['heavy']}")
    assert not problems, "\n".join(problems)
