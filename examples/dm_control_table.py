"""Step the MuJoCo table as a dm_control task: the arm and the partner's hand press buttons, the
fire MDP decides the new intensities, the lights show them
(`python examples/dm_control_table.py --steps 4 --still table.png`)."""

from __future__ import annotations

import argparse

import numpy as np

import perturb_robot.tabletop  # noqa: F401  (headless GL before MuJoCo loads)
from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import HOUSES
from perturb_robot.tabletop.env import load
from perturb_robot.tabletop.render import save_png


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--wind", type=float, default=0)
    ap.add_argument("--dryness", type=float, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--still", help="write a PNG of the table after the last step")
    args = ap.parse_args(argv)

    env = load(FireTask(args.wind, args.dryness), seed=args.seed)
    ts = env.reset()
    print("fires", ts.observation["fires"], "lights", ts.observation["lights"])
    for _ in range(args.steps):
        if ts.last():
            break
        fires = ts.observation["fires"]
        burning = np.where((fires >= 1) & (fires <= 3), fires, -1)
        a = int(np.argmax(burning))  # both teammates on the biggest fire
        ts = env.step(a * 6 + a)
        rep = env.task.last_report
        print(f"both on {HOUSES[a]}: {rep['physics_steps']} physics steps, presses {rep['presses']}"
              f" -> fires {ts.observation['fires']} lights {ts.observation['lights']}"
              f" reward {ts.reward:.0f}")  # fmt: skip
    print(
        f"simulated {env.physics.time():.2f} s; tool at {np.round(env.physics.tool_position(), 3)}"
    )
    if args.still:
        frame = env.physics.render(height=240, width=320, camera_id="overview")  # dm_control's
        print("wrote", save_png(frame, args.still))


if __name__ == "__main__":
    main()
