"""The session's two roles (perturb_robot.team.roles): one participant who decides and answers,
any list of embodiments that show the state and perform the presses — called side by side, never
wrapped, so no hook is lost."""

from __future__ import annotations

import pytest

from perturb_robot.errors import PerturbRobotError
from perturb_robot.team.colearning import CoLearningConfig
from perturb_robot.team.log import read_log
from perturb_robot.team.partners import make_partner
from perturb_robot.team.roles import Embodiment, Team
from perturb_robot.team.session import SimulatedIO, run_session

SMALL = {"offline_episodes": 2000, "round_episodes": 200, "decision_episodes": 20,
         "horizon_rounds": 3, "test_tasks": ((9, 2),)}  # fmt: skip


class Recorder(Embodiment):
    def __init__(self, name: str, calls: list, fail_at: int | None = None) -> None:
        self.name, self.calls, self.fail_at, self.performed = name, calls, fail_at, 0

    def introduce(self, text):
        self.calls.append((self.name, "introduce"))

    def round_started(self, rnd, task, state):
        self.calls.append((self.name, "round_started", rnd.session, state))

    def perform(self, state, a_h, a_r):
        self.performed += 1
        if self.fail_at is not None and self.performed == self.fail_at:
            raise PerturbRobotError(f"{self.name}: the press did not register")
        self.calls.append((self.name, "perform", state, a_h, a_r))
        return {"pressed": [a_h, a_r]}

    def step_done(self, task, result, texts):
        self.calls.append((self.name, "step_done", result.next_state))

    def round_finished(self, rnd, team_reward, steps):
        self.calls.append((self.name, "round_finished", rnd.session, steps))


def _run(tmp_path, embodiments, pid="R1"):
    cfg = CoLearningConfig(condition="perturbation-adapt", **SMALL)
    who = SimulatedIO(make_partner("rational"), seed=0)
    path = tmp_path / f"{pid}.jsonl"
    run_session(pid, "perturbation-adapt", who, path, embodiments=embodiments, cfg=cfg,
                practice=False)  # fmt: skip
    return read_log(path)


def test_every_embodiment_sees_every_step_and_reports_under_its_name(tmp_path):
    calls: list = []
    records = _run(tmp_path, [Recorder("board", calls), Recorder("arm", calls)])
    steps = [r for r in records if r["kind"] == "step"]
    assert steps
    for r in steps:
        a_h, a_r = r["joint_action"]
        assert r["embodiment"] == {"board": {"pressed": [a_h, a_r]}, "arm": {"pressed": [a_h, a_r]}}
    for name in ("board", "arm"):
        mine = [c for c in calls if c[0] == name]
        assert [c[1] for c in mine].count("perform") == len(steps)
        assert [c[1] for c in mine].count("step_done") == len(steps)
        assert mine[0][1] == "introduce"
    # Side by side, in list order: the board performs before the arm, every step.
    performs = [c[0] for c in calls if c[1] == "perform"]
    assert performs == ["board", "arm"] * len(steps)
    # The state each embodiment showed after a step is the state the MDP logged.
    shown = [c[2] for c in calls if c[0] == "arm" and c[1] == "step_done"]
    assert shown == [r["next_state_index"] for r in steps]


def test_a_failed_press_stops_the_round_and_the_mdp_does_not_step(tmp_path):
    calls: list = []
    with pytest.raises(PerturbRobotError, match="did not register"):
        _run(tmp_path, [Recorder("board", calls, fail_at=4)], pid="R2")
    records = read_log(tmp_path / "R2.jsonl")
    steps = [r for r in records if r["kind"] == "step"]
    assert len(steps) == 3  # the fourth joint action was refused before the MDP stepped
    stopped = [r for r in records if r["kind"] == "event" and "round stopped" in r["message"]]
    assert len(stopped) == 1 and "did not register" in stopped[0]["message"]


def test_no_embodiment_means_the_abstract_task(tmp_path):
    records = _run(tmp_path, [], pid="R3")
    assert all("embodiment" not in r for r in records if r["kind"] == "step")


def test_two_embodiments_cannot_share_a_name():
    with pytest.raises(ValueError, match="share a name"):
        Team(SimulatedIO(make_partner("random")), [Recorder("x", []), Recorder("x", [])])
