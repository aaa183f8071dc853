"""Study data you can trust (issue 8): the real command line, run on each way a user can lose,
overwrite or corrupt a record, must refuse with exit status 2 and ONE line on stderr naming the
bad value, leave no temporary file behind and change no byte of any log or input.

The table is :data:`ROWS`; :func:`check_cli_row` runs one row in a fresh folder. Other modules
add their own rows the same way::

    from test_integrity import CliRow, check_cli_row

    ROWS = [CliRow("my-row", "what the user does", ("session", ...), names=("bad value",))]

    @pytest.mark.parametrize("row", ROWS, ids=lambda r: r.id)
    def test_row(row, tmp_path):
        check_cli_row(row, tmp_path)

``PERTURB_ROBOT_TREE=/path/to/another/checkout`` runs the rows against that tree's code instead
(how each row was seen to fail on the tree before issue 8).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import wave
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perturb_robot.errors import PerturbRobotError
from perturb_robot.outputs import (
    OutputPathError,
    check_output,
    protected_kind,
    write_atomic,
    write_json,
)

ROOT = Path(__file__).resolve().parents[1]
TREE = Path(os.environ.get("PERTURB_ROBOT_TREE", ROOT))
TEMP_NAME = re.compile(r"(\.part|\.tmp|~)$|^tmp")


# --- the harness ----------------------------------------------------------------------------


@dataclass(frozen=True)
class CliRow:
    """One row of the table: what a user does, and what must come of it."""

    id: str  # a short test id
    what: str  # the row as a user does it
    argv: Sequence[str]  # after ``python -m perturb_robot``, run inside the row's folder
    names: Sequence[str] = ()  # what the one stderr line must contain (the bad value, ...)
    setup: Callable[[Path, Any], None] | None = None  # (folder, context): build the files
    status: int = 2
    creates: Sequence[str] = ()  # globs of files the command may create (a success row)
    may_change: Sequence[str] = ()  # globs of earlier files it may replace
    stdin: str = ""
    timeout: float = 60.0
    env: dict[str, str] = field(default_factory=dict)
    after: Callable[[Path], None] | None = None  # further checks on the folder afterwards


def cli_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a subprocess that runs this tree's (or ``$PERTURB_ROBOT_TREE``'s)
    code."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(TREE), env.get("PYTHONPATH")) if p)
    env.update(extra or {})
    return env


def run_cli(
    argv: Sequence[str], cwd: Path, *, stdin: str = "", timeout: float = 60.0, env=None
) -> subprocess.CompletedProcess:
    """``python -m perturb_robot ARGV`` in ``cwd``, output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "perturb_robot", *argv],
        cwd=cwd,
        input=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=cli_env(env),
    )


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file under ``folder`` (a link: where it points)."""
    out = {}
    for dirpath, _dirs, files in os.walk(folder):
        for name in files:
            p = Path(dirpath, name)
            rel = str(p.relative_to(folder))
            if p.is_symlink():
                out[rel] = "link -> " + os.readlink(p)
            elif p.is_file():
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _matches(rel: str, globs: Sequence[str]) -> bool:
    return any(fnmatch(rel, g) for g in globs)


def check_cli_row(row: CliRow, folder: Path, context: Any = None) -> subprocess.CompletedProcess:
    """Run ``row`` in ``folder`` and assert its status, its one-line message, no temporary file
    left and every earlier file byte for byte as it was."""
    if row.setup is not None:
        row.setup(folder, context)
    before = snapshot(folder)
    proc = run_cli(row.argv, folder, stdin=row.stdin, timeout=row.timeout, env=row.env)
    err = proc.stderr
    assert proc.returncode == row.status, f"exit {proc.returncode}, stderr:\n{err[-3000:]}"
    assert "Traceback" not in err, err[-3000:]
    if row.status != 0:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err[-3000:]}"
        for text in row.names:
            assert text in lines[0], f"{text!r} not named in: {lines[0]}"
    after = snapshot(folder)
    for rel, digest in before.items():
        if not _matches(rel, row.may_change):
            assert after.get(rel) == digest, f"{rel} was changed or removed"
    for rel in sorted(set(after) - set(before)):
        assert not TEMP_NAME.search(Path(rel).name), f"a temporary file was left: {rel}"
        assert _matches(rel, row.creates), f"{rel} was created"
    if row.after is not None:
        row.after(folder)
    return proc


# --- the files the rows act on ----------------------------------------------------------------


@dataclass
class Seeds:
    """Real files built once: participants' logs with their robot checkpoints, a library."""

    logs: Path
    library: Path


