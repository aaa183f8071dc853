"""The embodied table: turns a joint action into physics — the arm presses its button through mink
IK and the joint controller, the partner's simulated hand presses its own — and mirrors the MDP
state in the lights. The MDP stays the authority: this module reports presses, it never steps the
task.

A robot action counts as executed only when its own button registered (and no other robot button
did). A failed press is retried once; a second failure raises :class:`PressError` carrying the
report, so the caller can log it instead of stepping the MDP silently.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from perturb_robot.domains.fire import HOUSES, WAIT
from perturb_robot.errors import EmbodimentError
from perturb_robot.tabletop.control import JointController
from perturb_robot.tabletop.motion import HOVER, PRESS_DEPTH, ArmIK, Segment, min_jerk
from perturb_robot.tabletop.scene import ARM_VMAX, HAND_REST, FireTablePhysics

DT_REF = 0.01  # s between joint references (the IK rate)
SEGMENTS = (("hover", 0.6), ("press", 0.25), ("retract", 0.25), ("ready", 0.6))
CYCLE = sum(d for _, d in SEGMENTS)  # s: the nominal press cycle (and a WAIT's duration)
MAX_CYCLE = 2.0  # s: the longest a press cycle may take (a far button stretches the big moves)
SPEED_MARGIN = 0.9  # plan joint speeds at most this fraction of PR2's limits


class PressError(EmbodimentError):
    """A press did not register after its retry."""

    def __init__(self, message: str, report: dict) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class StepReport:
    """What the table saw during one joint action."""

    robot_action: str
    human_action: str
    robot_press_registered: bool | None
    human_press_registered: bool | None
    attempts: int
    presses: list[tuple[str, str]] = field(default_factory=list)
    sim_seconds: float = 0.0

    def to_dict(self) -> dict:
        return {
            "robot_action": self.robot_action,
            "human_action": self.human_action,
            "robot_press_registered": self.robot_press_registered,
            "human_press_registered": self.human_press_registered,
            "attempts": self.attempts,
            "presses": [list(p) for p in self.presses],
            "sim_seconds": self.sim_seconds,
        }


def joint_min_jerk(q0: np.ndarray, q1: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """Joint references after q0 up to q1 on the minimum-jerk time scaling, every dt, lasting
    ``duration`` or longer where a joint would pass SPEED_MARGIN of PR2's velocity limit (the
    scaling's peak speed is 1.875 Δ/T)."""
    need = float(np.max(1.875 * np.abs(q1 - q0) / (SPEED_MARGIN * ARM_VMAX)))
    n = max(1, int(np.ceil(max(duration, need) / dt)))
    u = min_jerk(np.linspace(0.0, 1.0, n + 1)[1:])
    return q0 + u[:, None] * (q1 - q0)


def action_house(a: int) -> str | None:
    """Action index → fire letter (None for WAIT)."""
    if a == WAIT:
        return None
    if not 0 <= a < len(HOUSES):
        raise ValueError(f"unknown fire action {a!r}: expected 0..4 (A–E) or {WAIT} (WAIT)")
    return HOUSES[a]


