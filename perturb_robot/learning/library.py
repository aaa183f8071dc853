"""A library of Q-value functions L = {Q_1, ..., Q_N} learned on source tasks, and its file format.

A library file is a ``.npz`` archive read with ``allow_pickle=False``: ``Q`` (N, n_states,
n_joint), optionally ``Q_local`` (N, n_states, n_actions), and ``meta``, a JSON document (stored
as UTF-8 bytes) with the format version, the domain, each source task's full description, the
learning parameters, episodes and seed. Anything truncated, corrupt or not matching (domain,
shape, version) is refused with :class:`~perturb_robot.errors.LibraryFileError` saying which;
every array's ``.npy`` header is read and checked (its size against the zip member, the machine's
memory and the shape the metadata implies) before any array is allocated.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perturb_robot import __version__
from perturb_robot.domains import FireTask, GridTask, TeamMDP, check_domain
from perturb_robot.errors import InvalidParameterError, LibraryFileError, check_positive_int
from perturb_robot.learning.params import QParams
from perturb_robot.learning.q_learning import q_learning
from perturb_robot.outputs import write_atomic
from perturb_robot.resources import check_memory

FORMAT = "perturb-robot-library"
FORMAT_VERSION = 1
META_MAX_BYTES = 16 << 20  # the metadata of 100,000 source tasks fits in well under this


def library_path(path: str | os.PathLike) -> Path:
    """The file :meth:`QLibrary.save` writes for ``path``: ``.npz`` appended if missing."""
    if os.fspath(path) == "":
        raise InvalidParameterError("library path '' is empty: give a file name such as fire.npz")
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def _npy_header(zf: zipfile.ZipFile, name: str, where: Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of the array ``name`` in the archive, read from its ``.npy`` header only;
    refuse a header whose data would not fit the member or the machine's memory."""
    info = zf.getinfo(name)
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise LibraryFileError(f"{where}: {name} has .npy format {version}; expected 1.0/2.0")
        offset = fh.tell()
    if dtype.hasobject:
        raise LibraryFileError(
            f"{where}: truncated or corrupt library file ({name[:-4]} holds Python objects, "
            "which are never unpickled; expected numbers)"
        )
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    check_memory(
        nbytes,
        f"{where}: {name[:-4]} declares shape {shape} ({dtype})",
        error=LibraryFileError,
        hint="; the file is corrupt or not made by `perturb-robot train`",
    )
    if offset + nbytes != info.file_size:
        raise LibraryFileError(
            f"{where}: truncated or corrupt library file ({name[:-4]} declares shape {shape} of "
            f"{dtype}, {nbytes} bytes, but the archive holds {info.file_size - offset})"
        )
    return shape, dtype


def _check_headers(path: Path, expect: dict[str, tuple[tuple[int, ...], str]]) -> None:
    """Refuse any array whose declared shape or dtype is not the one the metadata implies."""
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for key, (shape, dtype) in expect.items():
            if key + ".npy" not in names:
                continue
            got_shape, got_dtype = _npy_header(zf, key + ".npy", path)
            if tuple(got_shape) != shape or got_dtype != np.dtype(dtype):
                raise LibraryFileError(
                    f"{path}: {key} has shape {tuple(got_shape)} ({got_dtype}); the metadata's "
                    f"tasks need {shape} {dtype}"
                )


def training_bytes(tasks: list[TeamMDP], episodes: int, local: bool = True) -> int:
    """Memory :func:`train_library` needs: each Q (kept, then stacked) and one run's returns."""
    per = sum(t.n_states * (t.n_joint + (t.n_actions if local else 0)) for t in tasks)
    return 8 * (2 * per + episodes)


def check_training(tasks: list[TeamMDP], episodes: int, local: bool = True) -> int:
    """Validate ``episodes`` and refuse up front a training run past the machine's memory."""
    episodes = check_positive_int("episodes", episodes)
    if not tasks:
        raise InvalidParameterError("train_library needs at least one source task")
    check_memory(
        training_bytes(tasks, episodes, local),
        f"training {len(tasks)} source tasks for episodes={episodes}",
        hint=" (the paper trains 400,000 fire / 1,000,000 grid episodes per source)",
    )
    return episodes


