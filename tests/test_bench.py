"""Benchmarks: the JSON shape the issue names and the case registry (no timing is asserted)."""

from __future__ import annotations

import json

import numpy as np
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
                "decision_fire_1500",  # named twice, measured once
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


def test_the_decision_budget_case():
    from perturb_robot.experiments.bench import DECISION_EPISODES

    case = CASES["decision_budget_fire"]
    assert DECISION_EPISODES == 100_000
    assert case.target_seconds == pytest.approx(0.25) == pytest.approx(2.5e-6 * DECISION_EPISODES)
    assert case.paper_seconds == pytest.approx(0.25)


# -- bench --scaling ------------------------------------------------------------------------------
def test_fit_exponent_recovers_a_power_law():
    from perturb_robot.experiments.bench import fit_exponent

    x = [3, 6, 12, 24]
    fit = fit_exponent(x, [0.002 * v**1.5 for v in x])
    assert fit["exponent"] == pytest.approx(1.5) and fit["coefficient"] == pytest.approx(0.002)
    assert fit_exponent([1, 2], [5.0, 5.0])["exponent"] == pytest.approx(0.0, abs=1e-12)


def test_run_scaling_small(tmp_path):
    from perturb_robot.experiments.bench import format_scaling, plot_scaling, run_scaling

    seen = []
    out = run_scaling(
        n_values=(1, 4), k_values=(20, 40), sample_values=(60, 120), hidden_values=(2, 4),
        repeats=1, progress=seen.append,
    )  # fmt: skip
    assert [(s["name"], s["param"]) for s in out["series"]] == [
        ("adapt", "N"), ("adapt", "K"), ("rbdist", "samples"), ("rbdist", "hidden"),
    ]  # fmt: skip
    assert seen[0] == "adapt N=1" and len(seen) == 8
    for s in out["series"]:
        assert [p[s["param"]] for p in s["points"]] == {
            "N": [1, 4], "K": [20, 40], "samples": [60, 120], "hidden": [2, 4]
        }[s["param"]]  # fmt: skip
        assert all(p["seconds"] > 0 and p["cpu_seconds"] >= 0 for p in s["points"])
        assert np.isfinite(s["fit"]["exponent"])
    json.dumps(out)  # JSON-ready
    text = format_scaling(out)
    assert "adapt  vs N" in text and "rbdist vs hidden" in text and "exponent" in text
    png = plot_scaling(out, tmp_path / "scaling.png")
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(
    "kw", [{"n_values": (3,)}, {"k_values": (0, 10)}, {"hidden_values": (1.5, 3)}]
)
def test_run_scaling_refuses_what_cannot_be_fitted(kw):
    from perturb_robot.experiments.bench import run_scaling

    with pytest.raises(InvalidParameterError, match="at least two positive integers"):
        run_scaling(**kw)


def test_plot_without_scaling_is_a_usage_error(capsys):
    assert main(["bench", "--plot", "x.png"]) == 2
    assert "--plot needs --scaling" in capsys.readouterr().err


def test_only_with_scaling_is_a_usage_error(capsys, tmp_path):
    out = tmp_path / "scaling.json"
    assert main(["bench", "--scaling", "--only", "adapt_fire_2000", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--only adapt_fire_2000 picks bench measures" in err and len(err.splitlines()) == 1
    assert not out.exists()
