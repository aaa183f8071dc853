"""``reproduce`` end to end on tiny settings: files, report sections, claims."""

from __future__ import annotations

import json

import pytest

from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.reproduce import (
    ALTERNATIVES,
    PAPER_SECONDS,
    profile_configs,
    reproduce,
)

TINY = {
    "runs": 1,
    "episodes": 30,
    "train_episodes": 400,
    "eval_episodes": 2,
    "hidden": (1, 5),
    "rbdist_samples": 100,
}


#: (label, total) of every progress counter reproduce opened in the fixture, and its updates.
OPENED: list[tuple[str, int]] = []
UPDATES: dict[str, int] = {}


def _factory(label: str, total: int, unit: str = "run"):
    OPENED.append((label, total))
    UPDATES[label] = 0

    def update(n: int) -> None:
        UPDATES[label] += n

    return update


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    return out, reproduce(out, overrides=TINY, progress_factory=_factory)


def test_writes_figures_json_and_report(tiny):
    out, doc = tiny
    for name in ("fire.png", "grid.png", "reproduce.json", "report.md"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "reproduce.json").read_text())["profile"] == "quick"
    assert set(doc["domains"]) == {"fire", "grid"}


def test_report_sets_results_beside_the_papers_claims(tiny):
    out, doc = tiny
    md = (out / "report.md").read_text()
    for text in (
        "## fire (Fig. 6)",
        "## grid (Fig. 8)",
        "AdaPT at or above Q-learning",
        "PRQL's performance changes drastically with the prior",
        "PRQL-RBDist is very sensitive to the number of hidden units",
        "## Evaluation semantics (fire)",
        "0.575 s",
        "2.259 s",
    ):
        assert text in md
    n = doc["domains"]["fire"]["summary"]["n_tasks"]
    k = doc["domains"]["fire"]["summary"]["adapt_at_least_q_learning"]
    c = doc["domains"]["fire"]["summary"]["adapt_vs_q_learning"]
    assert (
        f"| AdaPT at or above Q-learning on most tasks | {k}/{n} tasks (SE {c['k_se']:.1f}; " in md
    )
    assert f"{c['wins']} wins, {c['ties']} ties, {c['losses']} losses) |" in md


def test_fire_starts_per_task_unless_told(tiny, tmp_path):
    out, doc = tiny
    assert doc["domains"]["fire"]["config"]["initial"] == "per_task"
    assert doc["domains"]["grid"]["config"]["initial"] is None
    assert "initial states `per_task`" in (out / "report.md").read_text()
    single = reproduce(tmp_path, initial="single", alternatives=False,
                       overrides={**TINY, "algorithms": ("adapt",)})  # fmt: skip
    assert single["domains"]["fire"]["config"]["initial"] == "single"
    assert single["domains"]["fire"]["tasks"][0]["initial"] == [[1, 3, 0, 2, 3]]


def test_report_lists_rbdists_choices_against_prqls_best_prior(tiny):
    out, doc = tiny
    md = (out / "report.md").read_text()
    for res in doc["domains"].values():
        matches = res["summary"]["rbdist_matches_prql_best"]
        assert set(matches) == {"1", "5"}
        n = len(res["tasks"])  # one run each
        assert all(v["choices"] == n for v in matches.values())
        line = ", ".join(f"{h} hidden {v['matches']}/{n}" for h, v in matches.items())
        assert f"matches PRQL's best prior: {line}" in md
    assert md.count("PRQL-RBDist's chosen source per hidden-unit count") == 2


def test_wall_time_per_part_in_json_and_report(tiny):
    out, doc = tiny
    parts = doc["seconds_per_part"]
    assert list(parts) == [
        "fire training", "fire compare", "fire figure",
        "grid training", "grid compare", "grid figure",
        "fire evaluation alternatives",
    ]  # fmt: skip
    assert all(v > 0 for v in parts.values())
    assert sum(parts.values()) <= doc["seconds"]
    md = (out / "report.md").read_text()
    for name, v in parts.items():
        assert f"| {name} | {v:,.1f} s |" in md


def test_every_long_part_reports_progress(tiny):
    assert tiny  # the fixture's run opened the counters
    runs = TINY["runs"]
    assert OPENED == [
        ("fire sources", 3), ("fire compare", runs),
        ("grid sources", 4), ("grid compare", runs),
        ("fire evaluation alternatives", runs * len(ALTERNATIVES)),
    ]  # fmt: skip
    assert UPDATES == dict(OPENED)  # each counter reaches its total


def test_every_alternative_is_measured(tiny):
    _, doc = tiny
    assert [(r["start"], r["eval_mode"]) for r in doc["alternatives"]] == list(ALTERNATIVES)


def test_paper_profile_uses_50_runs_and_50_random_goals():
    cfg = profile_configs("paper")
    assert cfg["fire"]["runs"] == 50 and cfg["grid"]["runs"] == 50
    assert len(set(cfg["grid"]["tasks"])) == 50


def test_unknown_profile_is_refused():
    with pytest.raises(InvalidParameterError, match="profile 'full'"):
        profile_configs("full")


def test_paper_timings_are_the_papers():
    assert PAPER_SECONDS["fire"]["prql_rbdist_500"] == 77.790
    assert PAPER_SECONDS["grid"]["prql_rbdist_1"] == 4.214
