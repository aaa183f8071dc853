"""One executor for independent runs: in this process, in local worker processes, or on an
existing Ray cluster.

``run_map(fn, items, shared=...)`` returns ``[fn(shared, item) for item in items]`` in item order
whatever the backend and the number of workers: each run takes its seed from its item (never from
which worker ran it or when), so a parallel or cluster run gives the serial run's results.

Backends (``cluster``): ``None`` — local; ``jobs == 1`` runs here, ``jobs > 1`` in that many fresh
interpreters with one BLAS thread each. ``"ray"`` — the Ray instance this process already started
(``ray.init``), else the cluster that ``RAY_ADDRESS`` or a local ``ray start`` names;
``"ray://HOST:PORT"`` — a remote cluster through Ray Client. Ray is an optional extra
(``pip install 'perturb-robot[cluster]'``). ``fn`` must be a module-level function.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from perturb_robot import fd2
from perturb_robot.errors import InvalidParameterError, check_positive_int

BACKENDS = ("local", "ray", "ray://HOST:PORT")
_BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_WORKER: dict = {}


def check_cluster(cluster: str | None) -> str | None:
    """``None``/``"local"`` → ``None``; ``"ray"`` or ``"ray://HOST:PORT"`` as given."""
    if cluster in (None, "", "local"):
        return None
    if cluster == "ray":
        return cluster
    if isinstance(cluster, str) and cluster.startswith("ray://"):
        host, _, port = cluster.removeprefix("ray://").rpartition(":")
        if host and port.isdigit():
            return cluster
    raise InvalidParameterError(
        f"cluster {cluster!r}: expected one of local, ray, ray://HOST:PORT (e.g. ray://head:10001)"
    )


@contextlib.contextmanager
def single_threaded_blas_env() -> Iterator[None]:
    """Worker processes started inside get one BLAS thread each (no oversubscription)."""
    old = {k: os.environ.get(k) for k in _BLAS_VARS}
    os.environ.update({k: "1" for k in _BLAS_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init(shared: Any, init: Callable[[], object] | None) -> None:
    _WORKER["shared"] = shared
    if init is not None:
        init()


def _call(fn: Callable, item: Any) -> Any:
    return fn(_WORKER["shared"], item)


def run_map(
    fn: Callable[[Any, Any], Any],
    items: Sequence[Any],
    *,
    shared: Any = None,
    jobs: int = 1,
    cluster: str | None = None,
    init: Callable[[], object] | None = None,
    progress: Callable[[int], None] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> list:
    """``[fn(shared, item) for item in items]`` on the chosen backend (module docstring).

    ``shared`` is sent once per worker (once per cluster for Ray); ``init`` runs once per worker
    process before its first item (e.g. loading compiled kernels); ``progress(1)`` follows each
    finished item, after ``on_result(index, result)`` (in this process, in finishing order: e.g.
    to save each result as soon as it exists). ``jobs`` is the number of local workers; Ray
    schedules every item on the cluster's CPUs, one CPU each.
    """
    jobs = check_positive_int("jobs", jobs)
    cluster = check_cluster(cluster)
    items = list(items)
    if cluster is not None:
        return _run_ray(fn, items, shared, cluster, init, _finished(progress, on_result))
    finished = _finished(progress, on_result)
    out: list = [None] * len(items)
    if jobs == 1 or len(items) <= 1:
        if init is not None:
            init()
        for i, item in enumerate(items):
            out[i] = fn(shared, item)
            finished(i, out[i])
        return out
    pool = ProcessPoolExecutor(
        max_workers=min(jobs, len(items)), mp_context=mp.get_context("spawn"),
        initializer=_init, initargs=(shared, init),
    )  # fmt: skip
    with single_threaded_blas_env(), pool:
        futures = {pool.submit(_call, fn, item): i for i, item in enumerate(items)}
        for f in as_completed(futures):
            i = futures[f]
            out[i] = f.result()
            finished(i, out[i])
    return out


def _finished(
    progress: Callable[[int], None] | None, on_result: Callable[[int, Any], None] | None
) -> Callable[[int, Any], None]:
    def finished(i: int, result: Any) -> None:
        if on_result is not None:
            on_result(i, result)
        if progress is not None:
            progress(1)

    return finished


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise InvalidParameterError(
            "cluster 'ray' needs Ray: pip install 'perturb-robot[cluster]' (or use local)"
        ) from exc
    return ray


def connect_ray(cluster: str):
    """The Ray module, connected: the instance already started here, else ``cluster``'s."""
    ray = _ray()
    if not ray.is_initialized():
        address = "auto" if cluster == "ray" else cluster
        try:
            # Ray's own notes and its C++ client's log line would break the one-line error;
            # where it connects, what it wrote is passed on
            with warnings.catch_warnings(), fd2.captured() as held:
                warnings.simplefilter("ignore")
                ray.init(address=address, include_dashboard=False, log_to_driver=False,
                         logging_level=logging.ERROR)  # fmt: skip
            os.write(2, b"".join(held))
        except (ConnectionError, RuntimeError, TimeoutError) as exc:
            refused = getattr(getattr(ray, "exceptions", None), "AuthenticationError", ())
            if isinstance(exc, refused):  # (a Ray that authenticates by token)
                raise InvalidParameterError(
                    f"cluster {cluster!r}: the cluster refused this machine's Ray token ({exc})"
                ) from exc
            raise InvalidParameterError(
                f"cluster {cluster!r}: no Ray cluster answered ({exc}); start one with "
                "`ray start --head` (where Ray asks for a token: after `ray get-auth-token "
                "--generate`), give ray://HOST:PORT, or run locally"
            ) from exc
    return ray


_RAY_TASK: dict = {}


def _ray_body(fn: Callable, shared: Any, init: Callable[[], object] | None, item: Any) -> Any:
    # Runs in a Ray worker process; ``init`` once per process.
    if init is not None and not _WORKER.get("ray_init_done"):
        init()
        _WORKER["ray_init_done"] = True
    return fn(shared, item)


def _run_ray(fn, items, shared, cluster, init, finished) -> list:
    ray = connect_ray(cluster)
    if "task" not in _RAY_TASK:
        _RAY_TASK["task"] = ray.remote(num_cpus=1)(_ray_body)
    task = _RAY_TASK["task"]
    ref = ray.put(shared)
    pending = {task.remote(fn, ref, init, item): i for i, item in enumerate(items)}
    out: list = [None] * len(items)
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for d in done:
            i = pending.pop(d)
            out[i] = ray.get(d)
            finished(i, out[i])
    return out
