"""The embodied fire task as a dm_control task: :class:`TablePhysics` (a
``dm_control.mujoco.Physics`` of the table, with named accessors) and :class:`FireTableTask` (a
``dm_control.suite.base.Task``), run under ``dm_control.rl.control.Environment`` by :func:`load`.

The fire MDP is the authority on state: the task steps it with the MDP's own sampler
(:class:`~perturb_robot.envs.episode.Episode`) and the physics performs the presses and shows the
lights; it never decides a fire's intensity.

An action is a joint action index ``a_h · 6 + a_r`` (as in the engine). **One control step is one
press cycle**, an action repeat of variable length: ``before_step`` runs the whole cycle through
the table's own controller — the arm presses its button (mink IK, joint servos with pinocchio
feed-forward), the partner's hand presses its own, a failed press is retried once — which takes a
number of physics steps that depends on the buttons (``task.last_report["physics_steps"]``:
850–1,000 at dt = 2 ms, 1.7–2.0 s of simulated time, about twice that with a retry). The MDP then
steps and the lights show the new state. ``control.Environment``'s fixed ``n_sub_steps`` is the
settle that follows (``settle`` seconds, default the tabletop's lights hold of 0.35 s), in which
:meth:`TablePhysics.step` holds the arm's ready pose; so ``env.control_timestep()`` reports the
settle only, not the press before it. A press that does not register after its retry raises
:class:`~perturb_robot.tabletop.table.PressError` from ``env.step`` and the MDP does not step.
The episode ends at the goal (discount 0) or after ``horizon`` presses (discount 1).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from perturb_robot.domains.fire import HOUSES, N_HOUSES, FireTask, decode_fire
from perturb_robot.envs.episode import HORIZON, Episode, draw_seed
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.tabletop.buttons import SIDES, button_name
from perturb_robot.tabletop.embodiment import LIGHTS_HOLD
from perturb_robot.tabletop.scene import ARM, ARM_JOINTS
from perturb_robot.tabletop.table import FireTable

TOOL_SITE = f"{ARM}tool"
HAND_SITE = "human_tip"
BUTTONS = tuple(button_name(side, h) for side in SIDES for h in HOUSES)


class TablePhysics(mujoco.Physics):
    """dm_control Physics of the fire table, sharing the :class:`FireTable`'s MuJoCo data (so its
    IK, controller and button bank act on this physics) and adding named accessors."""

    table: FireTable

    @classmethod
    def from_table(cls, table: FireTable) -> TablePhysics:
        physics = cls(table.scene.physics.data)
        physics.table = table
        return physics

    def reset(self, keyframe_id=None) -> None:
        """The arm at its home pose, the hand at rest, every button re-armed."""
        if keyframe_id is not None:
            raise InvalidParameterError("the table has no keyframes: reset() takes none")
        self.table.scene.reset()
        self.table._next_frame = 0.0  # the clock restarts: render frames from t = 0 again

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps holding the ready pose (the settle after a press)."""
        with self.check_invalid_state():
            self.table.settle(nstep * self.timestep())

    def press(self, human_action: int, robot_action: int) -> dict:
        """Both presses of a joint action (the action repeat); returns the table's report."""
        before = self.table.physics_steps
        with self.check_invalid_state():
            report = self.table.execute(human_action, robot_action).to_dict()
        report["physics_steps"] = self.table.physics_steps - before
        return report

    def show(self, intensities) -> None:
        self.table.show(intensities)

    # -- named accessors -------------------------------------------------------------------------
    def arm_qpos(self) -> np.ndarray:
        return self.named.data.qpos[[f"{ARM}{j}" for j in ARM_JOINTS]].copy()

    def arm_qvel(self) -> np.ndarray:
        return self.named.data.qvel[[f"{ARM}{j}" for j in ARM_JOINTS]].copy()

    def tool_position(self) -> np.ndarray:
        return self.named.data.site_xpos[TOOL_SITE].copy()

    def hand_position(self) -> np.ndarray:
        return self.named.data.site_xpos[HAND_SITE].copy()

    def button_travel(self) -> np.ndarray:
        """How far each cap is pushed in (m), robot A–E then human A–E."""
        return np.maximum(0.0, -self.named.data.qpos[[f"{b}_joint" for b in BUTTONS]])

    def button_touch(self) -> np.ndarray:
        return self.named.data.sensordata[[f"{b}_touch" for b in BUTTONS]].copy()

    def lights(self) -> np.ndarray:
        """Lit lights per cup A–E, as the scene shows them."""
        return np.array(self.table.scene.lights.read(), dtype=np.int64)


