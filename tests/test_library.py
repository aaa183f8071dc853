"""Q-value libraries: training one Q per source task, and the ``.npz`` library file format."""

from __future__ import annotations

import json
import os
import struct
import zipfile

import numpy as np
import pytest
from _learning_helpers import CORNERS3, chain, grid3

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError, LibraryFileError
from perturb_robot.learning import QLibrary, adapt, q_learning, train_library
from perturb_robot.learning.library import FORMAT, FORMAT_VERSION, task_from_description
from perturb_robot.learning.params import QParams


@pytest.fixture(scope="module")
def grid_library():
    tasks = [grid3(c, p_intended=0.8) for c in CORNERS3[:3]]
    return train_library(tasks, 200, params=QParams(alpha=0.2), local=True, seed=3)


@pytest.fixture(scope="module")
def fire_library():
    tasks = [
        FireTask(0, 0),
        FireTask(5, 0),
        FireTask(0, 5, initial=[(1, 3, 0, 2, 3), (2, 0, 0, 0, 1)]),
    ]
    return train_library(tasks, 3, local=True, seed=1)


@pytest.fixture
def grid_file(tmp_path, grid_library):
    return grid_library.save(tmp_path / "grid.npz")


@pytest.fixture
def fire_file(tmp_path, fire_library):
    return fire_library.save(tmp_path / "fire.npz")


def read_meta(path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        return json.loads(data["meta"].tobytes().decode())


def write_npz(path, meta=None, **arrays):
    """An npz with the given arrays and ``meta`` (a dict → JSON, bytes as is, None: absent)."""
    if isinstance(meta, dict):
        meta = json.dumps(meta).encode()
    if meta is not None:
        arrays["meta"] = np.frombuffer(meta, dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def assert_same_library(a: QLibrary, b: QLibrary) -> None:
    assert a.domain == b.domain
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.Q, b.Q)
    assert a.Q.dtype == b.Q.dtype == np.float64
    if a.Q_local is None:
        assert b.Q_local is None
    else:
        np.testing.assert_array_equal(a.Q_local, b.Q_local)
    assert [t.describe() for t in a.tasks] == [t.describe() for t in b.tasks]
    assert a.labels() == b.labels()


# -- train_library ------------------------------------------------------------------------------
def test_train_library_learns_each_task_by_q_learning(grid_library):
    assert grid_library.domain == "grid"
    assert grid_library.Q.shape == (3, 9, 5)
    assert grid_library.Q_local.shape == (3, 9, 5)
    # entry i is Q-learning on task i from random starts with its own seed
    seeds = np.random.SeedSequence(3).generate_state(3)
    for i, task in enumerate(grid_library.tasks):
        ref = q_learning(
            task, 200, local=True, start="random", params=QParams(alpha=0.2), seed=int(seeds[i])
        )
        np.testing.assert_array_equal(grid_library.Q[i], ref.Q)
        np.testing.assert_array_equal(grid_library.Q_local[i], ref.Q_local)
    assert grid_library.meta == {
        "episodes": 200,
        "params": QParams(alpha=0.2).to_dict(),
        "seed": 3,
        "start": "random",
    }


def test_train_library_is_seeded_and_reports_progress():
    tasks = [chain(5), chain(5)]
    seen = []
    a = train_library(tasks, 50, seed=0, local=False, progress=seen.append)
    b = train_library(tasks, 50, seed=0, local=False)
    c = train_library(tasks, 50, seed=1, local=False)
    assert seen == [0, 1]
    assert a.Q_local is None
    np.testing.assert_array_equal(a.Q, b.Q)
    assert not np.array_equal(a.Q, c.Q)
    assert not np.array_equal(a.Q[0], a.Q[1])  # the same task with different seeds


def test_train_library_refuses_bad_input():
    with pytest.raises(InvalidParameterError, match="at least one"):
        train_library([], 10)
    with pytest.raises(InvalidParameterError, match="episodes"):
        train_library([chain()], 0)


def test_library_constructor_checks_consistency(grid_library):
    with pytest.raises(InvalidParameterError, match="tasks but"):
        QLibrary("grid", grid_library.tasks[:2], grid_library.Q)
    with pytest.raises(InvalidParameterError, match="not a fire task"):
        QLibrary("fire", grid_library.tasks, grid_library.Q)
    with pytest.raises(InvalidParameterError, match="unknown domain"):
        QLibrary("water", grid_library.tasks, grid_library.Q)


# -- round trips --------------------------------------------------------------------------------
def test_grid_round_trip(grid_library, grid_file):
    loaded = QLibrary.load(grid_file)
    assert_same_library(grid_library, loaded)
    for key, value in grid_library.meta.items():
        assert loaded.meta[key] == value
    assert loaded.meta["format"] == FORMAT
    assert loaded.meta["version"] == FORMAT_VERSION
    assert loaded.meta["domain"] == "grid"
    assert loaded.meta["shape"] == [3, 9, 5]
    # the empty token and pit lists survive (and are not replaced by the layout's)
    assert all(t.tokens == () and t.pits == () for t in loaded.tasks)


def test_fire_round_trip(fire_library, fire_file):
    loaded = QLibrary.load(fire_file, domain="fire")
    assert_same_library(fire_library, loaded)
    assert loaded.tasks[2].initial == ((1, 3, 0, 2, 3), (2, 0, 0, 0, 1))
    assert loaded.meta["episodes"] == 3


def test_round_trip_without_local_q(tmp_path):
    lib = train_library([chain(5)], 30, local=False)
    loaded = QLibrary.load(lib.save(tmp_path / "x"))
    assert loaded.Q_local is None
    assert_same_library(lib, loaded)


def test_save_appends_npz_and_leaves_no_partial_file(tmp_path, grid_library):
    path = grid_library.save(tmp_path / "deep" / "er" / "lib.v1")
    assert path == tmp_path / "deep" / "er" / "lib.v1.npz"
    assert path.is_file()
    assert sorted(p.name for p in path.parent.iterdir()) == ["lib.v1.npz"]
    assert QLibrary.load(str(path)).domain == "grid"  # a str path works too


def test_saving_twice_overwrites(tmp_path, grid_library):
    path = grid_library.save(tmp_path / "lib.npz")
    other = QLibrary(
        "grid", grid_library.tasks, grid_library.Q + 1.0, grid_library.Q_local, grid_library.meta
    )
    other.save(path)
    np.testing.assert_array_equal(QLibrary.load(path).Q, grid_library.Q + 1.0)


def test_loaded_library_drives_adapt_like_the_original(grid_library, grid_file):
    loaded = QLibrary.load(grid_file)
    target = grid3((2, 2), p_intended=0.8)
    a = adapt(target, grid_library.Q, 50, library_local=grid_library.Q_local, seed=0)
    b = adapt(target, loaded.Q, 50, library_local=loaded.Q_local, seed=0)
    np.testing.assert_array_equal(a.library, b.library)
    np.testing.assert_array_equal(a.returns, b.returns)


def test_task_descriptions_rebuild_the_tasks():
    for task in (FireTask(2.5, 7, burn_penalty_mode="at_goal"), grid3((0, 2)), chain(4)):
        again = task_from_description(json.loads(json.dumps(task.describe())))
        assert type(again) is type(task)
        assert again.describe() == task.describe()
    with pytest.raises(InvalidParameterError, match="unknown domain"):
        task_from_description({"domain": "space"})


# -- refusals -----------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(LibraryFileError, match="does not exist"):
        QLibrary.load(tmp_path / "nope.npz")
    with pytest.raises(LibraryFileError, match="does not exist"):
        QLibrary.load(tmp_path)  # a directory is not a library file


def test_truncated_file(tmp_path, grid_file):
    data = grid_file.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LibraryFileError, match="truncated or corrupt"):
        QLibrary.load(cut)


