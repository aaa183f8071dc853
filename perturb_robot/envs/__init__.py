"""Team environments for other learners: the fire and GridWorld team MDPs as PettingZoo
environments (:mod:`.team`), the robot's side against a fixed simulated partner as a Gymnasium
environment (:mod:`.robot`). The MuJoCo table as a dm_control task is
:mod:`perturb_robot.tabletop.env` (it sits with the embodiment).

This package sits at the experiments layer: it imports the domains, the learners and the team
protocol, never an embodiment or the command line.
"""

from perturb_robot.envs.team import TeamParallelEnv, env, parallel_env

__all__ = ["TeamParallelEnv", "env", "parallel_env"]
