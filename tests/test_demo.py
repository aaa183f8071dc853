"""The main job end to end (perturb_robot.tabletop.demo.run_demo and the ``demo`` command): train a
small robot,
run one embodied test round on the MuJoCo table, and write a decodable MP4 whose frame count
matches the simulated time, a PNG still and a summary of every step."""

from __future__ import annotations

import itertools
import json
import struct

import pytest

import perturb_robot.tabletop  # noqa: F401  (chooses MUJOCO_GL before MuJoCo loads)
from perturb_robot.cli import main

FPS = 12
STEP_KEYS = {
    "state",
    "robot_action",
    "human_action",
    "robot_press_registered",
    "human_press_registered",
    "next_state",
    "reward",
}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    pytest.importorskip("mujoco")
    pytest.importorskip("mink")
    pytest.importorskip("pinocchio")
    pytest.importorskip("imageio_ffmpeg")
    from perturb_robot.tabletop.demo import run_demo
    from perturb_robot.team.colearning import CoLearningConfig

    out = tmp_path_factory.mktemp("demo")
    cfg = CoLearningConfig(
        condition="perturbation-adapt",
        offline_episodes=20_000,
        round_episodes=5_000,
        decision_episodes=100,
    )
    summary = run_demo(out, cfg=cfg, fps=FPS)
    return out, summary


@pytest.mark.slow
def test_demo_writes_a_valid_mp4_with_the_expected_frames(demo) -> None:
    from perturb_robot.tabletop.render import count_frames

    out, summary = demo
    mp4 = out / "demo.mp4"
    assert mp4.is_file() and mp4.read_bytes()[4:8] == b"ftyp"
    decoded = count_frames(mp4)
    assert decoded == summary["video_frames"] == summary["video_frames_decoded"]
    assert decoded > 0
    expected = FPS * summary["simulated_seconds"]
    assert abs(decoded - expected) <= 2, (decoded, expected)
    assert summary["simulated_seconds"] == pytest.approx(summary["physics_steps"] * 0.002, abs=1e-6)


@pytest.mark.slow
def test_demo_writes_a_png_still(demo) -> None:
    out, _ = demo
    head = (out / "still.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    assert struct.unpack(">II", head[16:24]) == (640, 480)


@pytest.mark.slow
def test_demo_summary_has_every_step_and_every_press_registered(demo) -> None:
    out, summary = demo
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    for key in ("task", "team_reward", "video_frames", "steps"):
        assert key in on_disk
    assert on_disk["task"] == [9, 2]
    steps = on_disk["steps"]
    assert steps
    assert on_disk["team_reward"] == pytest.approx(sum(s["reward"] for s in steps))
    assert on_disk["lights_match_state"] is True
    names = ("A", "B", "C", "D", "E", "WAIT")
    for st in steps:
        assert STEP_KEYS <= set(st)
        assert len(st["state"]) == len(st["next_state"]) == 5
        assert st["robot_action"] in names and st["human_action"] in names
        if st["robot_action"] == "WAIT":
            assert st["robot_press_registered"] is None
        else:
            assert st["robot_press_registered"] is True, st
        if st["human_action"] == "WAIT":
            assert st["human_press_registered"] is None
        else:
            assert st["human_press_registered"] is True, st
    assert any(st["robot_action"] != "WAIT" for st in steps), "the robot pressed something"
    for a, b in itertools.pairwise(steps):
        assert b["state"] == a["next_state"]
    # the round ends at the goal (every fire out or burned) or at the horizon
    last = steps[-1]["next_state"]
    assert all(x in (0, 4) for x in last) or len(steps) == 30


def test_demo_command_rejects_an_out_of_range_wind(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc = main(["demo", "--task", "10,2", "--out", str(tmp_path / "demo")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "wind=10" in err and "demo" in err
    assert not (tmp_path / "demo").exists(), "nothing trained or written"


def test_demo_command_rejects_a_malformed_task(capsys) -> None:
    assert main(["demo", "--task", "9"]) == 2
    assert "W,D" in capsys.readouterr().err