class FireTableTask(base.Task):
    """The fire MDP as a dm_control task on :class:`TablePhysics`.

    Args:
        mdp: the fire task (default: no wind, no dryness).
        horizon: most presses per episode (H = 30).
        random: a seed or ``numpy.random.RandomState`` for start states and the MDP's sampler.
    """

    def __init__(self, mdp: FireTask | None = None, *, horizon: int = HORIZON, random=None):
        super().__init__(random=random)
        mdp = FireTask() if mdp is None else mdp
        if not isinstance(mdp, FireTask):
            raise InvalidParameterError(f"mdp={mdp!r}: the table embodies the fire task only")
        self.mdp = mdp
        self.episode = Episode(mdp, horizon=horizon)
        self.last_report: dict | None = None
        self.lights_match = True

    @property
    def state(self) -> int:
        return self.episode.state

    def initialize_episode(self, physics: TablePhysics) -> None:
        self.episode.reset(self.random)
        physics.show(decode_fire(self.episode.state))
        self.last_report = None
        super().initialize_episode(physics)

    def before_step(self, action, physics: TablePhysics) -> None:
        """The press cycle of the joint action, then the MDP's transition, then the lights."""
        joint = _joint(action, self.mdp.n_joint)
        a_h, a_r = self.mdp.split_joint(joint)
        self.last_report = physics.press(a_h, a_r)
        self.episode.step(joint, draw_seed(self.random))
        physics.show(decode_fire(self.episode.state))

    def after_step(self, physics: TablePhysics) -> None:
        """Check that the lights, after the settle, show the MDP's state."""
        expected = [x if 1 <= x <= 3 else 0 for x in decode_fire(self.episode.state)]
        self.lights_match = physics.lights().tolist() == expected
        if self.last_report is not None:
            self.last_report["lights_match"] = self.lights_match

    def get_observation(self, physics: TablePhysics) -> OrderedDict:
        return OrderedDict(
            fires=np.array(decode_fire(self.episode.state), dtype=np.int64),
            lights=physics.lights(),
            arm_qpos=physics.arm_qpos(),
            arm_qvel=physics.arm_qvel(),
            tool_pos=physics.tool_position(),
            hand_pos=physics.hand_position(),
            button_travel=physics.button_travel(),
        )

    def get_reward(self, physics: TablePhysics) -> float:
        return self.episode.reward

    def get_termination(self, physics: TablePhysics) -> float | None:
        if self.episode.done:
            return 0.0
        if self.episode.truncated:
            return 1.0
        return None

    def action_spec(self, physics: TablePhysics) -> specs.DiscreteArray:
        return specs.DiscreteArray(self.mdp.n_joint, name="joint_action")

    def observation_spec(self, physics: TablePhysics) -> OrderedDict:
        n = len(ARM_JOINTS)
        return OrderedDict(
            fires=specs.BoundedArray((N_HOUSES,), np.int64, 0, 4, name="fires"),
            lights=specs.BoundedArray((N_HOUSES,), np.int64, 0, 3, name="lights"),
            arm_qpos=specs.Array((n,), np.float64, name="arm_qpos"),
            arm_qvel=specs.Array((n,), np.float64, name="arm_qvel"),
            tool_pos=specs.Array((3,), np.float64, name="tool_pos"),
            hand_pos=specs.Array((3,), np.float64, name="hand_pos"),
            button_travel=specs.Array((len(BUTTONS),), np.float64, name="button_travel"),
        )


def _joint(action, n_joint: int) -> int:
    a = np.asarray(action)
    if a.shape != () or a.dtype.kind not in "iu":
        raise InvalidStateError(f"joint action {action!r} must be one integer 0..{n_joint - 1}")
    if not 0 <= int(a) < n_joint:
        raise InvalidStateError(
            f"joint action {int(a)} out of range: expected 0..{n_joint - 1} (a_h · 6 + a_r)"
        )
    return int(a)


def load(
    mdp: FireTask | None = None,
    *,
    horizon: int = HORIZON,
    seed=None,
    settle: float = LIGHTS_HOLD,
    table: FireTable | None = None,
) -> control.Environment:
    """The table under ``control.Environment``: ``settle`` seconds of physics after each press
    (``n_sub_steps``), ``horizon`` presses per episode. ``table`` lets a caller pass a
    :class:`FireTable` built with ``on_frame`` (rendering)."""
    physics = TablePhysics.from_table(table or FireTable())
    n_sub_steps = max(1, round(float(settle) / physics.timestep()))
    task = FireTableTask(mdp, horizon=horizon, random=seed)
    return control.Environment(physics, task, n_sub_steps=n_sub_steps)
