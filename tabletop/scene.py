"""The scene, composed with dm_control's PyMJCF: the fire table (``models/table.xml``) as the arena,
the PR2-like arm (``models/pr2_arm.xml``) attached at its origin, a floor, and a mocap "hand" for
the simulated human partner. :class:`FireTablePhysics` holds the compiled ``mjcf.Physics`` (named
access) and the raw ``MjModel``/``MjData`` with every id resolved once for the fast loops.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from perturb_robot.domains.fire import HOUSES
from perturb_robot.errors import EmbodimentError
from perturb_robot.tabletop.buttons import ButtonBank
from perturb_robot.tabletop.mirror import LightsMirror

MODELS = Path(__file__).resolve().parent.parent / "models"
ARM_XML = MODELS / "pr2_arm.xml"
TABLE_XML = MODELS / "table.xml"
SCENE_XML = MODELS / "scene.xml"
ARM = "pr2_arm/"
ARM_JOINTS = (
    "shoulder_pan",
    "shoulder_lift",
    "upper_arm_roll",
    "elbow_flex",
    "forearm_roll",
    "wrist_flex",
    "wrist_roll",
)
HAND_REST = np.array([0.85, -0.09, 0.95])
#: PR2's joint velocity limits (rad/s; pr2_common, FACTS.md): MJCF cannot state them.
ARM_VMAX = np.array([2.088, 2.082, 3.27, 3.3, 3.6, 3.078, 3.6])


class SceneError(EmbodimentError):
    """The models do not provide what the tabletop needs."""


def arm_home() -> np.ndarray:
    """The arm's ``home`` keyframe from ``pr2_arm.xml``."""
    m = mujoco.MjModel.from_xml_path(str(ARM_XML))
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if k < 0:
        raise SceneError(f"{ARM_XML} has no 'home' keyframe")
    return m.key_qpos[k, :7].copy()


def build_mjcf() -> mjcf.RootElement:
    """Arena + arm + floor + the partner's hand, as a PyMJCF tree."""
    arena = mjcf.from_path(str(TABLE_XML))
    arena.option.timestep = 0.002
    arena.option.integrator = "implicitfast"  # as models/scene.xml
    arm = mjcf.from_path(str(ARM_XML))
    for key in list(arm.keyframe.all_children()):
        key.remove()  # the home pose is set by joint name (an attached key maps to the wrong qpos)
    arena.asset.add(
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        width=256,
        height=256,
        rgb1=[0.22, 0.24, 0.27],
        rgb2=[0.17, 0.19, 0.21],
    )
    arena.asset.add("material", name="floor", texture="grid", texrepeat=[8, 8], reflectance=0.05)
    arena.worldbody.add(
        "geom",
        name="floor",
        type="plane",
        size=[0, 0, 0.05],
        material="floor",
        contype=1,
        conaffinity=1,
    )
    arena.worldbody.add(
        "light",
        name="fill",
        pos=[0, 0, 3],
        dir=[0, 0, -1],
        directional=True,
        castshadow=False,
        diffuse=[0.35, 0.35, 0.35],
    )
    hand = arena.worldbody.add("body", name="human_hand", mocap=True, pos=HAND_REST)
    hand.add(
        "geom",
        name="human_finger",
        type="capsule",
        size=[0.009, 0.03],
        rgba=[0.85, 0.68, 0.55, 1],
        contype=2,
        conaffinity=1,
        mass=0.1,
    )
    hand.add(
        "geom",
        name="human_palm",
        type="box",
        size=[0.04, 0.045, 0.012],
        pos=[0.03, 0, 0.04],
        rgba=[0.85, 0.68, 0.55, 1],
        contype=0,
        conaffinity=0,
        group=2,
    )
    hand.add("site", name="human_tip", pos=[0, 0, -0.039], size=[0.004])
    arena.attach(arm)
    return arena


class FireTablePhysics:
    """The compiled scene with resolved ids: arm joints, actuators, tool, hand, buttons, lights."""

    def __init__(self) -> None:
        self.root = build_mjcf()
        self.physics = mjcf.Physics.from_mjcf_model(self.root)
        self.model: mujoco.MjModel = self.physics.model.ptr
        self.data: mujoco.MjData = self.physics.data.ptr
        m = self.model
        self.arm_joints = [f"{ARM}{j}" for j in ARM_JOINTS]
        try:
            jids = [m.joint(j).id for j in self.arm_joints]
            self.actuators = np.array([m.actuator(f"{ARM}{j}").id for j in ARM_JOINTS])
            self.tool_site = m.site(f"{ARM}tool").id
            self.hand_mocap = m.body_mocapid[m.body("human_hand").id]
            self.hand_tip = m.site("human_tip").id
        except KeyError as exc:
            raise SceneError(f"the composed scene lacks {exc}") from None
        self.qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self.dadr = np.array([m.jnt_dofadr[j] for j in jids])
        self.buttons = ButtonBank(m)
        self.lights = LightsMirror(m)
        self.home = arm_home()
        self.arm_geoms = [
            m.geom(g).name
            for g in range(m.ngeom)
            if m.geom(g).name.startswith(ARM) and m.geom_contype[g]
        ]
        self.obstacle_geoms = [
            m.geom(g).name
            for g in range(m.ngeom)
            if m.geom(g).name.startswith(("cup_", "table")) and m.geom_contype[g]
        ]
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qadr] = self.home
        self.data.ctrl[self.actuators] = self.home
        self.data.mocap_pos[self.hand_mocap] = HAND_REST
        mujoco.mj_forward(self.model, self.data)
        self.buttons.reset()

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.qadr].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self.dadr].copy()

    def tool_position(self) -> np.ndarray:
        return self.data.site_xpos[self.tool_site].copy()

    def tool_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self.tool_site].reshape(3, 3).copy()

    def button_top(self, side: str, house: str) -> np.ndarray:
        """World position of a button cap's top at rest."""
        if house not in HOUSES or side not in ("robot", "human"):
            raise SceneError(
                f"no button for side {side!r}, fire {house!r}: sides robot/human, fires {HOUSES}"
            )
        sid = self.model.site(f"button_{side}_{house}_site").id
        return self.data.site_xpos[sid].copy()

    def light_position(self, house: str, k: int) -> np.ndarray:
        return self.data.geom_xpos[self.model.geom(f"light_{house}_{k}").id].copy()

    def full_q(self, arm_q: np.ndarray) -> np.ndarray:
        """A scene qpos with the arm at ``arm_q`` and every button at rest."""
        q = self.data.qpos.copy()
        q[self.qadr] = arm_q
        q[self.buttons.qpos_adr] = 0.0
        return q