@dataclass
class QLibrary:
    """Source tasks with one learned joint Q each (and the robot's local Q, if kept)."""

    domain: str
    tasks: list[TeamMDP]
    Q: np.ndarray
    Q_local: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_domain(self.domain)
        if len(self.tasks) != self.Q.shape[0]:
            raise InvalidParameterError(f"{len(self.tasks)} tasks but {self.Q.shape[0]} Q's")
        for t in self.tasks:
            if t.domain != self.domain:
                raise InvalidParameterError(f"task {t!r} is not a {self.domain} task")

    def __len__(self) -> int:
        return len(self.tasks)

    def labels(self) -> list[str]:
        return [t.task_label() for t in self.tasks]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the library to ``path`` (``.npz`` is appended if missing) atomically."""
        path = library_path(path)
        meta = {
            **self.meta,
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "package_version": __version__,
            "domain": self.domain,
            "tasks": [t.describe() for t in self.tasks],
            "shape": list(self.Q.shape),
        }
        arrays: dict[str, Any] = {
            "Q": self.Q,
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        }
        if self.Q_local is not None:
            arrays["Q_local"] = self.Q_local
        return write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike, *, domain: str | None = None) -> QLibrary:
        """Read a library file; ``domain`` (if given) must match the file's."""
        path = Path(path)
        if not path.is_file():
            raise LibraryFileError(f"library file {str(path)!r} does not exist")
        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise LibraryFileError(
                    f"{path}: not a library file (a bare .npy array; need a .npz with Q and meta)"
                )
            with data:
                names = set(data.files)
                if not {"Q", "meta"} <= names:
                    raise LibraryFileError(
                        f"{path}: not a library file (arrays {sorted(names)}; need Q and meta)"
                    )
                _check_meta_header(path)
                meta_raw = data["meta"].tobytes()
        except LibraryFileError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
            raise LibraryFileError(f"{path}: truncated or corrupt library file ({exc})") from exc
        try:
            meta = json.loads(meta_raw.decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise LibraryFileError(f"{path}: metadata is not valid JSON ({exc})") from exc
        if not isinstance(meta, dict):
            raise LibraryFileError(
                f"{path}: metadata is a JSON {type(meta).__name__}, expected an object"
            )
        if meta.get("format") != FORMAT:
            raise LibraryFileError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
        if meta.get("version") != FORMAT_VERSION:
            raise LibraryFileError(
                f"{path}: format version {meta.get('version')!r}; this perturb-robot reads "
                f"version {FORMAT_VERSION}"
            )
        try:
            file_domain = check_domain(meta.get("domain"))
        except InvalidParameterError as exc:
            raise LibraryFileError(f"{path}: {exc}") from None
        if domain is not None and file_domain != domain:
            raise LibraryFileError(f"{path}: a {file_domain!r} library, but {domain!r} was asked")
        try:
            tasks = [task_from_description(d) for d in meta["tasks"]]
        except (KeyError, TypeError, InvalidParameterError, ValueError) as exc:
            raise LibraryFileError(f"{path}: bad task description in metadata ({exc})") from exc
        if not tasks:
            raise LibraryFileError(f"{path}: the library has no source tasks")
        wrong = [t.task_label() for t in tasks if t.domain != file_domain]
        if wrong:
            raise LibraryFileError(
                f"{path}: the file says domain {file_domain!r} but holds tasks {wrong} of another"
            )
        want = (len(tasks), tasks[0].n_states, tasks[0].n_joint)
        want_local = (*want[:2], tasks[0].n_actions)
        try:
            _check_headers(path, {"Q": (want, "float64"), "Q_local": (want_local, "float64")})
            with np.load(path, allow_pickle=False) as data:
                Q = data["Q"]
                Q_local = data["Q_local"] if "Q_local" in data.files else None
        except LibraryFileError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
            raise LibraryFileError(f"{path}: truncated or corrupt library file ({exc})") from exc
        if Q.shape != want or Q.dtype != np.float64:
            raise LibraryFileError(
                f"{path}: Q has shape {Q.shape} ({Q.dtype}); {len(tasks)} {file_domain} tasks "
                f"need {want} float64"
            )
        if Q_local is not None and (Q_local.shape != want_local or Q_local.dtype != np.float64):
            raise LibraryFileError(
                f"{path}: Q_local has shape {Q_local.shape} ({Q_local.dtype}), expected "
                f"{want_local} float64"
            )
        if not np.all(np.isfinite(Q)):
            raise LibraryFileError(f"{path}: Q holds non-finite values")
        if Q_local is not None and not np.all(np.isfinite(Q_local)):
            raise LibraryFileError(f"{path}: Q_local holds non-finite values")
        return cls(file_domain, tasks, Q, Q_local, meta)


def _check_meta_header(path: Path) -> None:
    """Refuse a metadata member that is not 1-d uint8 of at most :data:`META_MAX_BYTES`."""
    with zipfile.ZipFile(path) as zf:
        shape, dtype = _npy_header(zf, "meta.npy", path)
    if len(shape) != 1 or dtype != np.uint8 or shape[0] > META_MAX_BYTES:
        raise LibraryFileError(
            f"{path}: meta declares shape {shape} ({dtype}); expected at most "
            f"{META_MAX_BYTES} bytes of uint8 JSON"
        )


def task_from_description(d: dict) -> TeamMDP:
    """Rebuild a task from :meth:`TeamMDP.describe` output."""
    d = dict(d)
    kind = d.pop("domain")
    if kind == "fire":
        wind, dryness, initial = d.pop("wind"), d.pop("dryness"), d.pop("initial")
        return FireTask(wind, dryness, [tuple(x) for x in initial], **d)
    if kind == "grid":
        goal = d.pop("goal")
        return GridTask(goal, **d)
    raise InvalidParameterError(f"unknown domain {kind!r} in task description")


def train_library(
    tasks: list[TeamMDP],
    episodes: int,
    *,
    params: QParams = QParams(),
    local: bool = True,
    seed: int = 0,
    progress=None,
) -> QLibrary:
    """Learn one joint Q per source task by Q-learning from zeros, episodes from random starts.

    ``progress`` (optional) is called with each finished task's index.
    """
    episodes = check_training(tasks, episodes, local)
    domain = tasks[0].domain
    seeds = np.random.SeedSequence(seed).generate_state(len(tasks))
    Qs: list[np.ndarray] = []
    Qrs: list[np.ndarray] = []
    for i, task in enumerate(tasks):
        result = q_learning(
            task, episodes, local=local, start="random", params=params, seed=int(seeds[i])
        )
        Qs.append(result.Q)
        if result.Q_local is not None:  # set when local
            Qrs.append(result.Q_local)
        if progress is not None:
            progress(i)
    meta = {"episodes": episodes, "params": params.to_dict(), "seed": seed, "start": "random"}
    return QLibrary(domain, list(tasks), np.stack(Qs), np.stack(Qrs) if local else None, meta)
