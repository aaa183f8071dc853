"""Joint tracking: MuJoCo's position servos (force = kp (u − q) − kv q̇, from the model) with the
command u = q* + (kv / kp) q̇* — a PD on position and velocity error inside the actuator, so its
force limit clips it as a whole — plus a feed-forward torque from pinocchio's inverse dynamics on
the same arm model, τ_ff = RNEA(q, q̇*, q̈*) + damping q̇*: gravity compensation and the
reference's inertial and damping torques. (PR2 holds its arm with a spring counterbalance; the
gravity term stands in for it.)
"""

from __future__ import annotations

import numpy as np

from perturb_robot.tabletop.dynamics import ArmDynamics
from perturb_robot.tabletop.scene import FireTablePhysics


class JointController:
    """Tracks (q*, q̇*, q̈*) references on the arm of a :class:`FireTablePhysics`."""

    def __init__(self, scene: FireTablePhysics, dynamics: ArmDynamics | None = None) -> None:
        self.scene = scene
        self.dyn = dynamics or ArmDynamics()
        m = scene.model
        if self.dyn.nq != len(scene.dadr):
            raise ValueError(f"pinocchio arm has {self.dyn.nq} joints, the scene {len(scene.dadr)}")
        # Position actuators: force = gain·ctrl + bias1·q + bias2·q̇ with gain = kp, bias2 = −kv.
        self.kp = m.actuator_gainprm[scene.actuators, 0].copy()
        self.kv = -m.actuator_biasprm[scene.actuators, 2].copy()

    def apply(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> None:
        s = self.scene
        q = s.data.qpos[s.qadr]
        s.data.ctrl[s.actuators] = q_ref + self.kv / self.kp * qd_ref
        s.data.qfrc_applied[s.dadr] = self.dyn.inverse_dynamics(q, qd_ref, qdd_ref)

    def hold(self, q_ref: np.ndarray) -> None:
        z = np.zeros_like(q_ref)
        self.apply(q_ref, z, z)
