"""Random agents on the fire task through PettingZoo's parallel API (with Fig. 9's messages if
asked): ``python examples/pettingzoo_random_fire.py --episodes 5 --communication``."""

from __future__ import annotations

import argparse

from perturb_robot.envs import parallel_env


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--wind", type=float, default=5)
    ap.add_argument("--dryness", type=float, default=5)
    ap.add_argument("--communication", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    env = parallel_env(wind=args.wind, dryness=args.dryness, communication=args.communication)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(args.seed + i)
    for episode in range(args.episodes):
        env.reset(seed=args.seed + episode)
        team_return, steps = 0.0, 0
        while env.agents:  # every agent acts each step; the listener's action is not used
            actions = {agent: env.action_space(agent).sample() for agent in env.agents}
            _, rewards, _, _, infos = env.step(actions)
            team_return += rewards["robot"]
            steps += 1
        fires = " ".join(str(x) for x in env.state())
        print(f"episode {episode}: return {team_return:.0f} in {steps} env steps "
              f"({infos['robot']['t']} MDP steps), fires at the end {fires}")  # fmt: skip
    env.close()


if __name__ == "__main__":
    main()
