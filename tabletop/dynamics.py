"""The arm's rigid-body dynamics from pinocchio on the same MJCF, independent of MuJoCo: gravity
compensation and inverse dynamics for the joint controller — the code a real arm would run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from perturb_robot.tabletop.scene import ARM_XML


class ArmDynamics:
    """Pinocchio model of ``models/pr2_arm.xml`` (7 revolute joints)."""

    def __init__(self, path: str | Path = ARM_XML, tool_body: str | None = None) -> None:
        self.model = pin.buildModelFromMJCF(str(path))
        if self.model.nq != self.model.nv:
            raise ValueError(
                f"{path}: nq {self.model.nq} != nv {self.model.nv} (continuous joints?)"
            )
        self.data = self.model.createData()
        self.nq = self.model.nq
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q): the joint torques that hold the arm against gravity."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """τ = M(q) a + C(q, v) v + g(q) + damping·v: RNEA (its M includes the armature) plus the
        joints' viscous damping, which the MJCF declares and RNEA leaves out. Equals MuJoCo's
        ``mj_inverse`` on the arm file."""
        v, a = np.asarray(v, float), np.asarray(a, float)
        tau = pin.rnea(self.model, self.data, np.asarray(q, float), v, a)
        return tau + self.model.damping * v

    def frame_placement(self, q, frame: str) -> pin.SE3:
        fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise KeyError(f"pinocchio model has no frame {frame!r}")
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[fid]

    def frame_jacobian(self, q, frame: str) -> np.ndarray:
        """6×nv Jacobian (linear; angular) of ``frame`` in the world-aligned frame."""
        fid = self.model.getFrameId(frame)
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED).copy()