def test_empty_file(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(LibraryFileError, match="truncated or corrupt"):
        QLibrary.load(empty)


def test_random_garbage(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(LibraryFileError, match="truncated or corrupt"):
        QLibrary.load(junk)


def test_corrupted_compressed_member(tmp_path, grid_file):
    data = bytearray(grid_file.read_bytes())
    with zipfile.ZipFile(grid_file) as zf:
        info = zf.getinfo("Q.npy")
    name_len, extra_len = struct.unpack(
        "<HH", data[info.header_offset + 26 : info.header_offset + 30]
    )
    begin = info.header_offset + 30 + name_len + extra_len
    # 0xFF opens the deflate stream with block type 3, which is reserved: "invalid block type"
    data[begin : begin + 4] = b"\xff\xff\xff\xff"
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(LibraryFileError, match="corrupt"):
        QLibrary.load(bad)


def test_plain_npy_file(tmp_path):
    path = tmp_path / "array.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros((3, 9, 5)))
    with pytest.raises(LibraryFileError, match="not a library file"):
        QLibrary.load(path)


def test_npz_without_meta(tmp_path, grid_library):
    path = write_npz(tmp_path / "nometa.npz", None, Q=grid_library.Q)
    with pytest.raises(LibraryFileError, match=r"not a library file.*need Q and meta"):
        QLibrary.load(path)


def test_npz_without_q(tmp_path, grid_file):
    path = write_npz(tmp_path / "noq.npz", read_meta(grid_file))
    with pytest.raises(LibraryFileError, match="need Q and meta"):
        QLibrary.load(path)


def test_wrong_domain_asked(fire_file):
    with pytest.raises(LibraryFileError, match="'fire' library, but 'grid' was asked"):
        QLibrary.load(fire_file, domain="grid")


@pytest.mark.parametrize(
    "shape", [(3, 9, 25), (2, 9, 5), (3, 10, 5), (9, 5), (1, 3, 9, 5)], ids=str
)
def test_wrong_q_shape(tmp_path, grid_file, shape):
    path = write_npz(tmp_path / "shape.npz", read_meta(grid_file), Q=np.zeros(shape))
    with pytest.raises(LibraryFileError, match=r"Q has shape .*need \(3, 9, 5\)"):
        QLibrary.load(path)


def test_wrong_q_dtype(tmp_path, grid_file, grid_library):
    path = write_npz(
        tmp_path / "f32.npz", read_meta(grid_file), Q=grid_library.Q.astype(np.float32)
    )
    with pytest.raises(LibraryFileError, match="float32"):
        QLibrary.load(path)


def test_wrong_q_local_shape(tmp_path, grid_file, grid_library):
    path = write_npz(
        tmp_path / "local.npz",
        read_meta(grid_file),
        Q=grid_library.Q,
        Q_local=grid_library.Q[:, :, :4],
    )
    with pytest.raises(LibraryFileError, match="Q_local has shape"):
        QLibrary.load(path)


@pytest.mark.parametrize("version", [0, 2, "1", None])
def test_wrong_format_version(tmp_path, grid_file, grid_library, version):
    meta = read_meta(grid_file)
    meta["version"] = version
    path = write_npz(tmp_path / "v.npz", meta, Q=grid_library.Q)
    with pytest.raises(LibraryFileError, match="format version"):
        QLibrary.load(path)


def test_wrong_format_name(tmp_path, grid_file, grid_library):
    meta = read_meta(grid_file)
    meta["format"] = "something-else"
    path = write_npz(tmp_path / "f.npz", meta, Q=grid_library.Q)
    with pytest.raises(LibraryFileError, match="format 'something-else'"):
        QLibrary.load(path)


@pytest.mark.parametrize("raw", [b"{not json", b"\xff\xfe\x00garbage"], ids=["json", "utf8"])
def test_meta_that_is_not_json(tmp_path, grid_library, raw):
    path = write_npz(tmp_path / "m.npz", raw, Q=grid_library.Q)
    with pytest.raises(LibraryFileError, match="metadata is not valid JSON"):
        QLibrary.load(path)


@pytest.mark.parametrize("meta", [[1, 2], 7, "text"], ids=["list", "number", "string"])
def test_meta_that_is_not_a_json_object(tmp_path, grid_library, meta):
    path = write_npz(tmp_path / "m.npz", json.dumps(meta).encode(), Q=grid_library.Q)
    with pytest.raises(LibraryFileError):
        QLibrary.load(path)


@pytest.mark.parametrize(
    "tasks", [[{"domain": "grid"}], [{"domain": "grid", "goal": [70, 70]}], 5, [3]], ids=str
)
def test_bad_task_descriptions(tmp_path, grid_file, grid_library, tasks):
    meta = read_meta(grid_file)
    meta["tasks"] = tasks
    path = write_npz(tmp_path / "t.npz", meta, Q=grid_library.Q)
    with pytest.raises(LibraryFileError, match="bad task description"):
        QLibrary.load(path)


def test_no_tasks(tmp_path, grid_file, grid_library):
    meta = read_meta(grid_file)
    meta["tasks"] = []
    path = write_npz(tmp_path / "t.npz", meta, Q=grid_library.Q[:0])
    with pytest.raises(LibraryFileError, match="no source tasks"):
        QLibrary.load(path)


@pytest.mark.parametrize("domain", ["fire", "water"])
def test_meta_domain_inconsistent(tmp_path, grid_file, grid_library, domain):
    meta = read_meta(grid_file)
    meta["domain"] = domain
    path = write_npz(tmp_path / "d.npz", meta, Q=grid_library.Q)
    with pytest.raises(LibraryFileError):
        QLibrary.load(path)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_q(tmp_path, grid_file, grid_library, bad):
    Q = grid_library.Q.copy()
    Q[1, 4, 2] = bad
    path = write_npz(tmp_path / "nan.npz", read_meta(grid_file), Q=Q)
    with pytest.raises(LibraryFileError, match="non-finite"):
        QLibrary.load(path)


def test_non_finite_q_local(tmp_path, grid_file, grid_library):
    Q_local = grid_library.Q_local.copy()
    Q_local[0, 0, 0] = np.nan
    path = write_npz(tmp_path / "nan.npz", read_meta(grid_file), Q=grid_library.Q, Q_local=Q_local)
    with pytest.raises(LibraryFileError, match="non-finite"):
        QLibrary.load(path)


class _Armed:
    """Unpickling this creates ``path``: proof that a loader ran pickled code."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.mkdir, (self.path,))


@pytest.mark.parametrize("member", ["Q", "meta", "Q_local"])
def test_object_arrays_are_refused_not_unpickled(tmp_path, grid_file, grid_library, member):
    marker = tmp_path / "unpickled"
    arrays = {"Q": grid_library.Q, "Q_local": grid_library.Q_local}
    meta = read_meta(grid_file)
    payload = np.empty(1, dtype=object)
    payload[0] = _Armed(marker)
    if member == "meta":
        path = tmp_path / "obj.npz"
        np.savez(path, meta=payload, **arrays)
    else:
        arrays[member] = payload
        path = write_npz(tmp_path / "obj.npz", meta, **arrays)
    with pytest.raises(LibraryFileError, match="truncated or corrupt"):
        QLibrary.load(path)
    assert not marker.exists()
    # the payload is live: loading it with pickles allowed does run it
    with np.load(path, allow_pickle=True) as data:
        data[member]
    assert marker.exists()


def test_resaving_a_grown_loaded_library(tmp_path, grid_file):
    loaded = QLibrary.load(grid_file)
    new_task = grid3((2, 2), p_intended=0.8)
    new_q = q_learning(new_task, 50, local=True, seed=0)
    grown = QLibrary(
        loaded.domain,
        [*loaded.tasks, new_task],
        np.concatenate([loaded.Q, new_q.Q[None]]),
        np.concatenate([loaded.Q_local, new_q.Q_local[None]]),
        loaded.meta,
    )
    again = QLibrary.load(grown.save(tmp_path / "grown.npz"))
    assert_same_library(grown, again)


# --- headers read before any allocation; memory; atomic save (issue 8) ----------------------


def _rewrite_member(path, member: str, data: bytes) -> None:
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members[member] = data
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in members.items():
            zf.writestr(name, blob)


def _npy_declaring(shape, descr="<f8", data=b"") -> bytes:
    import io

    fh = io.BytesIO()
    header = {"descr": descr, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(fh, header)
    return fh.getvalue() + data


def test_a_header_declaring_1e14_floats_is_refused_before_allocating(tmp_path, grid_file):
    _rewrite_member(grid_file, "Q.npy", _npy_declaring((10**14,), data=b"\0" * 80))
    with pytest.raises(LibraryFileError, match=r"shape \(100000000000000,\).*TB of memory"):
        QLibrary.load(grid_file)


def test_a_header_bigger_than_its_member_is_truncated(tmp_path, grid_file):
    _rewrite_member(grid_file, "Q.npy", _npy_declaring((3, 9, 5), data=b"\0" * 80))
    with pytest.raises(LibraryFileError, match=r"truncated or corrupt.*1080 bytes.*holds 80"):
        QLibrary.load(grid_file)


def test_a_huge_meta_header_is_refused(tmp_path, grid_file):
    _rewrite_member(grid_file, "meta.npy", _npy_declaring((10**9,), "|u1", b"{}"))
    with pytest.raises(LibraryFileError, match="meta"):
        QLibrary.load(grid_file)


def test_wrong_q_local_dtype(tmp_path, grid_file, grid_library):
    path = write_npz(
        tmp_path / "l32.npz",
        read_meta(grid_file),
        Q=grid_library.Q,
        Q_local=grid_library.Q_local.astype(np.float32),
    )
    with pytest.raises(LibraryFileError, match=r"Q_local has shape \(3, 9, 5\) \(float32\)"):
        QLibrary.load(path)


def test_training_past_the_machines_memory_is_refused_up_front():
    from perturb_robot.learning.library import check_training

    tasks = [grid3(c) for c in CORNERS3[:2]]
    with pytest.raises(InvalidParameterError, match=r"episodes=10000000000000 needs about"):
        train_library(tasks, 10**13)  # refused before allocating or running anything
    assert check_training(tasks, 100) == 100


def test_save_is_atomic_mode_0644_and_never_onto_a_log(tmp_path, grid_library):
    old = os.umask(0o077)
    try:
        path = grid_library.save(tmp_path / "lib.npz")
    finally:
        os.umask(old)
    assert (path.stat().st_mode & 0o777) == 0o644
    log = tmp_path / "P1.npz"
    log.write_text('{"schema": 1, "kind": "header", "participant": "P1"}\n')
    from perturb_robot.outputs import OutputPathError

    with pytest.raises(OutputPathError, match="session log"):
        grid_library.save(log)
    assert log.read_text().startswith('{"schema"')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["P1.npz", "lib.npz"]
