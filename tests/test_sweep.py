"""The communication-threshold sweep (§6.2.1, Fig. 10, Tables 1–4) on small settings: its
configuration, the JSON it returns, the tables, the plot, and `perturb-robot sweep-comm`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perturb_robot.cli import main
from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.sweep import (
    HUMAN_CONTROL,
    ROBOT_CONTROL,
    THRESHOLDS,
    SweepConfig,
    control_tables,
    count_tasks,
    format_sweep,
    format_tables,
    outcome,
    plot_sweep,
    sweep_comm,
)
from perturb_robot.learning import QLibrary, train_library
from perturb_robot.team.protocol import ProtocolOptions

TASKS = [(2, 9), (9, 2)]


@pytest.fixture(scope="module")
def library():
    return train_library([FireTask(0, 0), FireTask(5, 0), FireTask(0, 5)], 3000)


@pytest.fixture(scope="module")
def doc(library):
    return sweep_comm(SweepConfig(tasks=TASKS, runs=2, episodes=50), library)


def small(**kw) -> SweepConfig:
    return SweepConfig(**{"tasks": TASKS, "runs": 2, "episodes": 50, **kw})


# --- configuration --------------------------------------------------------------------------


def test_defaults_are_the_papers():
    cfg = SweepConfig()
    assert cfg.partner == "random"
    assert cfg.thresholds == THRESHOLDS == (0.0, 2.0, 5.0, 10.0)
    assert len(cfg.tasks) == 10 and cfg.runs == 50 and cfg.episodes == 2000
    conds = cfg.conditions()
    assert len(conds) == 16 and len(set(conds)) == 16
    assert conds[0] == ROBOT_CONTROL == (0.0, 0.0) and conds[-1] == HUMAN_CONTROL == (10.0, 10.0)
    assert conds[:4] == [(0.0, 0.0), (0.0, 2.0), (0.0, 5.0), (0.0, 10.0)]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"partner": "clairvoyant"}, "unknown partner 'clairvoyant'"),
        ({"thresholds": (0.0, -1.0)}, "threshold=-1.0"),
        ({"thresholds": (float("nan"),)}, "threshold"),
        ({"thresholds": ("x",)}, "not a number"),
        ({"runs": 0}, "runs"),
        ({"episodes": -3}, "episodes"),
        ({"tasks": [(10, 0)]}, "wind"),
        ({"learning": "telepathy"}, "learning='telepathy'"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(InvalidParameterError, match=match):
        SweepConfig(**kw)


# --- the sweep ------------------------------------------------------------------------------


def test_json_shape(doc, library):
    assert doc["partner"] == "random"
    assert [t["task"] for t in doc["tasks"]] == [[2, 9], [9, 2]]
    assert [t["label"] for t in doc["tasks"]] == ["[2,9]", "[9,2]"]
    for t in doc["tasks"]:
        conds = t["conditions"]
        assert len(conds) == 16
        assert [(c["eps_sugg"], c["eps_acc"]) for c in conds] == SweepConfig().conditions()
        for c in conds:
            assert set(c) >= {"eps_sugg", "eps_acc", "mean", "std"}
            assert np.isfinite(c["mean"]) and c["mean"] < 0 and c["std"] >= 0
        assert set(t) >= {"mean", "std_across_conditions", "cv", "adaptive"}
        assert set(t["adaptive"]) == {"mean", "std", "se"}
        for c in conds:
            assert c["se"] == pytest.approx(c["std"] * np.sqrt(2) / np.sqrt(2 * 1))  # ddof=1, n=2
        assert t["robot_minus_human"]["outcome"] in ("win", "tie", "loss")
    cfg = doc["config"]
    assert cfg["runs"] == 2 and cfg["episodes"] == 50 and cfg["seed"] == 0
    assert cfg["thresholds"] == list(THRESHOLDS) and cfg["start"] == "random"
    assert cfg["sources"] == library.labels()
    json.dumps(doc, allow_nan=False)  # JSON-ready


def test_cv_and_summaries_recomputed_from_the_json(doc):
    cvs = []
    for t in doc["tasks"]:
        means = np.array([c["mean"] for c in t["conditions"]])
        assert t["mean"] == pytest.approx(means.mean())
        assert t["std_across_conditions"] == pytest.approx(means.std(ddof=1))
        assert t["cv"] == pytest.approx(means.std(ddof=1) / abs(means.mean()))
        cvs.append(t["cv"])
        by = {(c["eps_sugg"], c["eps_acc"]): c["mean"] for c in t["conditions"]}
        assert t["robot_control"] == by[(0.0, 0.0)]
        assert t["human_control"] == by[(10.0, 10.0)]
    assert doc["cv"] == pytest.approx(np.mean(cvs))
    assert doc["robot_at_least_human"] == sum(
        t["robot_control"] >= t["human_control"] for t in doc["tasks"]
    )


def test_same_seed_same_result_other_seed_other_result(doc, library):
    assert sweep_comm(small(), library) == doc
    assert sweep_comm(small(seed=1), library) != doc


def test_conditions_share_random_streams(library):
    """Common random numbers: identical thresholds give identical rewards, run by run."""
    d = sweep_comm(small(thresholds=(5.0, 5.0), adaptive=False), library)
    for t in d["tasks"]:
        assert len(t["conditions"]) == 4
        assert len({(c["mean"], c["std"]) for c in t["conditions"]}) == 1
        assert t["std_across_conditions"] == 0.0 and t["cv"] == 0.0
        assert "adaptive" not in t
        # (0, 0) and (10, 10) are not among the conditions
        assert "robot_control" not in t and "human_control" not in t
    assert "robot_at_least_human" not in d


def test_one_threshold_one_run(library):
    d = sweep_comm(small(tasks=[(2, 9)], runs=1, thresholds=(2.0,)), library)
    (t,) = d["tasks"]
    assert len(t["conditions"]) == 1 and t["conditions"][0]["std"] == 0.0
    assert t["std_across_conditions"] == 0.0
    assert d["cv"] == 0.0


@pytest.mark.parametrize("learning", ["with_partner", "alone"])
def test_learning_modes(library, learning):
    d = sweep_comm(small(tasks=[(2, 9)], runs=1, learning=learning), library)
    assert d["config"]["learning"] == learning
    assert len(d["tasks"][0]["conditions"]) == 16
    assert d == sweep_comm(small(tasks=[(2, 9)], runs=1, learning=learning), library)


def test_learning_with_the_partner_is_the_default(doc, library):
    assert SweepConfig().learning == "with_partner"
    assert doc["config"]["learning"] == "with_partner"
    alone = sweep_comm(small(learning="alone"), library)
    assert alone["tasks"] != doc["tasks"]


def test_progress_counts_runs(library):
    ticks = []
    sweep_comm(small(runs=3, tasks=[(2, 9)]), library, progress=ticks.append)
    assert ticks == [1, 1, 1]


@pytest.mark.parametrize("partner", ["rational", "semi-rational", "noisy-rational"])
def test_other_partners(library, partner):
    d = sweep_comm(small(partner=partner, tasks=[(9, 2)], runs=1), library)
    assert d["partner"] == partner and len(d["tasks"][0]["conditions"]) == 16


def test_the_library_needs_no_local_q(library):
    """Issue 9: the local value comes from the joint Q (or a table started from it)."""
    bare = QLibrary(library.domain, library.tasks, library.Q, None, library.meta)
    assert sweep_comm(small(tasks=[(2, 9)], runs=1), bare) == sweep_comm(
        small(tasks=[(2, 9)], runs=1), library
    )


@pytest.mark.parametrize("local", ["max", "expected", "stored"])
@pytest.mark.parametrize("learning", ["with_partner", "alone"])
def test_every_local_value_runs_and_is_recorded(library, local, learning):
    cfg = small(tasks=[(2, 9)], runs=1, learning=learning,
                protocol=ProtocolOptions(local_value=local))  # fmt: skip
    d = sweep_comm(cfg, library)
    assert d["config"]["protocol"]["local_value"] == local
    assert all(np.isfinite(c["mean"]) for c in d["tasks"][0]["conditions"])


def test_the_local_value_changes_what_the_team_does(library):
    docs = [sweep_comm(small(tasks=[(2, 9)], protocol=ProtocolOptions(local_value=m)), library)
            for m in ("max", "expected")]  # fmt: skip
    assert docs[0]["tasks"] != docs[1]["tasks"]


def test_line4_answered_is_an_option_of_the_sweep(library):
    a = sweep_comm(small(tasks=[(9, 2)], runs=1), library)
    b = sweep_comm(small(tasks=[(9, 2)], runs=1, protocol=ProtocolOptions(line4="answered")),
                   library)  # fmt: skip
    assert a["config"]["protocol"]["line4"] == "auto"
    assert b["config"]["protocol"]["line4"] == "answered"
    assert a["tasks"] != b["tasks"]


def test_protocol_must_be_protocol_options():
    with pytest.raises(InvalidParameterError, match="protocol"):
        SweepConfig(protocol={"local_value": "max"})
    with pytest.raises(InvalidParameterError, match="local_value='mean'"):
        ProtocolOptions(local_value="mean")


def test_sweep_leaves_the_library_unchanged(library):
    Q, Qr = library.Q.copy(), library.Q_local.copy()
    sweep_comm(small(tasks=[(2, 9)], runs=1), library)
    np.testing.assert_array_equal(library.Q, Q)
    np.testing.assert_array_equal(library.Q_local, Qr)


# --- tables, text, plot ---------------------------------------------------------------------


def test_control_tables(doc, library):
    other = sweep_comm(small(partner="rational"), library)
    tables = control_tables([doc, other])
    assert set(tables) == {
        "control_random",
        "control_rational",
        "partners_robot_control",
        "partners_human_control",
        "counts",
    }
    assert tables["control_random"] == {
        "robot": [t["robot_control"] for t in doc["tasks"]],
        "human": [t["human_control"] for t in doc["tasks"]],
        "robot_se": [t["robot_control_se"] for t in doc["tasks"]],
        "human_se": [t["human_control_se"] for t in doc["tasks"]],
    }
    c = tables["counts"]
    assert set(c) == {
        "robot_vs_human_random",
        "robot_vs_human_rational",
        "rational_vs_random_robot_control",
        "rational_vs_random_human_control",
    }
    assert c["robot_vs_human_random"] == doc["robot_vs_human"]
    pairs = zip(doc["tasks"], other["tasks"], strict=True)
    d = [b["human_control"] - a["human_control"] for a, b in pairs]
    assert c["rational_vs_random_human_control"]["k"] == sum(x >= 0 for x in d)
    assert tables["partners_robot_control"] == {
        "random": [t["robot_control"] for t in doc["tasks"]],
        "rational": [t["robot_control"] for t in other["tasks"]],
    }
    assert tables["partners_human_control"]["rational"] == [
        t["human_control"] for t in other["tasks"]
    ]


def test_format_sweep(doc):
    text = format_sweep(doc)
    assert "threshold sweep, random partner (2 runs)" in text
    assert "[2,9]" in text and "[9,2]" in text
    assert f"{100 * doc['cv']:.1f} %" in text
    assert f"on {doc['robot_at_least_human']}/2 tasks" in text


def test_format_tables(doc, library):
    other = sweep_comm(small(partner="rational"), library)
    text = format_tables([doc, other])
    for n in (1, 2, 3, 4):
        assert f"Table {n}:" in text
    k = doc["robot_at_least_human"]
    assert f"Table 1: random partner — robot control >= human on {k}/2 tasks" in text
    assert "Table 3: dominant robot" in text and "Table 4: dominant human" in text
    c = doc["robot_vs_human"]
    assert f"{c['wins']} wins, {c['ties']} ties, {c['losses']} losses" in text
    assert "± SE" in text and "rational >= random on" in text
    one = format_tables([doc])
    assert "Table 1:" in one and "Table 2:" not in one


def test_plot_sweep_writes_a_png(doc, tmp_path):
    path = plot_sweep([doc, doc], tmp_path / "sub" / "fig10.png")
    assert path == tmp_path / "sub" / "fig10.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- the CLI --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lib_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweeplib") / "fire.npz"
    assert main(["train", "--episodes", "3000", "--out", str(path)]) == 0
    return path


def test_cli_sweep_comm_end_to_end(lib_file, tmp_path, capsys):
    js, png = tmp_path / "sweep.json", tmp_path / "sweep.png"
    argv = [
        "sweep-comm",
        "--tasks",
        "2,9",
        "--runs",
        "1",
        "--episodes",
        "50",
        "--library",
        str(lib_file),
        "--json",
        str(js),
        "--plot",
        str(png),
    ]
    assert main([*argv, "--jobs", "1"]) == 0
    captured = capsys.readouterr()
    out = captured.out
    # stderr is no terminal here: the progress is a line (what, done/total, elapsed), not a bar
    assert "sweep random: 1/1 runs (100 %)" in captured.err and "done" in captured.err
    assert "threshold sweep, random partner (1 runs)" in out
    assert "Table 1: random partner" in out
    assert f"wrote {js}" in out and f"wrote {png}" in out
    d = json.loads(js.read_text())
    assert d["partner"] == "random"
    assert len(d["tasks"]) == 1 and d["tasks"][0]["task"] == [2, 9]
    assert len(d["tasks"][0]["conditions"]) == 16
    assert set(d["tasks"][0]["conditions"][0]) >= {"eps_sugg", "eps_acc", "mean"}
    assert d["cv"] == pytest.approx(d["tasks"][0]["cv"])
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the CLI's JSON is the library function's result
    lib = QLibrary.load(lib_file, domain="fire")
    assert d == json.loads(
        json.dumps(sweep_comm(SweepConfig(tasks=[(2, 9)], runs=1, episodes=50), lib))
    )


def test_cli_sweep_comm_two_partners(lib_file, tmp_path):
    js = tmp_path / "sweep.json"
    argv = [
        "sweep-comm",
        "--tasks",
        "9,2",
        "--runs",
        "1",
        "--episodes",
        "50",
        "--partner",
        "random",
        "rational",
        "--library",
        str(lib_file),
        "--json",
        str(js),
    ]
    assert main(argv) == 0
    d = json.loads(js.read_text())
    assert [p["partner"] for p in d["partners"]] == ["random", "rational"]
    assert set(d["tables"]) == {
        "control_random",
        "control_rational",
        "partners_robot_control",
        "partners_human_control",
        "counts",
    }
    assert d["tables"] == json.loads(json.dumps(control_tables(d["partners"])))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--runs", "0"], "runs=0"),
        (["--episodes", "-1"], "episodes=-1"),
        (["--tasks", "10,0"], "wind"),
        (["--tasks", "nonsense"], "nonsense"),
    ],
)
def test_cli_sweep_comm_bad_input_exits_2(lib_file, extra, message, capsys):
    rc = main(["sweep-comm", "--library", str(lib_file), *extra])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_cli_sweep_comm_missing_library_exits_2(tmp_path, capsys):
    rc = main(["sweep-comm", "--tasks", "2,9", "--library", str(tmp_path / "none.npz")])
    assert rc == 2
    assert "none.npz" in capsys.readouterr().err


# --- statistics -----------------------------------------------------------------------------


def test_outcome_at_two_standard_errors():
    assert outcome(5.0, 2.0) == "win" and outcome(-5.0, 2.0) == "loss"
    assert outcome(4.0, 2.0) == "tie" and outcome(-4.0, 2.0) == "tie"
    assert outcome(0.1, 0.0) == "win" and outcome(0.0, 0.0) == "tie"


def test_count_tasks_counts_splits_and_carries_a_standard_error():
    c = count_tasks([10.0, 0.5, -0.5, -10.0, 0.0], [1.0, 1.0, 1.0, 1.0, 0.0])
    assert (c["k"], c["n"]) == (3, 5)  # >= 0, as the paper's "equal or better"
    assert (c["wins"], c["ties"], c["losses"]) == (1, 3, 1)
    # Φ(10)≈1, Φ(.5)=.691, Φ(-.5)=.309, Φ(-10)≈0, certain: SE² = 2 · .691 · .309
    assert c["k_se"] == pytest.approx(np.sqrt(2 * 0.6915 * 0.3085), abs=1e-3)
    assert count_tasks([1.0, -1.0], [0.0, 0.0])["k_se"] == 0.0


def test_robot_vs_human_is_the_paired_difference(doc):
    for t in doc["tasks"]:
        rh = t["robot_minus_human"]
        assert rh["mean"] == pytest.approx(t["robot_control"] - t["human_control"])
        assert rh["outcome"] == outcome(rh["mean"], rh["se"])
    c = doc["robot_vs_human"]
    assert c["wins"] + c["ties"] + c["losses"] == c["n"] == len(doc["tasks"])
    assert doc["robot_at_least_human"] == c["k"]
    assert doc["cv_se"] is not None and doc["cv_se"] >= 0
