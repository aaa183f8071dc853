"""The one home for writing results: check an output path before the work, then write atomically.

:func:`check_output` refuses, with one line, an output that would destroy data or cannot be
written: any input of the same command, a participant's session log or a robot checkpoint
(recognised by their content, not their names), a directory, the empty string, a pseudo file
system (``/proc``, ``/sys``, ``/dev``) or a folder that cannot be created or written. Earlier
results (an old JSON file, a figure) may be replaced. :func:`write_atomic` writes next to the
target through a temporary file created exclusively (never through a planted symlink), fsyncs
it, renames it over the target and removes it on any failure, so a target is either the old file
or the new one. Every failure is an :class:`OutputPathError` naming the path and the reason.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import stat
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

from perturb_robot.errors import PerturbRobotError

__all__ = [
    "OutputPathError",
    "check_output",
    "check_output_dir",
    "check_outputs",
    "protected_kind",
    "write_atomic",
    "write_json",
]

#: File systems that hold no files of ours (kernel views, devices).
PSEUDO_FS = frozenset(
    "proc sysfs devtmpfs devpts cgroup cgroup2 debugfs securityfs tracefs configfs bpf pstore "
    "efivarfs fusectl mqueue hugetlbfs binfmt_misc autofs rpc_pipefs nsfs".split()
)
PSEUDO_PREFIXES = ("/proc", "/sys", "/dev")  # used when the mount table cannot be read
#: A robot checkpoint (``<id>.jsonl.robot.npz``, perturb_robot.team.session) is a zip holding
#: these arrays; a participant log's line 1 is the ``"header"`` record (perturb_robot.team.log).
CHECKPOINT_MEMBERS = frozenset({"Qs.npy", "Qrs.npy"})
CHECKPOINT_SUFFIX = ".robot.npz"
_HEADER_START = re.compile(rb'^\s*\{\s*"schema"\s*:\s*\d+\s*,\s*"kind"\s*:\s*"header"')
_SNIFF_BYTES = 1 << 16


class OutputPathError(PerturbRobotError):
    """An output path that would destroy data or cannot be written, or a failed write."""


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


# --- what a file is -------------------------------------------------------------------------


def _header_of(head: bytes) -> dict | None:
    """The session-log header record that ``head`` (a file's first bytes) starts with, if any."""
    first = head.split(b"\n", 1)[0]
    try:
        rec = json.loads(first)
    except (ValueError, RecursionError):
        return {} if _HEADER_START.match(first) else None  # a half-written header line
    if isinstance(rec, dict) and rec.get("kind") == "header" and "schema" in rec:
        return rec
    return None


def protected_kind(path: str | os.PathLike) -> str | None:
    """What ``path`` holds if it is a participant's data (a session log, a robot checkpoint, a
    study station's registry), read from its content; None for anything else (or no file)."""
    p = Path(path)
    try:
        if not p.is_file():
            return None
        with open(p, "rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError:
        return None
    if head.startswith(b"PK"):
        try:
            with zipfile.ZipFile(p) as zf:
                names = set(zf.namelist())
        except (zipfile.BadZipFile, OSError, ValueError):
            names = set()
        if CHECKPOINT_MEMBERS <= names:
            return "a robot checkpoint (arrays Qs, Qrs of a session)"
        return "a robot checkpoint" if p.name.endswith(CHECKPOINT_SUFFIX) else None
    header = _header_of(head)
    if header is not None:
        who = header.get("participant")
        cond = header.get("condition")
        detail = f" of participant {who!r}" if who else ""
        detail += f" ({cond})" if cond and who else ""
        return f"a session log{detail}" if header else "a session log (its header half-written)"
    if not head and p.suffix == ".jsonl":
        return "an empty session log"
    if _is_station_registry(head):
        return "a study station's registry (its participants and their links)"
    return None


def _is_station_registry(head: bytes) -> bool:
    """The ``station.json`` of ``perturb-robot serve``: participants with their link secrets."""
    if not head.lstrip().startswith(b"{") or b'"participants"' not in head:
        return False
    try:
        doc = json.loads(head)
    except (ValueError, RecursionError):
        return b'"secret"' in head  # longer than the sniffed bytes: judged by its keys
    rows = doc.get("participants") if isinstance(doc, dict) else None
    return isinstance(rows, list) and any(isinstance(r, dict) and "secret" in r for r in rows)


def _is_zip_with(path: Path, members: set[str]) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            return members <= set(zf.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return False


_IMAGE_MAGIC: tuple[bytes, ...]
_IMAGE_MAGIC = (b"\x89PNG", b"%PDF", b"<?xml", b"<svg", b"\xff\xd8\xff", b"%!PS", b"GIF8")
_IMAGE_MAGIC += (b"II*\0", b"MM\0*", b"\x1f\x8b")  # tiff, svgz
#: What an earlier output of each kind starts with: only such a file (or an empty one) is
#: replaced, so an option that swallowed an input's name (``--json a.wav b.wav``) refuses it.
OUTPUT_KINDS: dict[str, tuple[str, Callable[[bytes, Path], bool]]] = {
    "json": ("a JSON file", lambda h, p: h.lstrip()[:1] in (b"{", b"[")),
    "figure": (
        "a figure",
        lambda h, p: h.startswith(_IMAGE_MAGIC) or (h[:4] == b"RIFF" and h[8:12] == b"WEBP"),
    ),
    "library": ("a Q library", lambda h, p: _is_zip_with(p, {"Q.npy", "meta.npy"})),
    "network": ("a command network", lambda h, p: _is_zip_with(p, {"in_w.npy", "meta.npy"})),
    "video": ("a video", lambda h, p: h[4:8] == b"ftyp"),
    "text": ("a text file", lambda h, p: b"\0" not in h),
}


# --- checks ---------------------------------------------------------------------------------


def _mounts() -> list[tuple[str, str]] | None:
    try:
        with open("/proc/self/mounts", encoding="utf-8", errors="replace") as fh:
            rows = [line.split() for line in fh]
    except OSError:
        return None
    out = []
    for r in rows:
        if len(r) >= 3:
            out.append((r[1].replace("\\040", " "), r[2]))
    return out


def _pseudo_fs(path: Path) -> str | None:
    """The pseudo file system ``path`` (absolute, resolved) lies on, or None."""
    mounts = _mounts()
    if mounts:
        best, fstype = "", ""
        for point, kind in mounts:
            inside = str(path) == point or str(path).startswith(point.rstrip("/") + "/")
            if inside and len(point) >= len(best):
                best, fstype = point, kind
        return fstype if fstype in PSEUDO_FS else None
    for prefix in PSEUDO_PREFIXES:
        if str(path) == prefix or str(path).startswith(prefix + "/"):
            return prefix
    return None


def _same(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _check_creatable(target: Path, shown: str, what: str) -> None:
    """Refuse unless the folders above ``target`` exist as writable folders or can be made."""
    parent = target.parent
    while not parent.exists():
        if parent.is_symlink():  # a dangling link: creating folders through it goes astray
            raise OutputPathError(f"{what} {shown}: {parent} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise OutputPathError(
            f"{what} {shown}: {parent} is a file, not a folder; give a path inside a folder"
        )
    try:
        ro = bool(os.statvfs(parent).f_flag & os.ST_RDONLY)
    except OSError:
        ro = False
    if ro or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {shown}: the folder {parent} is not writable")


def _resolved(path: str | os.PathLike, what: str, noun: str = "file name") -> tuple[Path, str]:
    shown = repr(os.fspath(path)) if isinstance(path, str | os.PathLike) else repr(path)
    if not isinstance(path, str | os.PathLike) or os.fspath(path) == "":
        raise OutputPathError(f"{what} {shown}: an empty path; give a {noun}")
    text = os.fspath(path)
    if "\x00" in str(text):
        raise OutputPathError(f"{what} {shown}: a path with a NUL byte")
    p = Path(text).expanduser()
    try:
        resolved = p.resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise OutputPathError(f"{what} {shown}: cannot resolve the path ({exc})") from None
    fs = _pseudo_fs(resolved)
    if fs is not None:
        raise OutputPathError(
            f"{what} {shown}: {resolved} is on the {fs} pseudo file system, not a place for "
            "results; give a path in an ordinary folder"
        )
    return resolved, shown


def check_output(
    path: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike] = (),
    what: str = "--json",
    kind: str | None = None,
    hint: str = "",
) -> Path:
    """Refuse (``OutputPathError``, one line) an output file that would destroy data or cannot
    be written; return it as given (a :class:`Path`). With ``kind`` (a key of
    :data:`OUTPUT_KINDS`) an existing file is replaced only if it is an earlier output of that
    kind. ``hint`` is appended to a refusal to overwrite data (how to give the option)."""
    resolved, shown = _resolved(path, what)
    if str(os.fspath(path)).endswith(("/", os.sep)):
        raise OutputPathError(f"{what} {shown} ends with '/', a folder; give a file name")
    p = Path(os.fspath(path)).expanduser()
    for inp in inputs:
        q = Path(os.fspath(inp)).expanduser()
        try:
            rq = q.resolve()
        except (OSError, RuntimeError):
            rq = q.absolute()
        if _same(resolved, rq):
            raise OutputPathError(
                f"{what} {shown} is also an input of this command ({os.fspath(inp)}); refusing "
                f"to overwrite it: give {what} a new file name{hint}"
            )
    if resolved.is_dir():
        raise OutputPathError(f"{what} {shown} is a folder; give a file name inside it")
    if resolved.exists() or p.is_symlink():
        try:
            mode = os.stat(resolved).st_mode
        except OSError:
            mode = stat.S_IFREG
        if not stat.S_ISREG(mode):
            raise OutputPathError(f"{what} {shown} exists and is not a regular file")
        held = protected_kind(resolved)
        if held is not None:
            raise OutputPathError(
                f"{what} {shown} is {held}; refusing to overwrite participant data: give "
                f"{what} a new file name{hint}"
            )
        if kind is not None and not _is_earlier_output(resolved, kind):
            raise OutputPathError(
                f"{what} {shown} exists and is not {OUTPUT_KINDS[kind][0]} (it may be an input); "
                f"refusing to replace it: give {what} a new file name or remove the file{hint}"
            )
    _check_creatable(resolved, shown, what)
    return p


def _is_earlier_output(path: Path, kind: str) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError:
        return False
    return not head or OUTPUT_KINDS[kind][1](head, path)


def check_output_dir(path: str | os.PathLike, *, what: str = "--out") -> Path:
    """Refuse an output folder that is empty text, a file, on a pseudo file system or cannot be
    created; return it as given (a :class:`Path`)."""
    resolved, shown = _resolved(path, what, "folder")
    if resolved.exists() and not resolved.is_dir():
        raise OutputPathError(f"{what} {shown} is a file, not a folder; give a folder")
    if resolved.is_dir():
        try:
            ro = bool(os.statvfs(resolved).f_flag & os.ST_RDONLY)
        except OSError:
            ro = False
        if ro or not os.access(resolved, os.W_OK | os.X_OK):
            raise OutputPathError(f"{what} {shown}: the folder is not writable")
    else:
        _check_creatable(resolved, shown, what)
    return Path(os.fspath(path)).expanduser()


def check_outputs(
    outputs: Iterable[tuple[str, str | os.PathLike | None, str | None]],
    *,
    inputs: Iterable[str | os.PathLike] = (),
    hint: str = "",
) -> None:
    """:func:`check_output` for each ``(option, path, kind)`` given (path None: not asked for),
    and no two outputs the same file."""
    inputs = list(inputs)
    seen: list[tuple[str, Path]] = []
    for what, path, kind in outputs:
        if path is None:
            continue
        check_output(path, inputs=inputs, what=what, kind=kind, hint=hint)
        r = Path(os.fspath(path)).expanduser().resolve()
        for other, q in seen:
            if _same(r, q):
                raise OutputPathError(
                    f"{what} {os.fspath(path)!r} is also the {other} output; give each its own "
                    "file name"
                )
        seen.append((what, r))


# --- writing --------------------------------------------------------------------------------


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(
    path: str | os.PathLike,
    data: bytes | str | Callable[[IO[bytes]], Any],
    *,
    guard: bool = True,
    mode: int = 0o644,
) -> Path:
    """Write ``data`` (bytes, text as UTF-8, or a function writing to a binary file) to ``path``
    atomically; return the path. The folder is created if needed. With ``guard`` (default) an
    existing session log or checkpoint at ``path`` is never replaced. ``mode``: the file's
    permissions (0o600 for files holding secrets)."""
    p = Path(os.fspath(path)).expanduser()
    if os.fspath(path) == "":
        raise OutputPathError("cannot write '': an empty path; give a file name")
    if guard:
        kind = protected_kind(p)
        if kind is not None:
            raise OutputPathError(f"refusing to replace {p}: it is {kind}")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = _reason(exc)
        raise OutputPathError(f"cannot write {p}: cannot create its folder ({reason})") from None
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0)
    tmp = None
    for _ in range(16):
        cand = p.with_name(f".{p.name}.{secrets.token_hex(4)}.part")
        try:
            fd = os.open(cand, flags, mode)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputPathError(f"cannot write {p}: {_reason(exc)}") from None
        tmp = cand
        break
    if tmp is None:
        raise OutputPathError(f"cannot write {p}: no free temporary name beside it")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode() if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputPathError(f"cannot write {p}: {_reason(exc)}") from None
        raise
    _fsync_dir(p.parent)
    return p


def write_json(path: str | os.PathLike, doc: Any, *, indent: int | None = 1) -> Path:
    """Write ``doc`` as JSON (with a final newline) atomically; see :func:`write_atomic`."""
    try:
        text = json.dumps(doc, indent=indent) + "\n"
    except (TypeError, ValueError, RecursionError) as exc:
        raise OutputPathError(f"cannot write {path}: not JSON-serializable ({exc})") from None
    return write_atomic(path, text)
