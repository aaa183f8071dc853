"""Team environments for other learners: the fire and GridWorld team MDPs as PettingZoo
environments (:mod:`.team`), the robot's side against a fixed simulated partner as a Gymnasium
environment (:mod:`.robot`). The MuJoCo table as a dm_control task is
:mod:`perturb_robot.tabletop.env` (it sits with the embodiment).

Importing this package registers the Gymnasium ids ``perturb_robot/FireRobot-v0`` and
``perturb_robot/GridRobot-v0`` (``gymnasium.make(id, partner="semi-rational", ...)``).

This package sits at the experiments layer: it imports the domains, the learners and the team
protocol, never an embodiment or the command line.
"""

import gymnasium

from perturb_robot.envs.robot import RobotEnv, robot_env
from perturb_robot.envs.team import TeamParallelEnv, env, parallel_env

GYM_IDS = {"fire": "perturb_robot/FireRobot-v0", "grid": "perturb_robot/GridRobot-v0"}

for _domain, _id in GYM_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(_id, entry_point="perturb_robot.envs.robot:robot_env",
                           kwargs={"domain": _domain})  # fmt: skip

__all__ = ["GYM_IDS", "RobotEnv", "TeamParallelEnv", "env", "parallel_env", "robot_env"]
