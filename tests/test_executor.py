"""One executor for independent runs: the serial results, in item order, whatever the backend
(this process, local worker processes, a local Ray instance)."""

from __future__ import annotations

import operator
import os

import pytest
from _ray_lock import ray_exclusive

from perturb_robot.errors import InvalidParameterError
from perturb_robot.executor import check_cluster, run_map, single_threaded_blas_env
from perturb_robot.team.log import read_log


def test_serial_map_in_order_with_progress():
    calls, order = [], []
    out = run_map(operator.pow, [3, 0, 2], shared=2, progress=calls.append,
                  on_result=lambda i, r: order.append((i, r, len(calls))))  # fmt: skip
    assert out == [8, 1, 4] and calls == [1, 1, 1]
    assert order == [(0, 8, 0), (1, 1, 1), (2, 4, 2)]  # each result before its progress tick
    assert run_map(operator.add, [], shared=1) == []


def test_local_processes_keep_item_order():
    calls, results = [], {}
    items = list(range(7))
    out = run_map(operator.mul, items, shared=3, jobs=2, progress=calls.append,
                  on_result=results.__setitem__)  # fmt: skip
    assert out == [3 * i for i in items] and calls == [1] * 7
    assert results == dict(enumerate(out))


@pytest.mark.parametrize("good", [None, "", "local", "ray", "ray://head:10001", "ray://[::1]:1"])
def test_cluster_values(good):
    assert check_cluster(good) == (None if good in (None, "", "local") else good)


@pytest.mark.parametrize("bad", ["dask", "ray://head", "ray://:10001", "ray://h:port", "rays"])
def test_bad_cluster_values_are_refused(bad):
    with pytest.raises(InvalidParameterError, match=r"expected one of local, ray, ray://HOST:PORT"):
        check_cluster(bad)


def test_bad_jobs_are_refused():
    with pytest.raises(InvalidParameterError, match="jobs"):
        run_map(operator.add, [1], shared=1, jobs=0)


def test_blas_env_is_restored(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with single_threaded_blas_env():
        assert os.environ["OMP_NUM_THREADS"] == os.environ["OPENBLAS_NUM_THREADS"] == "1"
    assert os.environ["OMP_NUM_THREADS"] == "4" and "OPENBLAS_NUM_THREADS" not in os.environ


# -- a local Ray instance -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    with ray_exclusive():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1")  # fmt: skip
        yield ray
        ray.shutdown()


def test_ray_map_in_order(ray_local):
    calls, results = [], {}
    out = run_map(operator.mul, list(range(6)), shared=5, cluster="ray", progress=calls.append,
                  on_result=results.__setitem__)  # fmt: skip
    assert out == [0, 5, 10, 15, 20, 25] and calls == [1] * 6
    assert results == dict(enumerate(out))


def test_ray_compare_equals_the_serial_run(ray_local):
    from perturb_robot.experiments.compare import CompareConfig, compare, get_library

    cfg = CompareConfig(
        domain="fire", tasks=[(1, 9)], runs=3, episodes=40, train_episodes=2000,
        eval_episodes=5, hidden=(2,), rbdist_samples=100, seed=5,
    )  # fmt: skip
    library = get_library(cfg, None)
    serial = compare(cfg, library, jobs=1)
    on_ray = compare(cfg, library, cluster="ray")
    local = compare(cfg, library, jobs=2)
    assert on_ray["tasks"] == serial["tasks"] == local["tasks"]
    assert [t["algorithms"]["adapt"]["runs"] for t in on_ray["tasks"]] == [
        t["algorithms"]["adapt"]["runs"] for t in serial["tasks"]
    ]


def test_ray_sweep_and_study_equal_the_serial_runs(ray_local, tmp_path):
    """sweep-comm's (task, run) pairs and study's participants: serial == 2 local processes ==
    the local Ray instance, number for number and byte for byte in the logs."""
    from perturb_robot.domains import FireTask
    from perturb_robot.experiments.study import run_study
    from perturb_robot.experiments.sweep import SweepConfig, sweep_comm
    from perturb_robot.learning import train_library

    library = train_library([FireTask(0, 0), FireTask(5, 0), FireTask(0, 5)], 2000)
    cfg = SweepConfig(tasks=[(2, 9), (9, 2)], runs=2, episodes=30, thresholds=(0.0, 10.0))
    serial = sweep_comm(cfg, library, jobs=1)
    assert sweep_comm(cfg, library, cluster="ray") == serial
    assert sweep_comm(cfg, library, jobs=2) == serial
    kw = {"offline_episodes": 1000, "round_episodes": 300, "decision_episodes": 20}
    args = {"participants": 1, "conditions": ("perturbation-adapt", "procedural-q"),
            "cfg_kw": kw, "seed": 2}  # fmt: skip
    a = run_study(tmp_path / "serial", jobs=1, **args)
    b = run_study(tmp_path / "ray", cluster="ray", **args)
    assert [p.name for p in a] == [p.name for p in b] == ["PA01.jsonl", "SQ01.jsonl"]
    volatile = ("time", "seconds", "decision_seconds", "created")
    for pa, pb in zip(a, b, strict=True):
        ra, rb = ([{k: v for k, v in r.items() if k not in volatile} for r in read_log(p)]
                  for p in (pa, pb))  # fmt: skip
        assert ra == rb
    assert sorted(x.name for x in (tmp_path / "ray").iterdir()) == sorted(
        x.name for x in (tmp_path / "serial").iterdir()
    )


def test_no_ray_cluster_is_one_clear_error(monkeypatch):
    import sys
    import types

    fake = types.SimpleNamespace(is_initialized=lambda: False)

    def init(**kw):
        raise ConnectionError("Could not find any running Ray instance")

    fake.init = init
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(InvalidParameterError, match=r"cluster 'ray': no Ray cluster answered"):
        run_map(operator.add, [1], shared=1, cluster="ray")


def test_missing_ray_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    with pytest.raises(InvalidParameterError, match=r"perturb-robot\[cluster\]"):
        run_map(operator.add, [1], shared=1, cluster="ray://head:10001")
