"""The Figs. 6/8 comparison: JSON shape, determinism, serial == parallel, bad configurations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perturb_robot.domains.fire import DEFAULT_INITIAL, task_initial
from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.compare import (
    ALGORITHMS,
    CompareConfig,
    compare,
    default_sources,
    format_table,
    get_library,
)


def small_cfg(**kw) -> CompareConfig:
    base = dict(
        domain="fire",
        tasks=[(1, 9), (9, 2)],
        runs=2,
        episodes=60,
        train_episodes=3000,
        eval_episodes=5,
        hidden=(1, 5),
        rbdist_samples=200,
        seed=3,
    )
    base.update(kw)
    return CompareConfig(**base)


@pytest.fixture(scope="module")
def fire_small_library():
    return get_library(small_cfg(), None)


@pytest.fixture(scope="module")
def fire_small_result(fire_small_library):
    return compare(small_cfg(), fire_small_library, jobs=1)


def test_json_has_the_issue_shape(fire_small_result):
    doc = json.loads(json.dumps(fire_small_result))  # JSON-serialisable
    assert doc["domain"] == "fire"
    assert [t["task"] for t in doc["tasks"]] == [[1, 9], [9, 2]]
    for t in doc["tasks"]:
        algos = t["algorithms"]
        assert set(algos) == set(ALGORITHMS)
        for a in ("prql", "prql_rbdist"):
            assert algos[a]["min"] <= algos[a]["mean"] <= algos[a]["max"]
        assert len(algos["prql"]["per_prior"]) == 1 + 3  # uninformative + 3 sources
        assert set(algos["prql_rbdist"]["per_hidden"]) == {"1", "5"}
        assert len(algos["adapt"]["runs"]) == 2
        assert sum(algos["adapt"]["chosen_source"].values()) == 2
    assert set(doc["seconds"]) >= {*ALGORITHMS, "library_training", "total"}
    assert set(doc["seconds"]["prql_rbdist_per_hidden"]) == {"1", "5"}
    assert all(doc["seconds"][a] > 0 for a in ALGORITHMS)


def test_prql_mean_is_the_mean_over_priors(fire_small_result):
    for t in fire_small_result["tasks"]:
        p = t["algorithms"]["prql"]
        assert p["mean"] == pytest.approx(np.mean(list(p["per_prior"].values())))


def test_same_seed_same_numbers(fire_small_library, fire_small_result):
    again = compare(small_cfg(), fire_small_library, jobs=1)
    assert again["tasks"] == fire_small_result["tasks"]


def test_other_seed_other_numbers(fire_small_library, fire_small_result):
    other = compare(small_cfg(seed=4), fire_small_library, jobs=1)
    assert other["tasks"] != fire_small_result["tasks"]


@pytest.mark.slow
def test_parallel_runs_equal_a_serial_run(fire_small_library, fire_small_result):
    parallel = compare(small_cfg(), fire_small_library, jobs=2)
    assert parallel["tasks"] == fire_small_result["tasks"]


def test_progress_is_called_once_per_run(fire_small_library):
    calls = []
    compare(small_cfg(algorithms=("adapt",)), fire_small_library, progress=calls.append)
    assert calls == [1, 1]


def test_summary_counts_wins(fire_small_result):
    s = fire_small_result["summary"]
    n = sum(
        t["algorithms"]["adapt"]["mean"] >= t["algorithms"]["q_learning"]["mean"]
        for t in fire_small_result["tasks"]
    )
    assert s["n_tasks"] == 2 and s["adapt_at_least_q_learning"] == n


def test_counts_carry_paired_standard_errors_and_a_two_se_split(fire_small_result):
    s, tasks = fire_small_result["summary"], fire_small_result["tasks"]
    for other in ("q_learning", "prql", "prql_rbdist"):
        c = s[f"adapt_vs_{other}"]
        assert c["k"] == s[f"adapt_at_least_{other}"] and c["n"] == 2
        assert c["wins"] + c["ties"] + c["losses"] == 2 and c["k_se"] >= 0
    for t in tasks:  # the paired difference is the difference of the per-run values
        a = np.array(t["algorithms"]["adapt"]["runs"])
        q = np.array(t["algorithms"]["q_learning"]["runs"])
        d = t["adapt_minus"]["q_learning"]
        assert d["mean"] == pytest.approx((a - q).mean())
        assert d["se"] == pytest.approx((a - q).std(ddof=1) / np.sqrt(len(a)))
        assert t["adapt_minus"]["prql"]["mean"] == pytest.approx(
            a.mean() - t["algorithms"]["prql"]["mean"]
        )


def test_table_lists_every_task_and_algorithm(fire_small_result):
    table = format_table(fire_small_result)
    for label in ("[1,9]", "[9,2]", "AdaPT", "PRQL-RBDist", "Q-learning"):
        assert label in table


def test_fire_tasks_start_from_their_own_states_by_default(fire_small_result):
    assert fire_small_result["config"]["initial"] == "per_task"
    for t in fire_small_result["tasks"]:
        assert t["initial"] == [list(task_initial(*t["task"]))]
        assert "".join(map(str, t["initial"][0])) in format_table(fire_small_result)


def test_the_single_start_is_kept(fire_small_library, fire_small_result):
    res = compare(small_cfg(initial="single", algorithms=("adapt",)), fire_small_library)
    assert all(t["initial"] == [list(DEFAULT_INITIAL)] for t in res["tasks"])
    assert [t["algorithms"]["adapt"] for t in res["tasks"]] != [
        t["algorithms"]["adapt"] for t in fire_small_result["tasks"]
    ]


def test_rbdist_choices_are_matched_against_prqls_best_prior(fire_small_result):
    match_total = {"1": 0, "5": 0}
    for t in fire_small_result["tasks"]:
        p, r = t["algorithms"]["prql"], t["algorithms"]["prql_rbdist"]
        sources = {k: v for k, v in p["per_prior"].items() if k != "uninformative"}
        assert sources[p["best_prior"]] == max(sources.values())
        assert p["per_prior"][p["best_prior_overall"]] == max(p["per_prior"].values())
        for h in ("1", "5"):
            assert r["matches_prql_best"][h] == r["chosen_source"][h][p["best_prior"]]
            match_total[h] += r["matches_prql_best"][h]
    summary = fire_small_result["summary"]["rbdist_matches_prql_best"]
    assert {h: v["matches"] for h, v in summary.items()} == match_total
    assert all(v["choices"] == 2 * 2 for v in summary.values())  # 2 tasks x 2 runs
    table = format_table(fire_small_result)
    assert "PRQL-RBDist's chosen source per hidden-unit count" in table
    assert f"1 hidden {summary['1']['matches']}/4" in table


def test_grid_runs_with_a_subset_of_algorithms():
    cfg = CompareConfig(
        domain="grid",
        tasks=[(5, 9)],
        runs=1,
        episodes=20,
        train_episodes=500,
        eval_episodes=2,
        algorithms=("adapt", "q_learning"),
    )
    res = compare(cfg)
    assert res["sources"] == ["(0,0)", "(0,9)", "(9,0)", "(9,9)"]
    assert set(res["tasks"][0]["algorithms"]) == {"adapt", "q_learning"}


def test_default_sources_are_the_papers():
    assert [t.task_label() for t in default_sources("fire")] == ["[0,0]", "[5,0]", "[0,5]"]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"domain": "water"}, "unknown domain 'water'"),
        ({"tasks": [(10, 0)]}, "wind=10"),
        ({"runs": 0}, "runs=0"),
        ({"episodes": -5}, "episodes=-5"),
        ({"start": "middle"}, "start='middle'"),
        ({"eval_mode": "greedy"}, "eval_mode='greedy'"),
        ({"algorithms": ("adapt", "sarsa")}, "unknown algorithm 'sarsa'"),
        ({"hidden": (0,)}, "hidden units=0"),
        ({"initial": "first"}, "initial='first'"),
        ({"domain": "grid", "tasks": [(5, 9)], "initial": "single"}, "fire domain only"),
    ],
)
def test_bad_configurations_are_refused(kw, match):
    with pytest.raises(InvalidParameterError, match=match):
        small_cfg(**kw)


def test_a_library_of_the_other_domain_is_refused(fire_small_library):
    with pytest.raises(InvalidParameterError, match="fire library cannot be used for the grid"):
        compare(CompareConfig(domain="grid", tasks=[(5, 9)], runs=1), fire_small_library)
