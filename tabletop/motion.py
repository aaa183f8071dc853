"""Reaching with mink differential IK: a frame task on the tool site, a posture task, configuration,
velocity and collision limits built once; smooth Cartesian waypoints ready → hover → press →
retract → ready, each segment a minimum-jerk path followed by one IK step per control tick.

The IK runs on the scene's own MjModel (so collision avoidance sees the real table and cups) with
every non-arm joint held still by a zero velocity limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from perturb_robot.errors import EmbodimentError

HOVER = 0.06  # m above a button's cap
PRESS_DEPTH = 0.009  # m below the cap's top at rest (travel is 10 mm, registers past 6 mm)


class UnreachableTargetError(EmbodimentError):
    """The IK could not bring the tool within tolerance of a target."""


def min_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk time scaling 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1]."""
    return s**3 * (10 - 15 * s + 6 * s * s)


@dataclass
class Segment:
    """One Cartesian segment: from/to tool positions and its duration (s)."""

    start: np.ndarray
    end: np.ndarray
    duration: float
    label: str


class ArmIK:
    """mink IK for the arm in a scene model (ids and limits built once)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        arm_joints: Sequence[str],
        tool_site: str,
        *,
        arm_geoms: Sequence[str] = (),
        obstacle_geoms: Sequence[str] = (),
        max_velocity: float | Sequence[float] | np.ndarray = 2.0,
        posture_cost: float = 1e-2,
        orientation_cost: float = 0.2,
        dt: float = 0.01,
    ) -> None:
        self.model = model
        self.dt = dt
        self.tool_site = tool_site
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(
            tool_site, "site", position_cost=1.0, orientation_cost=orientation_cost, lm_damping=1e-3
        )
        self.posture_task = mink.PostureTask(model, cost=posture_cost)
        vmax = np.broadcast_to(np.asarray(max_velocity, float), (len(arm_joints),))
        arm = dict(zip(arm_joints, vmax, strict=True))
        vel = {}
        for j in range(model.njnt):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            vel[name] = arm.get(name, 1e-9)  # everything but the arm is held still
        self.limits: list = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, vel)]
        if arm_geoms and obstacle_geoms:
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    model,
                    [(list(arm_geoms), list(obstacle_geoms))],
                    minimum_distance_from_collisions=0.004,
                    collision_detection_distance=0.03,
                )
            )
        self.arm_qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in arm_joints])
        self.arm_dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in arm_joints])
        self.site_id = model.site(tool_site).id
        self.down = np.array([0.0, 1.0, 0.0, 0.0])  # tool x-axis pointing down (set by the scene)

    def set_posture(self, q: np.ndarray) -> None:
        self.posture_task.set_target(q)

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        self.configuration.update(q)
        return self.configuration.data.site_xpos[self.site_id].copy()

    def step(
        self, q: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray, dt: float | None = None
    ) -> np.ndarray:
        """One differential-IK step of duration ``dt`` (the limits scale with it)."""
        dt = self.dt if dt is None else dt
        self.configuration.update(q)
        self.frame_task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(target_rot), target_pos)
        )
        v = mink.solve_ik(
            self.configuration,
            [self.frame_task, self.posture_task],
            dt,
            solver="daqp",
            damping=1e-3,
            limits=self.limits,
        )
        self.configuration.integrate_inplace(v, dt)
        return self.configuration.q.copy()

    def solve(
        self, q0: np.ndarray, target_pos, target_rot, *, tol: float = 1e-3, max_iters: int = 400
    ) -> np.ndarray:
        """Iterate IK to a target until the tool is within ``tol`` and the posture has settled;
        raises UnreachableTargetError if it stays beyond ``tol``."""
        q = np.array(q0, dtype=float)
        target_pos = np.asarray(target_pos, float)
        err = np.inf
        for _ in range(max_iters):
            q_prev = q
            q = self.step(q, target_pos, target_rot)
            err = float(
                np.linalg.norm(self.configuration.data.site_xpos[self.site_id] - target_pos)
            )
            if err < tol and np.abs(q - q_prev).max() < 1e-5:  # converged, null space included
                return q
        raise UnreachableTargetError(
            f"tool cannot reach {np.round(target_pos, 4).tolist()}: {err * 1000:.1f} mm away "
            f"after {max_iters} IK steps"
        )

    def follow(self, q0: np.ndarray, seg: Segment, target_rot: np.ndarray, dt: float):
        """Joint references along a min-jerk Cartesian segment, one per dt *after* q0 (the segment
        lasts ``seg.duration``): arrays (q, qd)."""
        n = max(1, round(seg.duration / dt))
        s = min_jerk(np.linspace(0.0, 1.0, n + 1)[1:])
        qs = np.empty((n, self.model.nq))
        q = np.array(q0, dtype=float)
        for i, si in enumerate(s):
            p = seg.start + si * (seg.end - seg.start)
            for _ in range(3):  # three sub-steps of dt/3: the velocity limit holds per reference
                q = self.step(q, p, target_rot, dt / 3)
            qs[i] = q
        qd = np.gradient(np.vstack([q0, qs]), dt, axis=0)[1:]
        qd[-1] = 0.0  # the min-jerk stroke ends at rest
        return qs, qd
