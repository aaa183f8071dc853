"""A ``dm_env`` environment of the embodied fire task for RL users, split dm_control-style into
Physics (:class:`~perturb_robot.tabletop.table.FireTable`: arm, buttons, lights) and Task
(:class:`FireTableTask`: the fire MDP, which owns the state, and what is observed).

An action is a joint action index (a_h · 6 + a_r, as in the engine); ``step`` presses both
buttons on the physics table, then steps the MDP, then mirrors the new state in the lights. An
episode ends at the goal (termination) or after H steps (truncation, discount 1).
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from perturb_robot.domains.fire import N_HOUSES, FireTask, decode_fire
from perturb_robot.learning.kernels import WORK_SIZE, env_reset, env_step, seed_kernel
from perturb_robot.tabletop.table import FireTable


class FireTableTask:
    """The fire MDP as a task on the table: state, reward and termination come from here."""

    def __init__(self, mdp: FireTask, horizon: int = 30) -> None:
        self.mdp = mdp
        self.horizon = int(horizon)
        self.kind, (self.p, self.cells) = mdp.kernel_kind, mdp.kernel_params()
        self.work = np.zeros(WORK_SIZE, dtype=np.int64)
        self.state = mdp.initial_states()[0]
        self.t = 0

    def reset(self, rng: np.random.Generator) -> int:
        starts = self.mdp.initial_states()
        self.state = int(starts[rng.integers(len(starts))])
        self.t = 0
        env_reset(self.kind, self.work)
        return self.state

    def step(self, joint: int, rng: np.random.Generator) -> tuple[int, float, bool]:
        seed_kernel(int(rng.integers(2**31)))
        s2, r, done = env_step(self.kind, self.p, self.cells, self.work, self.state, int(joint))
        self.state, self.t = int(s2), self.t + 1
        return self.state, float(r), bool(done)


class FireTableEnv(dm_env.Environment):
    """dm_env interface: physics-backed presses, MDP transitions, lights mirror."""

    def __init__(self, mdp: FireTask | None = None, *, horizon: int = 30, seed: int = 0) -> None:
        self.task = FireTableTask(mdp or FireTask(), horizon)
        self.table = FireTable()
        self.rng = np.random.default_rng(seed)
        self.last_report: dict | None = None

    def _observation(self) -> dict:
        s = self.table.scene
        return {
            "fires": np.array(decode_fire(self.task.state), dtype=np.int64),
            "arm_qpos": s.q,
            "tool_pos": s.tool_position(),
            "button_travel": s.buttons.travel(s.data),
        }

    def reset(self) -> dm_env.TimeStep:
        self.table.scene.reset()
        self.task.reset(self.rng)
        self.table.show(decode_fire(self.task.state))
        return dm_env.restart(self._observation())

    def step(self, action) -> dm_env.TimeStep:
        n = self.task.mdp.n_actions
        joint = int(action)
        if not 0 <= joint < n * n:
            raise ValueError(f"joint action {action!r}: expected 0..{n * n - 1} (a_h · {n} + a_r)")
        self.last_report = self.table.execute(joint // n, joint % n).to_dict()
        _s2, r, done = self.task.step(joint, self.rng)
        self.table.show(decode_fire(self.task.state))
        obs = self._observation()
        if done:
            return dm_env.termination(r, obs)
        if self.task.t >= self.task.horizon:
            return dm_env.truncation(r, obs)
        return dm_env.transition(r, obs)

    def action_spec(self) -> specs.DiscreteArray:
        n = self.task.mdp.n_actions
        return specs.DiscreteArray(n * n, name="joint_action")

    def observation_spec(self) -> dict:
        return {
            "fires": specs.BoundedArray((N_HOUSES,), np.int64, 0, 4, name="fires"),
            "arm_qpos": specs.Array((7,), np.float64, name="arm_qpos"),
            "tool_pos": specs.Array((3,), np.float64, name="tool_pos"),
            "button_travel": specs.Array((10,), np.float64, name="button_travel"),
        }
