"""Issue 8 §7 for the board: every failure of ``perturb-robot hardware selftest`` is one line on
stderr and exit status 2, and its ``--json`` report is written on failure too, naming the stage
that failed (open, handshake, lights, ping, buttons) and why.

Each row runs the real command line in a subprocess against a real port: a device that does not
exist, a URL nobody answers, and the board emulator (on a pty, in this process) with a fault
injected — muted from the start, muted for 5 s at the first button prompt, unplugged at it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from perturb_robot.hardware.emulator import Emulator

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 60  # per row; the slowest (a mute from the start) waits out the 3 s handshake


@dataclass(frozen=True)
class Row:
    name: str
    port: str | None  # None: the emulator's pty
    fault: str | None = None  # "mute" or "unplug"
    when: str = "start"  # "start" (before the command runs) or "prompt" (at its first prompt)
    stage: str | None = None  # the stage the report must name; None: refused before any
    args: tuple[str, ...] = ()
    names: str | None = None  # the bad value the line must name (default: the port)


ROWS = [
    Row("no such device", "/dev/nope", stage="open"),
    Row("unknown URL scheme", "nope://board", stage="open"),
    Row("nobody listening", "socket://127.0.0.1:9", stage="open"),
    Row("board mute from the start", None, "mute", "start", stage="handshake"),
    Row("board mute for 5 s mid-test", None, "mute", "prompt", stage="buttons"),
    Row("unplugged mid-test", None, "unplug", "prompt", stage="buttons"),
    Row("button timeout nan", "/dev/nope", args=("--button-timeout", "nan"), names="nan"),
    Row("button timeout negative", "/dev/nope", args=("--button-timeout", "-1"), names="-1"),
]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _run(row: Row, port: str, report: Path, emulator: Emulator | None):
    """Run the command; inject the row's fault; return (status, stdout, stderr)."""
    argv = [sys.executable, "-m", "perturb_robot", "hardware", "selftest", "--port", port]
    argv += ["--button-timeout", "20", *row.args, "--json", str(report)]
    if emulator is not None and row.when == "start" and row.fault == "mute":
        emulator.mute()
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT
    )
    out: list[str] = []
    assert proc.stdout is not None
    for line in proc.stdout:  # the fault goes in at the first button prompt
        out.append(line)
        if emulator is not None and row.when == "prompt" and line.startswith("press the "):
            if row.fault == "mute":
                emulator.mute()
                threading.Timer(5.0, emulator.unmute).start()
            else:
                emulator.unplug()
            break
    rest, err = proc.communicate(timeout=TIMEOUT_S)
    return proc.returncode, "".join(out) + rest, err


@pytest.mark.parametrize("row", ROWS, ids=[r.name for r in ROWS])
def test_selftest_failure_is_one_line_exit_2_and_a_report(row: Row, tmp_path: Path) -> None:
    report = tmp_path / "selftest.json"
    emulator = Emulator().start() if row.port is None else None
    try:
        port = emulator.url if emulator is not None else row.port
        assert port is not None
        started = time.monotonic()
        status, out, err = _run(row, port, report, emulator)
        took = time.monotonic() - started
    finally:
        if emulator is not None:
            emulator.stop()
    assert status == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err  # one line, no traceback
    line = lines[0]
    assert line.startswith("perturb-robot hardware selftest: error: ") and "Traceback" not in err
    assert (row.names or port) in line, line
    assert "expected" in line, line  # and what would be valid
    if row.stage is None:  # refused before the test began: nothing written
        assert not report.exists()
        return
    assert f"stage {row.stage}" in line, line
    doc = json.loads(report.read_text())
    assert doc["ok"] is False and doc["url"] == port
    assert doc["failed"]["stage"] == row.stage and doc["failed"]["error"] in line
    assert row.stage not in doc["stages"]  # the stages before it passed, it did not
    if row.when == "prompt":
        assert doc["stages"] == ["open", "handshake", "lights", "ping"]
        assert doc["handshake"]["protocol"] == 2 and doc["handshake"]["boot_id"]
        assert took < 5.0 + 10  # the drop was noticed, not waited out per button
