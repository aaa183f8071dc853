"""The command line end to end on small settings, and its handling of bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from perturb_robot.cli import build_parser, main
from perturb_robot.learning import QLibrary


@pytest.fixture(scope="module")
def fire_lib(tmp_path_factory):
    path = tmp_path_factory.mktemp("lib") / "fire.npz"
    assert (
        main(["train", "--domain", "fire", "--episodes", "2000", "--seed", "5", "--out", str(path)])
        == 0
    )
    return path


def test_train_writes_a_loadable_library_and_json(tmp_path):
    out, js = tmp_path / "grid", tmp_path / "train.json"
    rc = main(
        [
            "train",
            "--domain",
            "grid",
            "--tasks",
            "0,0",
            "9,9",
            "--episodes",
            "300",
            "--out",
            str(out),
            "--json",
            str(js),
        ]
    )
    assert rc == 0
    lib = QLibrary.load(tmp_path / "grid.npz", domain="grid")
    assert lib.labels() == ["(0,0)", "(9,9)"]
    assert lib.meta["episodes"] == 300
    doc = json.loads(js.read_text())
    assert doc["tasks"] == ["(0,0)", "(9,9)"] and doc["episodes"] == 300


def test_compare_from_a_library_prints_writes_json_and_plot(fire_lib, tmp_path, capsys):
    js, png = tmp_path / "c.json", tmp_path / "c.png"
    rc = main(
        [
            "compare",
            "--library",
            str(fire_lib),
            "--tasks",
            "1,9",
            "9,2",
            "--runs",
            "2",
            "--episodes",
            "50",
            "--eval-episodes",
            "3",
            "--hidden",
            "1",
            "--jobs",
            "1",
            "--json",
            str(js),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "[1,9]" in text and "AdaPT >= Q-learning on" in text
    doc = json.loads(js.read_text())
    assert [t["task"] for t in doc["tasks"]] == [[1, 9], [9, 2]]
    assert doc["config"]["runs"] == 2 and doc["config"]["hidden"] == [1]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_json_equals_the_library_function(fire_lib, tmp_path):
    from perturb_robot.experiments.compare import CompareConfig, compare

    js = tmp_path / "c.json"
    main(
        [
            "compare",
            "--library",
            str(fire_lib),
            "--tasks",
            "4,4",
            "--runs",
            "1",
            "--episodes",
            "40",
            "--eval-episodes",
            "2",
            "--algorithms",
            "adapt",
            "q_learning",
            "--seed",
            "9",
            "--json",
            str(js),
        ]
    )
    direct = compare(
        CompareConfig(
            tasks=[(4, 4)],
            runs=1,
            episodes=40,
            eval_episodes=2,
            algorithms=("adapt", "q_learning"),
            seed=9,
        ),
        QLibrary.load(fire_lib),
    )
    assert json.loads(js.read_text())["tasks"] == json.loads(json.dumps(direct["tasks"]))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["compare", "--tasks", "10,0"], "wind=10 is out of range: expected 0..9"),
        (["compare", "--tasks", "3,-1"], "dryness=-1"),
        (["compare", "--tasks", "three,1"], "not of the form W,D"),
        (["compare", "--runs", "-3"], "runs=-3"),
        (["compare", "--episodes", "-1"], "episodes=-1"),
        (["compare", "--domain", "grid", "--tasks", "12,0"], "off the grid"),
        (["train", "--episodes", "0", "--out", "x.npz"], "episodes=0"),
        (["bench", "--only", "nope"], "unknown benchmark"),
    ],
)
def test_bad_values_exit_2_with_a_message_naming_them(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_compare_initial_states_by_name(fire_lib, tmp_path, capsys):
    js = tmp_path / "c.json"
    argv = ["compare", "--library", str(fire_lib), "--tasks", "4,4", "--runs", "1", "--episodes",
            "20", "--eval-episodes", "1", "--algorithms", "adapt", "--jobs", "1"]  # fmt: skip
    assert main([*argv, "--initial", "single", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["tasks"][0]["initial"] == [[1, 3, 0, 2, 3]]
    assert main([*argv, "--domain", "grid", "--initial", "single"]) == 2
    assert "fire domain only" in capsys.readouterr().err
    assert main([*argv, "--initial", "first"]) == 2
    assert "invalid choice: 'first'" in capsys.readouterr().err


def test_compare_off_a_terminal_reports_training_and_runs_as_lines(capsys):
    argv = ["compare", "--tasks", "4,4", "--runs", "2", "--episodes", "20", "--train-episodes",
            "300", "--eval-episodes", "1", "--algorithms", "adapt", "--jobs", "1"]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()  # captured: not a terminal
    assert any(x.startswith("fire sources: 3/3 sources (100 %),") for x in err)
    assert any(x.startswith("fire runs: 2/2 runs (100 %),") for x in err)


def test_unknown_domain_is_an_argparse_error(capsys):
    assert main(["compare", "--domain", "water"]) == 2
    assert "invalid choice: 'water'" in capsys.readouterr().err


def test_corrupt_library_file_is_refused(tmp_path, fire_lib, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(fire_lib.read_bytes()[:200])
    assert main(["compare", "--library", str(bad), "--runs", "1"]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err


def test_library_of_the_wrong_domain_is_refused(fire_lib, capsys):
    assert main(["compare", "--domain", "grid", "--library", str(fire_lib), "--runs", "1"]) == 2
    assert "a 'fire' library, but 'grid' was asked" in capsys.readouterr().err


def test_missing_library_file_is_refused(tmp_path, capsys):
    assert main(["compare", "--library", str(tmp_path / "none.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_reproduce_and_bench_parse():
    p = build_parser()
    a = p.parse_args(["reproduce", "--quick", "--out", "d"])
    assert a.quick and a.out == "d" and a.initial is None
    assert p.parse_args(["reproduce", "--initial", "single"]).initial == "single"
    b = p.parse_args(["bench", "--json", "b.json", "--only", "adapt_fire_2000"])
    assert b.json == "b.json" and b.only == ["adapt_fire_2000"]


def test_console_script_and_module_entry_point():
    for cmd in (
        ["perturb-robot", "--version"],
        [sys.executable, "-m", "perturb_robot", "--version"],
    ):
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        assert out.stdout.startswith("perturb-robot ")


def test_help_does_not_import_numba():
    code = (
        "import sys; from perturb_robot.cli import build_parser; build_parser(); "
        "print('numba' in sys.modules, 'matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_library_keeps_the_seed(fire_lib):
    lib = QLibrary.load(fire_lib)
    assert lib.meta["seed"] == 5 and np.isfinite(lib.Q).all()


def test_cli_partner_choices_are_the_team_partners():
    from perturb_robot.cli import PARTNER_CHOICES
    from perturb_robot.team.partners import PARTNER_TYPES

    assert PARTNER_CHOICES == PARTNER_TYPES


# --- one place maps every error to one line (issue 8) ---------------------------------------


@pytest.mark.parametrize(
    "exc, status, text",
    [
        (OSError(28, "No space left on device", "/x/r.json"), 2, "No space left on device: '/x/r"),
        (MemoryError("Unable to allocate 74.5 GiB"), 2, "out of memory (Unable to allocate"),
        (KeyboardInterrupt(), 130, "perturb-robot bench: interrupted"),
    ],
    ids=["oserror", "memoryerror", "interrupt"],
)
def test_main_maps_every_error_to_one_line(monkeypatch, capsys, exc, status, text):
    import perturb_robot.cli as cli

    def boom(args):
        try:
            raise ValueError("the cause, never shown")
        except ValueError:
            raise exc  # noqa: B904 - a chained error must still print as one line

    monkeypatch.setattr(cli, "cmd_bench", boom)
    assert main(["bench"]) == status
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and "cause" not in err


def test_a_multiline_message_prints_as_one_line(monkeypatch, capsys):
    import perturb_robot.cli as cli
    from perturb_robot.errors import LogFileError

    monkeypatch.setattr(cli, "cmd_bench", lambda a: (_ for _ in ()).throw(LogFileError("a\nb")))
    assert main(["bench"]) == 2
    assert capsys.readouterr().err == "perturb-robot bench: error: a b\n"


def test_usage_errors_are_one_line(capsys):
    assert main(["train", "--episodes", "1e10", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid int value: '1e10'" in err


def test_outputs_are_checked_before_the_work(tmp_path, capsys, monkeypatch):
    import perturb_robot.learning.warmup as warmup

    monkeypatch.setattr(warmup, "warm_up", lambda: pytest.fail("the work started"))
    (tmp_path / "d").mkdir()
    argv = ["train", "--out", str(tmp_path / "l"), "--json", str(tmp_path / "d"), "--episodes", "9"]
    assert main(argv) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