def _build_seeds(root: Path) -> Seeds:
    from perturb_robot.domains import make_task
    from perturb_robot.learning import QLibrary
    from perturb_robot.team.colearning import CoLearningConfig
    from perturb_robot.team.partners import make_partner
    from perturb_robot.team.session import SimulatedIO, run_session

    logs = root / "logs"
    logs.mkdir()
    conditions = ("perturbation-adapt", "procedural-q", "perturbation-q")
    for i, condition in enumerate(conditions):
        cfg = CoLearningConfig(
            condition=condition,
            offline_episodes=200,
            round_episodes=0,
            decision_episodes=5,
            horizon_rounds=5,
            test_tasks=((0, 0),),
        )
        io = SimulatedIO(make_partner("rational"), seed=i)
        run_session(f"P{i}", condition, io, logs / f"P{i}.jsonl", cfg=cfg, seed=i, practice=False)
    tasks = [make_task("fire", k) for k in ((0, 0), (5, 5))]
    t = tasks[0]
    lib = QLibrary(
        "fire",
        tasks,
        np.zeros((2, t.n_states, t.n_joint)),
        np.zeros((2, t.n_states, t.n_actions)),
        {"episodes": 1, "seed": 0},
    )
    return Seeds(logs, lib.save(root / "lib.npz"))


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> Seeds:
    return _build_seeds(tmp_path_factory.mktemp("seeds"))


def with_logs(folder: Path, seeds: Seeds) -> None:
    """Copy the participants' logs (and checkpoints) into ``folder/logs``."""
    shutil.copytree(seeds.logs, folder / "logs")


def with_library(folder: Path, seeds: Seeds, name: str = "lib.npz") -> Path:
    return Path(shutil.copy(seeds.library, folder / name))


def rewrite_member(path: Path, member: str, data: bytes) -> None:
    """Replace one member of a zip archive (a ``.npz``), keeping the others."""
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members[member] = data
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in members.items():
            zf.writestr(name, blob)


def npy_bytes_declaring(shape: tuple[int, ...], dtype: str = "<f8", data: bytes = b"") -> bytes:
    """A ``.npy`` member whose header declares ``shape`` but holds only ``data``."""
    import io

    fh = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        fh, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return fh.getvalue() + data


def _npy(a: np.ndarray) -> bytes:
    import io

    fh = io.BytesIO()
    np.lib.format.write_array(fh, a)
    return fh.getvalue()


def write_wav(path: Path, seconds: float = 0.3, rate: int = 16000) -> Path:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(b"\0\0" * int(seconds * rate))
    return path


def _setup(*steps: Callable[[Path, Seeds], Any]) -> Callable[[Path, Seeds], None]:
    def run(folder: Path, seeds: Seeds) -> None:
        for step in steps:
            step(folder, seeds)

    return run


def _file(name: str, text: str = "x\n") -> Callable[[Path, Seeds], None]:
    return lambda folder, seeds: (folder / name).write_text(text)


def _dir(name: str) -> Callable[[Path, Seeds], None]:
    return lambda folder, seeds: (folder / name).mkdir()


def _copy_of(src: str, dst: str) -> Callable[[Path, Seeds], None]:
    return lambda folder, seeds: shutil.copy(folder / src, folder / dst)


def _huge_library(folder: Path, seeds: Seeds) -> None:
    path = with_library(folder, seeds, "huge.npz")
    rewrite_member(path, "Q.npy", npy_bytes_declaring((10**14,), data=b"\0" * 64))


def _float32_local_library(folder: Path, seeds: Seeds) -> None:
    path = with_library(folder, seeds, "f32.npz")
    with np.load(path) as d:
        local = d["Q_local"].astype(np.float32)
    rewrite_member(path, "Q_local.npy", _npy(local))


def _planted_link(folder: Path, seeds: Seeds) -> None:
    (folder / "out.json.part").symlink_to("logs/P1.jsonl")


def _fresh_json(folder: Path) -> None:
    """The result is a new file of its own, not written through the planted link."""
    out = folder / "out.json"
    assert out.is_file() and not out.is_symlink() and out.read_text().startswith("{")


