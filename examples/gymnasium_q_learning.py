"""An external learner on the Gymnasium env: tabular Q-learning of the robot's side of the fire
task with a fixed rational partner (`python examples/gymnasium_q_learning.py --episodes 2000`).

The learner sees only Gymnasium's API: observations (the five intensities), a Discrete action
(fire A–E or WAIT), rewards. Its greedy policy is then compared with a random robot.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import gymnasium
import numpy as np

import perturb_robot.envs  # noqa: F401  (registers perturb_robot/FireRobot-v0)


def run(env, policy, episodes: int, seed: int) -> float:
    total = 0.0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += r
            done = term or trunc
    return total / episodes


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--partner", default="rational")
    ap.add_argument("--wind", type=float, default=2)
    ap.add_argument("--dryness", type=float, default=9)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    env = gymnasium.make("perturb_robot/FireRobot-v0", wind=args.wind, dryness=args.dryness,
                         partner=args.partner)  # fmt: skip
    n = env.action_space.n
    Q: defaultdict = defaultdict(lambda: np.zeros(n))
    rng = np.random.default_rng(args.seed)
    alpha, gamma, eps = 0.1, 1.0, 0.1
    env.reset(seed=args.seed)  # later resets continue this seeded stream
    for _ in range(args.episodes):  # ε-greedy Q-learning, one table row per observation
        obs, _ = env.reset()
        done = False
        while not done:
            s = tuple(obs)
            a = int(rng.integers(n)) if rng.random() < eps else int(np.argmax(Q[s]))
            obs, r, term, trunc, _ = env.step(a)
            target = r if term else r + gamma * Q[tuple(obs)].max()
            Q[s][a] += alpha * (target - Q[s][a])
            done = term or trunc

    print(f"states visited: {len(Q)}")
    greedy = {s: int(np.argmax(q)) for s, q in Q.items()}
    learned = run(env, lambda o: greedy.get(tuple(o), 0), 50, seed=10_000)
    env.action_space.seed(args.seed)
    random_robot = run(env, lambda o: env.action_space.sample(), 50, seed=10_000)
    print(
        f"mean return over 50 test episodes: learned {learned:.1f}, random robot {random_robot:.1f}"
    )


if __name__ == "__main__":
    main()
