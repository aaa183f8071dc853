"""The main job: train the robot with a simulated partner (perturbation-AdaPT, §7.2), then run one
test task embodied on the MuJoCo table, writing ``demo.mp4`` (640×480), ``still.png`` and
``summary.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from perturb_robot.domains.fire import DEFAULT_INITIAL, FireTask, decode_fire
from perturb_robot.tabletop.embodiment import TabletopIO
from perturb_robot.tabletop.render import count_frames, save_png
from perturb_robot.team.colearning import (
    CoLearningConfig,
    Robot,
    Round,
    approximate_model,
    offline_base,
    play_round,
    round_seed,
    training_schedule,
)
from perturb_robot.team.partners import make_partner
from perturb_robot.team.protocol import FixedThresholds
from perturb_robot.team.session import SimulatedIO


def train_robot(cfg: CoLearningConfig, partner_kind: str, seed: int, progress=None) -> Robot:
    """Offline base Q, then the six training rounds with the simulated partner (not embodied)."""
    if progress:
        progress(f"offline base Q: {cfg.offline_episodes:,} episodes")
    robot = Robot(cfg.condition, *offline_base(cfg.offline_episodes, params=cfg.params, seed=seed))
    partner = make_partner(partner_kind)
    for i, rnd in enumerate(training_schedule(cfg.condition)):
        if progress:
            progress(
                f"{rnd.session} round {rnd.round}: {cfg.round_episodes:,} episodes, then a "
                "round with the partner"
            )
        model = FireTask(
            *approximate_model(
                rnd.task, cfg.model_noise, np.random.default_rng(round_seed(seed, i))
            )
        )
        robot.active = rnd.variant
        robot.simulate(model, cfg.round_episodes, cfg.params, round_seed(seed, i, -2))
        play_round(
            FireTask(*rnd.task), robot, partner, rnd, cfg, model=model, seed=round_seed(seed, i, -1)
        )
    return robot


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
    cfg = cfg or CoLearningConfig(condition="perturbation-adapt")
    true_task = FireTask(*task)  # validates
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = train_robot(cfg, partner, seed, progress)
    t_train = time.perf_counter() - t_start
    if progress:
        progress(f"test task {true_task.task_label()} on the table (rendering {fps} fps)")
    still: dict = {"target": None}

    def grab(img: np.ndarray) -> None:
        still["last"] = img
        if still["target"] is not None and io.frames >= still["target"] and "press" not in still:
            still["press"] = img  # the first robot press, finger on its button

    io = TabletopIO(
        SimulatedIO(make_partner(partner), seed=seed),
        video=str(out / "demo.mp4"),
        fps=fps,
        on_frame=grab,
    )
    rnd = Round("test-1", 1, (int(task[0]), int(task[1])), -1, True, DEFAULT_INITIAL)
    model = FireTask(
        *approximate_model(rnd.task, cfg.model_noise, np.random.default_rng(round_seed(seed, 99)))
    )
    steps_out = []

    def perform(state: int, a_h: int, a_r: int) -> dict:
        if still["target"] is None and a_r != 5:
            still["target"] = io.frames + int(0.72 * fps)
        return io.perform(state, a_h, a_r)

    def on_step(res) -> None:
        emb = res.embodiment or {}
        steps_out.append(
            {
                "state": list(decode_fire(res.state)),
                "initiator": res.exchange.initiator,
                "messages": [m.text(true_task.action_names) for m in res.exchange.messages],
                "robot_action": true_task.action_names[res.exchange.robot_action],
                "human_action": true_task.action_names[res.exchange.human_action],
                "robot_press_registered": emb.get("robot_press_registered"),
                "human_press_registered": emb.get("human_press_registered"),
                "press_attempts": emb.get("attempts"),
                "next_state": list(decode_fire(res.next_state)),
                "reward": res.reward,
                "decision_seconds": res.decision_seconds,
            }
        )
        texts = [m.text(true_task.action_names) for m in res.exchange.messages]
        io.step_done(true_task, res, texts)

    io.round_started(rnd, true_task, true_task.initial_states()[0])
    play_round(
        true_task,
        robot,
        io.partner,
        rnd,
        cfg,
        model=model,
        seed=round_seed(seed, 98),
        thresholds=FixedThresholds(),
        on_step=on_step,
        execute=perform,
    )
    frames = io.close()
    if "last" in still:
        save_png(still.get("press", still["last"]), out / "still.png")
    summary = {
        "task": list(rnd.task),
        "partner": partner,
        "team_reward": float(sum(s["reward"] for s in steps_out)),
        "video_frames": frames,
        "video_frames_decoded": count_frames(out / "demo.mp4"),
        "lights_match_state": all(io.lights_checked),
        "physics_steps": io.table.physics_steps,
        "simulated_seconds": float(io.table.scene.data.time),
        "seconds": {"training": t_train, "total": time.perf_counter() - t_start},
        "steps": steps_out,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