def _holds_an_analysis(path: Path) -> None:
    assert "conditions" in json.loads(path.read_text())


SMALL_COMPARE = ("--tasks", "1,9", "--runs", "1", "--episodes", "10", "--eval-episodes", "1")
SMALL_COMPARE += ("--algorithms", "adapt", "--jobs", "1")
SESSION = ("session", "--condition", "perturbation-adapt", "--partner", "rational", "--quick")

ROWS = [
    CliRow(
        "analyze-json-before-glob",
        "analyze --json logs/*.jsonl (the flag before a shell glob)",
        ("analyze", "--json", "logs/P0.jsonl", "logs/P1.jsonl", "logs/P2.jsonl"),
        names=("'logs/P0.jsonl'", "session log", "after the logs"),
        setup=with_logs,
    ),
    CliRow(
        "analyze-json-onto-log",
        "analyze logs --json logs/P1.jsonl",
        ("analyze", "logs", "--json", "logs/P1.jsonl"),
        names=("'logs/P1.jsonl'",),
        setup=with_logs,
    ),
    CliRow(
        "analyze-json-onto-renamed-log",
        "--json onto a copy of a log under another name (recognised by content)",
        ("analyze", "logs", "--json", "notes.txt"),
        names=("'notes.txt'", "session log of participant 'P1'"),
        setup=_setup(with_logs, _copy_of("logs/P1.jsonl", "notes.txt")),
    ),
    CliRow(
        "analyze-plot-onto-checkpoint",
        "--plot onto a robot checkpoint named like a figure (recognised by content)",
        ("analyze", "logs", "--plot", "fig.png"),
        names=("'fig.png'", "robot checkpoint"),
        setup=_setup(with_logs, _copy_of("logs/P1.jsonl.robot.npz", "fig.png")),
    ),
    CliRow(
        "train-out-onto-checkpoint",
        "train --out onto a robot checkpoint (recognised by content)",
        ("train", "--out", "ck.npz", "--tasks", "0,0", "--episodes", "10"),
        names=("'ck.npz'", "robot checkpoint"),
        setup=_setup(with_logs, _copy_of("logs/P0.jsonl.robot.npz", "ck.npz")),
    ),
    CliRow(
        "json-and-plot-one-file",
        "--json and --plot naming one file",
        ("analyze", "logs", "--json", "out.png", "--plot", "out.png"),
        names=("'out.png'", "--json"),
        setup=with_logs,
    ),
    CliRow(
        "json-trailing-slash",
        "analyze --json out/ (a folder that does not exist yet)",
        ("analyze", "logs", "--json", "out/"),
        names=("--json 'out/'", "a folder"),
        setup=with_logs,
    ),
    CliRow(
        "plot-unknown-format",
        "--plot with a suffix matplotlib cannot write (refused before the work)",
        ("analyze", "logs", "--plot", "fig.xyz"),
        names=("'fig.xyz'", "'xyz'"),
        setup=with_logs,
    ),
    CliRow(
        "planted-temp-link",
        "a symlink planted at the old temporary name out.json.part, pointing at a log",
        ("analyze", "logs", "--json", "out.json"),
        setup=_setup(with_logs, _planted_link),
        status=0,
        creates=("out.json",),
        after=_fresh_json,
    ),
    CliRow(
        "train-out-proc",
        "train --out /proc/x.npz",
        ("train", "--out", "/proc/x.npz", "--tasks", "0,0", "--episodes", "10"),
        names=("'/proc/x.npz'", "pseudo file system"),
    ),
    CliRow(
        "train-json-folder",
        "train --json onto a folder",
        ("train", "--out", "lib.npz", "--json", "d", "--tasks", "0,0", "--episodes", "10"),
        names=("--json 'd'", "folder"),
        setup=_dir("d"),
    ),
    CliRow(
        "train-out-empty",
        'train --out ""',
        ("train", "--out", "", "--tasks", "0,0", "--episodes", "10"),
        names=("--out ''",),
    ),
    CliRow(
        "bench-json-under-a-file",
        "--json inside a path whose folder is a file",
        ("bench", "--only", "adapt_fire_2000", "--repeats", "1", "--no-compile", "--json", "f/b"),
        names=("'f/b'", "is a file"),
        setup=_file("f"),
    ),
    CliRow(
        "session-log-dir-file",
        "session --log-dir naming a file",
        (*SESSION, "--participant", "P9", "--log-dir", "f"),
        names=("--log-dir 'f'", "not a folder"),
        setup=_file("f"),
    ),
    CliRow(
        "session-json-onto-its-log",
        "session --resume --json onto the participant's own log",
        (
            *SESSION,
            "--participant",
            "P0",
            "--log-dir",
            "logs",
            "--resume",
            "--json",
            "logs/P0.jsonl",
        ),
        names=("'logs/P0.jsonl'",),
        setup=with_logs,
    ),
    CliRow(
        "study-out-file",
        "study --out naming a file",
        ("study", "--out", "f", "--participants", "1", "--quick", "--jobs", "1"),
        names=("--out 'f'",),
        setup=_file("f"),
    ),
    CliRow(
        "train-episodes-1e10",
        "train --episodes 10000000000",
        ("train", "--out", "lib.npz", "--tasks", "0,0", "--episodes", "10000000000"),
        names=("episodes=10000000000", "GB of memory", "this machine has"),
    ),
    CliRow(
        "library-header-1e14-floats",
        "a library whose Q header declares 1e14 floats",
        ("compare", "--library", "huge.npz", *SMALL_COMPARE),
        names=("huge.npz", "100000000000000", "TB of memory"),
        setup=_huge_library,
    ),
    CliRow(
        "library-q-local-float32",
        "a library whose Q_local is float32",
        ("compare", "--library", "f32.npz", *SMALL_COMPARE),
        names=("f32.npz", "Q_local", "float32"),
        setup=_float32_local_library,
    ),
    CliRow(
        "compare-json-onto-its-library",
        "compare --library lib.npz --json lib.npz",
        ("compare", "--library", "lib.npz", "--json", "lib.npz", *SMALL_COMPARE),
        names=("'lib.npz'", "input"),
        setup=lambda folder, seeds: with_library(folder, seeds),
    ),
    CliRow(
        "hear-json-onto-its-wav",
        "hear a.wav --json a.wav",
        ("hear", "a.wav", "--json", "a.wav"),
        names=("'a.wav'", "input"),
        setup=lambda folder, seeds: write_wav(folder / "a.wav"),
    ),
    CliRow(
        "hear-json-before-files",
        "hear --json a.wav b.wav (the flag swallows the first WAV)",
        ("hear", "--json", "a.wav", "b.wav"),
        names=("--json 'a.wav'", "not a JSON file"),
        setup=lambda folder, seeds: [write_wav(folder / n) for n in ("a.wav", "b.wav")],
    ),
    CliRow(
        "train-out-onto-foreign-npz",
        "train --out onto a user's own .npz data",
        ("train", "--out", "data.npz", "--tasks", "0,0", "--episodes", "10"),
        names=("--out 'data.npz'", "not a Q library"),
        setup=lambda folder, seeds: np.savez(folder / "data.npz", x=np.arange(3)),
    ),
    CliRow(
        "analyze-json-onto-notes",
        "analyze --json onto a text file that is no earlier result",
        ("analyze", "logs", "--json", "notes.md"),
        names=("--json 'notes.md'", "not a JSON file"),
        setup=_setup(with_logs, _file("notes.md", "# my notes\n")),
    ),
    CliRow(
        "analyze-json-replaces-an-old-result",
        "analyze --json onto an earlier JSON result (allowed: replaced)",
        ("analyze", "logs", "--json", "old.json"),
        setup=_setup(with_logs, _file("old.json", '{"old": true}\n')),
        status=0,
        may_change=("old.json",),
        after=lambda folder: _holds_an_analysis(folder / "old.json"),
    ),
    CliRow(
        "selftest-json-folder",
        "hardware selftest --json onto a folder",
        ("hardware", "selftest", "--port", "socket://127.0.0.1:9", "--no-buttons", "--json", "d"),
        names=("--json 'd'", "folder"),
        setup=_dir("d"),
    ),
]


