"""The main job: the robot learns with a simulated partner the way the study's perturbation-AdaPT
teams did (§7.2) — on the same session runner as every participant — and the test task is
embodied on the MuJoCo table, writing ``demo.mp4`` (640×480), ``still.png`` and ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from perturb_robot.domains.fire import WAIT, FireTask
from perturb_robot.outputs import write_json
from perturb_robot.tabletop.embodiment import TabletopEmbodiment
from perturb_robot.tabletop.render import count_frames, save_png
from perturb_robot.team.colearning import CoLearningConfig
from perturb_robot.team.log import read_log
from perturb_robot.team.partners import make_partner
from perturb_robot.team.roles import Embodiment
from perturb_robot.team.session import SimulatedIO, run_session

#: The files the demo writes in its folder (name -> what an earlier one is).
FILES = {"demo.mp4": "video", "still.png": "figure", "summary.json": "json"}


class _StillPicker(Embodiment):
    """Marks the frame of the robot's first press (its finger on the button) for the still."""

    name = "still"

    def __init__(self, table: TabletopEmbodiment, fps: int) -> None:
        self.table, self.fps = table, fps
        self.target: int | None = None

    def perform(self, state: int, human_action: int, robot_action: int) -> None:
        if self.target is None and robot_action != WAIT and self.table._on:
            self.target = self.table.frames + int(0.72 * self.fps)


class _Rounds(Embodiment):
    """Says which round runs (training is simulated, the test task embodied) and when the test
    began."""

    name = "rounds"

    def __init__(self, cfg: CoLearningConfig, label: str, fps: int, say) -> None:
        self.cfg, self.label, self.fps, self.say = cfg, label, fps, say
        self.test_started: float | None = None

    def round_started(self, rnd, task, state) -> None:
        if rnd.test:
            self.test_started = time.perf_counter()
            self.say(f"test task {self.label} on the table (rendering {self.fps} fps)")
        else:
            self.say(f"{rnd.session} round {rnd.round}: {self.cfg.round_episodes:,} episodes, "
                     "then a round with the partner")  # fmt: skip


def run_demo(
    out_dir: str | Path = "out/demo",
    *,
    task: tuple[int, int] = (9, 2),
    partner: str = "rational",
    seed: int = 0,
    cfg: CoLearningConfig | None = None,
    fps: int = 24,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run the whole demo; returns the summary (also written to ``summary.json``)."""
    t_start = time.perf_counter()
    true_task = FireTask(*task)  # validates
    cfg = dataclasses.replace(
        cfg or CoLearningConfig(),
        condition="perturbation-adapt",
        test_tasks=((int(task[0]), int(task[1])),),
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames: dict[str, np.ndarray] = {}

    def grab(img: np.ndarray) -> None:
        frames["last"] = img
        if still.target is not None and table.frames >= still.target and "press" not in frames:
            frames["press"] = img  # the first robot press, finger on its button

    def say(msg: str) -> None:
        if progress:
            progress(msg)

    table = TabletopEmbodiment(
        video=str(out / "demo.mp4"),
        fps=fps,
        on_frame=grab,
        active=lambda rnd: rnd.test,  # training is simulated; the test task is embodied
    )
    still = _StillPicker(table, fps)
    rounds = _Rounds(cfg, true_task.task_label(), fps, say)

    with tempfile.TemporaryDirectory(prefix="perturb-robot-demo-") as tmp:
        log = Path(tmp) / "demo.jsonl"
        try:
            run_session(
                "demo",
                cfg.condition,
                SimulatedIO(make_partner(partner), seed=seed),
                log,
                embodiments=[rounds, still, table],
                cfg=cfg,
                seed=seed,
                practice=False,
                progress=say,
            )
        finally:
            table.close()
        records = read_log(log)
    steps = [r for r in records if r["kind"] == "step" and r["session"].startswith("test")]
    names = true_task.action_names
    steps_out = []
    for r in steps:
        emb = r.get("embodiment", {}).get("tabletop", {})
        steps_out.append(
            {
                "state": r["state"],
                "initiator": r["initiator"],
                "messages": [m.get("text", m["type"]) for m in r["messages"]],
                "robot_action": names[r["joint_action"][1]],
                "human_action": names[r["joint_action"][0]],
                "robot_press_registered": emb.get("robot_press_registered"),
                "human_press_registered": emb.get("human_press_registered"),
                "press_attempts": emb.get("attempts"),
                "next_state": r["next_state"],
                "reward": r["reward"],
                "decision_seconds": r.get("decision_seconds"),
            }
        )
    if "last" in frames:
        save_png(frames.get("press", frames["last"]), out / "still.png")
    summary = {
        "task": [int(task[0]), int(task[1])],
        "partner": partner,
        "team_reward": float(sum(s["reward"] for s in steps_out)),
        "video_frames": table.frames,
        "video_frames_decoded": count_frames(out / "demo.mp4"),
        "lights_match_state": all(table.lights_checked),
        "physics_steps": table.table.physics_steps,
        "simulated_seconds": float(table.table.scene.data.time),
        "seconds": {
            "training": (rounds.test_started or time.perf_counter()) - t_start,
            "total": time.perf_counter() - t_start,
        },
        "steps": steps_out,
    }
    write_json(out / "summary.json", summary)
    return summary
