"""Tabletop benchmarks, registered into ``perturb-robot bench`` (the CLI imports this lazily)."""

from __future__ import annotations

import tempfile
import time

from perturb_robot.experiments.bench import CASES, BenchCase, register
from perturb_robot.vocabulary import FIRES


def _press_cycle(ctx):
    import perturb_robot.tabletop  # noqa: F401  (headless GL choice)
    from perturb_robot.tabletop.table import CYCLE, FireTable

    table = FireTable()
    houses = iter(FIRES * 1000)

    def run():
        h = next(houses)
        table.scene.reset()
        table._plans.pop(h, None)  # plan afresh: the IK is part of the measure
        t0 = table.scene.data.time
        rep = table.execute(2, FIRES.index(h))
        sim = table.scene.data.time - t0
        w0 = time.perf_counter()
        table.execute(2, FIRES.index(h))  # again with the plan cached: physics + control only
        physics_rt = sim / (time.perf_counter() - w0)
        return {
            "bench_metrics": {
                "physics_realtime_factor": physics_rt,
                "sim_seconds": sim,
                "sim_target_seconds": 2.0,
                "sim_meets_target": sim <= 2.0,
                "cycle_seconds": CYCLE,
                "robot_press_registered": rep.robot_press_registered,
            }
        }

    return run


def _demo(ctx):
    from perturb_robot.tabletop.demo import run_demo

    def run():
        with tempfile.TemporaryDirectory(prefix="perturb-robot-demo-") as tmp:
            s = run_demo(tmp)
        return {
            "bench_metrics": {
                "video_frames": s["video_frames"],
                "simulated_seconds": s["simulated_seconds"],
            }
        }

    return run


def register_all() -> None:
    if "tabletop_press_cycle" in CASES:
        return
    register(
        BenchCase(
            "tabletop_press_cycle",
            "two press cycles (robot and partner), the first planning its IK afresh: wall "
            "time; ≤ 0.348 s is 10× their 3.48 s of simulated time",
            _press_cycle,
            None,
            "",
            0.348,
            repeats=5,
        )
    )
    register(
        BenchCase(
            "demo_end_to_end",
            "perturb-robot demo: training, embodied test task, 640×480 video",
            _demo,
            None,
            "",
            60.0,
            repeats=1,
            warm=False,
        )
    )