@pytest.mark.parametrize("row", ROWS, ids=lambda r: r.id)
def test_row(row: CliRow, tmp_path: Path, seeds: Seeds) -> None:
    check_cli_row(row, tmp_path, seeds)


# --- disk full ------------------------------------------------------------------------------


@pytest.fixture
def full_folder(tmp_path):
    """``tmp_path/full``: a 64 kB tmpfs filled to the last byte (root and mount(8) needed)."""
    full = tmp_path / "full"
    full.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tiny tmpfs")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(full)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        fd = os.open(full / "filler", os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            while os.write(fd, b"\0" * 4096):
                pass
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
        finally:
            os.close(fd)
        yield full
    finally:
        subprocess.run(["umount", str(full)], check=True)


def test_disk_full_is_one_line_and_leaves_no_temp_file(full_folder, seeds):
    folder = full_folder.parent
    row = CliRow(
        "disk-full",
        "analyze --json into a full disk",
        ("analyze", "logs", "--json", "full/a.json"),
        names=("full/a.json", "No space left on device"),
        setup=with_logs,
    )
    check_cli_row(row, folder, seeds)
    assert sorted(p.name for p in full_folder.iterdir()) == ["filler"]


# --- the writer itself (in-process) ---------------------------------------------------------


def test_write_atomic_cleans_up_on_enospc(tmp_path):
    target = tmp_path / "r.json"
    target.write_text("old")

    def writer(fh):
        fh.write(b"partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputPathError, match=r"r\.json: No space left on device") as info:
        write_atomic(target, writer)
    assert info.value.__cause__ is None and info.value.__suppress_context__
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_write_atomic_mode_0644_whatever_the_umask(tmp_path):
    old = os.umask(0o077)
    try:
        path = write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert path.read_text() == '{\n "x": 1\n}\n'


def test_write_atomic_never_replaces_a_log(tmp_path, seeds):
    log = Path(shutil.copy(seeds.logs / "P0.jsonl", tmp_path / "P0.jsonl"))
    data = log.read_bytes()
    with pytest.raises(OutputPathError, match="session log of participant 'P0'"):
        write_json(log, {})
    assert log.read_bytes() == data


def test_protected_kind_recognises_logs_and_checkpoints_by_content(tmp_path, seeds):
    assert "P2" in protected_kind(seeds.logs / "P2.jsonl")
    assert "checkpoint" in protected_kind(seeds.logs / "P2.jsonl.robot.npz")
    half = tmp_path / "half.log"
    half.write_bytes((seeds.logs / "P2.jsonl").read_bytes()[:60])  # killed mid-header
    assert "half-written" in protected_kind(half)
    (tmp_path / "empty.jsonl").write_bytes(b"")
    assert protected_kind(tmp_path / "empty.jsonl") == "an empty session log"
    for name, blob in (("r.json", b'{"kind": "header"}'), ("x.npz", b"PK\3\4junk"), ("e", b"")):
        (tmp_path / name).write_bytes(blob)
        assert protected_kind(tmp_path / name) is None, name
    assert protected_kind(seeds.library) is None  # a library is an earlier output: replaceable


def test_check_output_through_links_and_hard_links(tmp_path, seeds):
    log = Path(shutil.copy(seeds.logs / "P0.jsonl", tmp_path / "P0.jsonl"))
    (tmp_path / "soft").symlink_to(log)
    os.link(log, tmp_path / "hard")
    for name in ("soft", "hard"):
        with pytest.raises(OutputPathError, match="session log"):
            check_output(tmp_path / name)
    wav = write_wav(tmp_path / "a.wav")
    os.link(wav, tmp_path / "b.wav")
    with pytest.raises(OutputPathError, match="input"):
        check_output(tmp_path / "b.wav", inputs=[wav])
    assert check_output(tmp_path / "new" / "deeper" / "r.json") == tmp_path / "new/deeper/r.json"


def test_an_existing_file_is_replaced_only_by_an_output_of_its_kind(tmp_path, seeds):
    samples = {
        "r.json": (b" [1, 2]", "json"),
        "f.png": (b"\x89PNG\r\n\x1a\nrest", "figure"),
        "f.pdf": (b"%PDF-1.4", "figure"),
        "lib.npz": (seeds.library.read_bytes(), "library"),
        "v.mp4": (b"\0\0\0\x20ftypisom", "video"),
        "empty": (b"", "json"),
    }
    for name, (blob, kind) in samples.items():
        (tmp_path / name).write_bytes(blob)
        check_output(tmp_path / name, kind=kind)  # an earlier output: may be replaced
        others = [k for k in ("json", "figure", "library", "video") if k != kind]
        for other in others if blob else ():
            with pytest.raises(OutputPathError, match="exists and is not"):
                check_output(tmp_path / name, kind=other)


def test_output_errors_are_project_errors():
    assert issubclass(OutputPathError, PerturbRobotError)
