"""``compare --cluster ray`` through the real command line against a real local Ray cluster
(``ray start --head``): the result equals the serial run's, number for number; with no cluster
to reach, one line and exit 2 before any work."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["compare", "--domain", "fire", "--tasks", "7,3", "--runs", "2", "--episodes", "200",
        "--train-episodes", "3000", "--eval-episodes", "10", "--algorithms", "adapt",
        "q_learning", "--seed", "3"]  # fmt: skip
RAY = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))


def _env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = str(ROOT)
    # This test's cluster only, under a short path (Ray's socket paths must fit 107 bytes).
    env["RAY_TMPDIR"] = _short_dir(tmp_path)
    # ... with its own token, where Ray authenticates by token (2.61 does by default)
    token = Path(env["RAY_TMPDIR"]) / "auth_token"
    if not token.exists():
        token.write_text(secrets.token_hex(32))
    env["RAY_AUTH_TOKEN_PATH"] = str(token)
    return env


_SHORT: dict[Path, str] = {}


def _short_dir(tmp_path: Path) -> str:
    if tmp_path not in _SHORT:
        _SHORT[tmp_path] = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
    return _SHORT[tmp_path]


def _compare(tmp_path: Path, name: str, *extra: str, env: dict | None = None) -> dict:
    out = tmp_path / f"{name}.json"
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot", *ARGS, "--json", str(out), *extra],
        cwd=ROOT, env=env or _env(tmp_path), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(out.read_text())
    doc.pop("seconds", None)
    for t in doc["tasks"]:
        t.pop("seconds", None)
    return doc


@pytest.fixture
def ray_head(tmp_path, one_ray_at_a_time):
    env = _env(tmp_path)
    start = [RAY, "start", "--head", "--num-cpus", "2", "--include-dashboard", "false",
             "--disable-usage-stats", "--node-ip-address", "127.0.0.1"]  # fmt: skip
    proc = subprocess.run(start, env=env, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.fail(f"ray start failed: {proc.stderr[-2000:]}")
    yield
    subprocess.run([RAY, "stop", "--force"], env=env, capture_output=True, timeout=120)
    shutil.rmtree(env["RAY_TMPDIR"], ignore_errors=True)


def test_compare_on_a_local_ray_cluster_equals_the_serial_run(tmp_path, ray_head):
    serial = _compare(tmp_path, "serial", "--jobs", "1")
    on_ray = _compare(tmp_path, "ray", "--cluster", "ray")
    assert on_ray["tasks"] == serial["tasks"]
    assert on_ray["summary"] == serial["summary"]
    if _token_auth():  # another machine's token is refused in one line, before any work
        other = tmp_path / "other_token"
        other.write_text(secrets.token_hex(32))
        env = {**_env(tmp_path), "RAY_AUTH_TOKEN_PATH": str(other)}
        proc = subprocess.run(
            [sys.executable, "-m", "perturb_robot", *ARGS, "--cluster", "ray"],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        lines = [x for x in proc.stderr.splitlines() if x.strip()]
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert "refused this machine's Ray token" in lines[0]


def _token_auth() -> bool:
    import ray.exceptions

    return hasattr(ray.exceptions, "AuthenticationError")


def test_no_cluster_to_reach_is_one_line_before_any_work(tmp_path, one_ray_at_a_time):
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot", *ARGS, "--cluster", "ray"],
        cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "cluster 'ray'" in lines[0], proc.stderr[-2000:]
    assert "training" not in proc.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["sweep-comm", "--tasks", "2,9", "--runs", "1", "--episodes", "10"],
        ["study", "--participants", "1", "--quick"],
    ],
)
def test_sweep_and_study_with_no_cluster_to_reach_exit_2_before_any_work(
    tmp_path, argv, one_ray_at_a_time
):
    if argv[0] == "study":
        argv = [*argv, "--out", str(tmp_path / "logs")]
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot", *argv, "--cluster", "ray"],
        cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "cluster 'ray'" in lines[0], proc.stderr[-2000:]
    assert not (tmp_path / "logs").exists() or not list((tmp_path / "logs").iterdir())
