"""Benchmarks: the JSON shape the issue names and the case registry (no timing is asserted)."""

from __future__ import annotations

import json

import pytest

from perturb_robot.cli import main
from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.bench import CASES, BenchCase, format_bench, register, run_bench

REQUIRED = {
    "adapt_fire_2000": 0.575,
    "adapt_grid_5000": 2.259,
    "qlearn_fire_200000": 10.0,
    "decision_fire_1500": 0.25,
    "rbdist_fire_500": 77.79,
}


def test_the_issue_s_cases_are_registered_with_the_paper_s_figures():
    for name, paper in REQUIRED.items():
        assert CASES[name].paper_seconds == pytest.approx(paper)
    assert CASES["adapt_fire_2000"].target_seconds == pytest.approx(0.015)
    assert CASES["decision_fire_1500"].target_seconds == pytest.approx(0.010)


def test_run_bench_json(tmp_path):
    path = tmp_path / "bench.json"
    assert (
        main(
            [
                "bench",
                "--only",
                "decision_fire_1500",
                "--repeats",
                "2",
                "--no-compile",
                "--json",
                str(path),
            ]
        )
        == 0
    )
    doc = json.loads(path.read_text())
    (row,) = doc["results"]
    assert row["name"] == "decision_fire_1500"
    assert row["seconds"] > 0 and row["paper_seconds"] == 0.25 and row["repeats"] == 2
    assert row["meets_target"] in (True, False)
    assert doc["machine"]["cpus"] >= 1
    assert doc["library_training_seconds"]["fire"] > 0


def test_format_lists_each_result():
    out = {
        "results": [
            {
                "name": "x",
                "seconds": 0.002,
                "paper_seconds": 0.5,
                "target_seconds": 0.01,
                "meets_target": True,
                "speedup_vs_paper": 250,
            }
        ]
    }
    text = format_bench(out)
    assert "x" in text and "2.0 ms" in text and "500.0 ms" in text and "250×" in text


def test_duplicate_registration_is_refused():
    with pytest.raises(InvalidParameterError, match="already registered"):
        register(BenchCase("adapt_fire_2000", "again", lambda ctx: lambda: None))


def test_unknown_case_is_refused():
    with pytest.raises(InvalidParameterError, match="unknown benchmark"):
        run_bench(["adapt_fire_9"], compile_times=False)


@pytest.mark.slow
def test_compile_cold_and_warm_are_measured_in_fresh_processes():
    from perturb_robot.experiments.bench import measure_compile

    c = measure_compile()
    assert c["cold"]["warm_up_seconds"] > 0 and c["warm"]["warm_up_seconds"] > 0
    # The warm process loads the cache the cold one wrote, so it compiles nothing.
    assert c["warm"]["warm_up_seconds"] < c["cold"]["warm_up_seconds"]
