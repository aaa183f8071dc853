"""The command line's options come from the configuration dataclasses (perturb_robot.options):
names, defaults and help have one source, and what the command line gives reaches the config."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from perturb_robot.cli import build_parser
from perturb_robot.experiments.config import CompareConfig, SweepConfig
from perturb_robot.learning.params import QParams, RBMParams
from perturb_robot.options import from_args
from perturb_robot.team.config import CoLearningConfig, ProtocolOptions

COMMANDS = {"compare": CompareConfig, "sweep-comm": SweepConfig, "session": CoLearningConfig,
            "study": CoLearningConfig, "serve": CoLearningConfig}  # fmt: skip
REQUIRED = {"session": ["--participant", "P1"]}


def _parse(command: str, *argv: str):
    return build_parser().parse_args([command, *REQUIRED.get(command, []), *argv])


def _flags(cls: type, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cls):
        opt = f.metadata.get("perturb_robot.option")
        if opt is None:
            continue
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default):
            out += _flags(type(default), prefix + opt.prefix)
        else:
            out.append(opt.flag or "--" + prefix + f.name.replace("_", "-"))
    return out


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_config_option_is_on_its_command(command):
    helped = build_parser()._subparsers._group_actions[0].choices[command].format_help()  # type: ignore[union-attr]
    skip = {"--partner"} if command == "sweep-comm" else set()
    missing = [f for f in _flags(COMMANDS[command]) if f not in helped and f not in skip]
    assert not missing, missing


def test_no_options_give_the_dataclass_defaults():
    assert from_args(CompareConfig, _parse("compare")) == CompareConfig(runs=5)  # compare's own
    assert from_args(SweepConfig, _parse("sweep-comm")) == SweepConfig()
    assert from_args(CoLearningConfig, _parse("session")) == CoLearningConfig()


def test_given_options_reach_the_config_nested_ones_too():
    a = _parse("compare", "--domain", "grid", "--tasks", "9,9", "0,9", "--hidden", "3", "7",
               "--alpha", "0.2", "--rbm-epochs", "3", "--rbm-learning-rate", "0.05",
               "--eval-mode", "online", "--seed", "4")  # fmt: skip
    cfg = from_args(CompareConfig, a)
    assert cfg.domain == "grid" and cfg.tasks == [(9, 9), (0, 9)] and cfg.hidden == (3, 7)
    assert cfg.params == QParams(alpha=0.2)
    assert cfg.rbm == RBMParams(epochs=3, learning_rate=0.05)
    assert cfg.eval_mode == "online" and cfg.seed == 4 and cfg.runs == 5
    s = from_args(SweepConfig, _parse("sweep-comm", "--no-adaptive", "--line4", "answered",
                                      "--thresholds", "0", "10", "--tasks", "2,9"))  # fmt: skip
    assert not s.adaptive and s.thresholds == (0.0, 10.0) and s.tasks == [(2, 9)]
    assert s.protocol == ProtocolOptions(line4="answered")


def test_quick_is_a_base_the_options_override():
    from perturb_robot.cli import QUICK, _colearning

    a = _parse("session", "--quick", "--round-episodes", "7", "--decision", "once_per_task")
    cfg = _colearning(a, "procedural-q")
    assert cfg.condition == "procedural-q" and cfg.round_episodes == 7
    assert cfg.offline_episodes == QUICK["offline_episodes"] and cfg.decision == "once_per_task"


def test_help_shows_the_dataclass_defaults():
    text = build_parser()._subparsers._group_actions[0].choices["compare"].format_help()  # type: ignore[union-attr]
    assert f"(default: {QParams().alpha})" in text and "(default: 1 5 100 500)" in text
    assert "--rbm-momentum" in text and f"(default: {RBMParams().momentum})" in text


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["compare", "--alpha", "fast"], "argument --alpha: 'fast' is not a number"),
        (["compare", "--tasks", "2;9"], "'2;9' is not of the form W,D"),
        (["compare", "--alpha", "2"], "--alpha: alpha=2"),  # the dataclass's check, one line
        (["sweep-comm", "--seed", "-1"], "-1 is negative"),
        (["compare", "--rbm-epochs", "0", "--runs", "1"], "--rbm-epochs: epochs=0"),
        (["study", "--horizon-rounds", "0"], "--horizon-rounds: horizon_rounds=0"),
        (["compare", "--rbm-momentum", "2"], "--rbm-momentum: momentum=2.0 is out of range"),
        (["compare", "--tasks", "1,1", "1,1"], "task [1, 1] is listed twice"),
        (["sweep-comm", "--tasks", "5,5", "5,5"], "task [5, 5] is listed twice"),
        (["compare", "--jobs", "0"], "--jobs=0 must be >= 1"),  # before any training line
    ],
)
def test_bad_option_is_one_line_and_exit_2(argv, says, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "perturb_robot", *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert says in lines[0]
    assert not list(tmp_path.iterdir())


def test_sweep_initial_and_rbdist_source_reach_their_configs():
    s = from_args(SweepConfig, _parse("sweep-comm", "--initial", "per_task"))
    assert s.initial == "per_task"
    c = from_args(CompareConfig, _parse("compare", "--rbdist-source", "trajectories"))
    assert c.rbdist_source == "trajectories"
    with pytest.raises(Exception, match="initial='first'"):
        SweepConfig(initial="first")