class FireTable:
    """The physics table with its arm, the partner's hand and the lights.

    ``on_frame(data)`` (optional) is called every 1/fps of simulated time, for rendering.
    """

    def __init__(
        self, *, on_frame: Callable[[mujoco.MjData], None] | None = None, fps: float = 30.0
    ) -> None:
        self.scene = FireTablePhysics()
        self.control = JointController(self.scene)
        s = self.scene
        self.ik = ArmIK(
            s.model,
            s.arm_joints,
            "pr2_arm/tool",
            max_velocity=SPEED_MARGIN * ARM_VMAX,
            arm_geoms=s.arm_geoms,
            obstacle_geoms=s.obstacle_geoms,
            dt=DT_REF,
        )
        self.q_home_full = s.full_q(s.home)
        self.ik.set_posture(self.q_home_full)
        self.down = s.tool_rotation()
        self.ready = s.tool_position()
        self.on_frame = on_frame
        self.frame_dt = 1.0 / fps
        self._next_frame = 0.0
        self._plans: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        #: per planned house: (segment name, index of its first reference)
        self.segment_starts: dict[str, list[tuple[str, int]]] = {}
        self.physics_steps = 0

    # -- planning --------------------------------------------------------------------------------
    def targets(self, house: str) -> dict[str, np.ndarray]:
        top = self.scene.button_top("robot", house)
        hover = top + np.array([0.0, 0.0, HOVER])
        return {
            "hover": hover,
            "press": top - np.array([0.0, 0.0, PRESS_DEPTH]),
            "retract": hover,
            "ready": self.ready,
        }

    def plan(self, house: str):
        """Joint references (q, q̇, q̈) at DT_REF for one press cycle of the robot's button.

        ready ↔ hover are large motions: IK solves the hover pose, and the joints follow a
        minimum-jerk path to it. hover ↔ press are short vertical strokes: the tool follows the
        straight Cartesian line by differential IK at every reference.
        """
        if house not in self._plans:
            tg = self.targets(house)
            s = self.scene
            q_hover = self.ik.solve(self.q_home_full, tg["hover"], self.down, tol=5e-4)
            a = s.qadr
            parts, q = [], q_hover
            for name, dur in SEGMENTS:
                if name == "hover":
                    parts.append(joint_min_jerk(s.home, q_hover[a], dur, DT_REF))
                elif name == "ready":
                    parts.append(joint_min_jerk(q[a], s.home, dur, DT_REF))
                else:
                    start = "hover" if name == "press" else "press"
                    seg = Segment(tg[start], tg[name], dur, name)
                    q_seg, _ = self.ik.follow(q, seg, self.down, DT_REF)
                    parts.append(q_seg[:, a])
                    q = q_seg[-1]
            bounds: list[tuple[str, int]] = []
            first = 0
            for (name, _), part in zip(SEGMENTS, parts, strict=True):
                bounds.append((name, first))
                first += len(part)
            self.segment_starts[house] = bounds
            qs = np.vstack(parts)
            qds = np.gradient(qs, DT_REF, axis=0)
            qdd = np.gradient(qds, DT_REF, axis=0)
            self._plans[house] = (qs, qds, qdd)
        return self._plans[house]

    def reach_error(self, house: str, waypoint: str = "hover") -> float:
        """Distance (m) between the IK solution's tool and a waypoint (hover by default)."""
        tg = self.targets(house)[waypoint]
        q = self.ik.solve(self.q_home_full, tg, self.down, tol=5e-4)
        return float(np.linalg.norm(self.ik.tool_position(q) - tg))

    def hand_path(self, house: str | None, n: int) -> np.ndarray:
        """The partner's fingertip path (mocap positions) over n references."""
        path = np.tile(HAND_REST, (n, 1))
        if house is None:
            return path
        top = self.scene.button_top("human", house)
        offset = np.array([0.0, 0.0, 0.039])  # hand body above its tip site
        hover = top + offset + np.array([0.0, 0.0, HOVER])
        press = top + offset - np.array([0.0, 0.0, PRESS_DEPTH])
        keys = [(0.0, HAND_REST), (0.3, hover), (0.55, press), (0.75, hover), (1.0, HAND_REST)]
        s = np.linspace(0.0, 1.0, n)
        for (s0, p0), (s1, p1) in itertools.pairwise(keys):
            m = (s >= s0) & (s <= s1)
            u = min_jerk((s[m] - s0) / (s1 - s0))
            path[m] = p0 + u[:, None] * (p1 - p0)
        return path

    # -- execution -------------------------------------------------------------------------------
    def _run(self, robot_house: str | None, human_house: str | None) -> list[tuple[str, str]]:
        s = self.scene
        if robot_house is None:
            n = round(CYCLE / DT_REF)
            qs = np.tile(s.home, (n, 1))
            qds = qdds = np.zeros_like(qs)
        else:
            qs, qds, qdds = self.plan(robot_house)
            n = len(qs)
        hand = self.hand_path(human_house, n)
        dt = s.model.opt.timestep
        steps_per_ref = max(1, round(DT_REF / dt))
        presses = []
        for i in range(n):
            s.data.mocap_pos[s.hand_mocap] = hand[i]
            nxt = min(i + 1, n - 1)
            for k in range(steps_per_ref):
                u = k / steps_per_ref
                self.control.apply(qs[i] + u * (qs[nxt] - qs[i]), qds[i], qdds[i])
                presses += self._tick()
        return presses

    def _tick(self) -> list[tuple[str, str]]:
        """One physics step: buttons read, a frame rendered when due; returns the presses."""
        s = self.scene
        mujoco.mj_step(s.model, s.data)
        self.physics_steps += 1
        events = s.buttons.update(s.data)
        if self.on_frame and s.data.time >= self._next_frame:
            self.on_frame(s.data)
            self._next_frame += self.frame_dt
        return [(e.side, e.house) for e in events]

    def settle(self, seconds: float) -> None:
        """Hold the ready pose (e.g. while the lights change)."""
        s = self.scene
        for _ in range(round(seconds / s.model.opt.timestep)):
            self.control.hold(s.home)
            s.data.mocap_pos[s.hand_mocap] = HAND_REST
            self._tick()

    def execute(self, human_action: int, robot_action: int) -> StepReport:
        """Both presses of a joint action; retries a failed one once, then raises PressError."""
        rh, hh = action_house(robot_action), action_house(human_action)
        names: dict[str | None, str] = {None: "WAIT", **{h: h for h in HOUSES}}
        t0 = self.scene.data.time
        report = StepReport(names[rh], names[hh], None, None, 0)
        robot_todo, human_todo = rh, hh
        for attempt in (1, 2):
            report.attempts = attempt
            presses = self._run(robot_todo, human_todo)
            report.presses += presses
            robot_pressed = {h for side, h in presses if side == "robot"}
            human_pressed = {h for side, h in presses if side == "human"}
            if rh is not None and report.robot_press_registered is not True:
                report.robot_press_registered = robot_pressed == {rh}
            if hh is not None and report.human_press_registered is not True:
                report.human_press_registered = hh in human_pressed
            wrong = robot_pressed - ({rh} if rh else set())
            robot_ok = (rh is None or report.robot_press_registered) and not wrong
            human_ok = hh is None or report.human_press_registered
            if robot_ok and human_ok:
                break
            robot_todo = rh if not robot_ok else None
            human_todo = hh if not human_ok else None
        report.sim_seconds = float(self.scene.data.time - t0)
        if not (robot_ok and human_ok):
            what = "robot" if not robot_ok else "partner"
            raise PressError(
                f"the {what}'s press of {rh if what == 'robot' else hh} did not register after a "
                f"retry (presses seen: {report.presses})",
                report.to_dict(),
            )
        return report

    def show(self, intensities) -> None:
        """Mirror the MDP state in the lights (one way)."""
        self.scene.lights.show(intensities)
