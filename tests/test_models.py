"""The MJCF models in models/: they compile, carry the names the tabletop code relies on, rest
without penetration at `home`, their buttons behave like spring-loaded push buttons under real
physics, pinocchio loads the arm, and the arm can reach above every robot button."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

MODELS = Path(__file__).resolve().parents[1] / "models"
ARM_XML = MODELS / "pr2_arm.xml"
TABLE_XML = MODELS / "table.xml"
SCENE_XML = MODELS / "scene.xml"

ARM_JOINTS = (
    "shoulder_pan",
    "shoulder_lift",
    "upper_arm_roll",
    "elbow_flex",
    "forearm_roll",
    "wrist_flex",
    "wrist_roll",
)
# PR2 right arm (pr2_common), via design/FACTS.md: axis, range (continuous joints: +-pi), effort.
PR2_AXES = ((0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0), (1, 0, 0))
PR2_RANGES = (
    (-2.2854, 0.7146),
    (-0.5236, 1.3963),
    (-3.9, 0.8),
    (-2.3213, 0.0),
    (-np.pi, np.pi),
    (-2.18, 0.0),
    (-np.pi, np.pi),
)
# PR2's safety-controller soft limits (tighter than the hard ranges); None: continuous joint.
PR2_SOFT = (
    (-2.1354, 0.5646),
    (-0.3536, 1.2963),
    (-3.75, 0.65),
    (-2.1213, -0.15),
    None,
    (-2.0, -0.1),
    None,
)
PR2_EFFORT = (30, 30, 30, 30, 30, 10, 10)
PR2_DAMPING = (10, 10, 0.1, 1, 0.1, 0.1, 0.1)
PR2_MASS = (25.80, 2.75, 6.02, 1.90, 2.58, 0.61, 0.58)
CUPS = "ABCDE"
SIDES = ("robot", "human")
BUTTONS = tuple(f"button_{side}_{c}" for side in SIDES for c in CUPS)
LIGHTS = tuple(f"light_{c}_{k}" for c in CUPS for k in (1, 2, 3))

# Contact bits (models/README.md): static 1/1, arm 2/1, button caps 4/2.
ARM_BITS, STATIC_BITS, CAP_BITS = (2, 1), (1, 1), (4, 2)
UP = np.array([0.0, 0.0, 1.0])


def _collides(a: tuple[int, int], b: tuple[int, int]) -> bool:
    return bool(a[0] & b[1]) or bool(b[0] & a[1])


@pytest.fixture(scope="module")
def arm() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ARM_XML))


@pytest.fixture(scope="module")
def table() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(TABLE_XML))


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(SCENE_XML))


def _at_home(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return d


def _qadr(m: mujoco.MjModel, joint: str) -> int:
    return int(m.jnt_qposadr[m.joint(joint).id])


def _hold_arm(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Gravity compensation for the arm through qfrc_applied, as the tabletop controller does."""
    qvel = d.qvel.copy()
    d.qvel[:] = 0
    grav = np.zeros(m.nv)
    mujoco.mj_rne(m, d, 0, grav)
    d.qvel[:] = qvel
    d.qfrc_applied[:] = 0
    d.qfrc_applied[:7] = grav[:7]


# ------------------------------------------------------------------------------------- compile


@pytest.mark.parametrize("path", [ARM_XML, TABLE_XML, SCENE_XML], ids=lambda p: p.name)
def test_every_file_compiles(path: Path) -> None:
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nbody > 1
    assert "<mesh" not in path.read_text(), "primitives only"


def test_model_names(arm, table, scene) -> None:
    assert arm.nq == arm.nv == arm.nu == 7
    assert table.nq == table.nv == len(BUTTONS)
    assert scene.nq == 7 + len(BUTTONS)


# ------------------------------------------------------------------------------------------ arm


def test_arm_joints_follow_pr2(arm) -> None:
    for i, name in enumerate(ARM_JOINTS):
        j = arm.joint(name)
        assert j.id == i
        assert arm.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(arm.jnt_axis[j.id], PR2_AXES[i])
        np.testing.assert_allclose(arm.jnt_range[j.id], PR2_RANGES[i], atol=1e-4)
        assert arm.jnt_limited[j.id]
        assert arm.dof_damping[j.id] == pytest.approx(PR2_DAMPING[i])
        assert 0 < arm.dof_armature[j.id] <= 0.05
        # the moving body of joint i carries PR2's link mass
        assert arm.body_mass[arm.jnt_bodyid[j.id]] == pytest.approx(PR2_MASS[i], abs=0.01)


def test_arm_link_offsets(arm) -> None:
    pos = {b: arm.body(b).pos for b in ("shoulder_pan_link", "shoulder_lift_link")}
    np.testing.assert_allclose(pos["shoulder_pan_link"], (0, -0.188, 0))
    np.testing.assert_allclose(pos["shoulder_lift_link"], (0.1, 0, 0))
    np.testing.assert_allclose(arm.body("elbow_flex_link").pos, (0.4, 0, 0))
    np.testing.assert_allclose(arm.body("wrist_flex_link").pos, (0.321, 0, 0))
    # tool frame 0.18 m along x from the palm, whatever the joint angles
    d = mujoco.MjData(arm)
    d.qpos[:] = [-0.5, 0.3, -1.0, -1.2, 0.7, -0.9, 0.4]
    mujoco.mj_forward(arm, d)
    palm, tool = d.site("palm"), d.site("tool")
    offset = palm.xmat.reshape(3, 3).T @ (tool.xpos - palm.xpos)
    np.testing.assert_allclose(offset, (0.18, 0, 0), atol=1e-9)


def test_arm_actuators(arm) -> None:
    for i, name in enumerate(ARM_JOINTS):
        a = arm.actuator(name)
        assert a.id == i
        assert arm.actuator_trnid[a.id, 0] == arm.joint(name).id
        assert arm.actuator_biastype[a.id] == mujoco.mjtBias.mjBIAS_AFFINE  # position servo
        kp = arm.actuator_gainprm[a.id, 0]
        assert 50 <= kp <= 1000
        np.testing.assert_allclose(arm.actuator_forcerange[a.id], (-PR2_EFFORT[i], PR2_EFFORT[i]))
        np.testing.assert_allclose(arm.actuator_ctrlrange[a.id], PR2_RANGES[i], atol=1e-4)
    assert arm.actuator_gainprm[0, 0] >= 300 and arm.actuator_gainprm[1, 0] >= 300


def test_arm_never_collides_with_itself(arm) -> None:
    geoms = [g for g in range(arm.ngeom) if arm.geom_contype[g] or arm.geom_conaffinity[g]]
    assert geoms, "the arm has collision geoms"
    for g in geoms:
        assert arm.geom_group[g] == 3
        assert (arm.geom_contype[g], arm.geom_conaffinity[g]) == ARM_BITS
    assert not _collides(ARM_BITS, ARM_BITS)
    assert _collides(ARM_BITS, STATIC_BITS) and _collides(ARM_BITS, CAP_BITS)
    for g in range(arm.ngeom):
        if g not in geoms:
            assert arm.geom_group[g] == 2, arm.geom(g).name
    d = _at_home(arm)
    assert d.ncon == 0
    d.qpos[:] = 0
    mujoco.mj_forward(arm, d)
    assert d.ncon == 0


def test_arm_tool_and_fingertip(arm) -> None:
    tip = arm.geom("fingertip_collision")
    assert int(arm.geom_type[tip.id]) in (
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
    )
    assert arm.geom_size[tip.id, 0] <= 0.015
    site = arm.site("tool")
    assert arm.site_bodyid[site.id] == arm.geom_bodyid[tip.id]
    np.testing.assert_allclose(arm.site_pos[site.id], arm.geom_pos[tip.id])


def test_arm_home_keyframe(arm) -> None:
    key = arm.key("home")
    for qi, soft in zip(key.qpos, PR2_SOFT, strict=True):
        assert soft is None or soft[0] < qi < soft[1]
    np.testing.assert_allclose(key.ctrl, key.qpos)
    d = _at_home(arm)
    assert d.site("tool").xpos[2] > 0.75 + 0.1, "the fingertip hovers above the table"


def test_pinocchio_loads_the_arm(arm) -> None:
    pin = pytest.importorskip("pinocchio")
    pm = pin.buildModelFromMJCF(str(ARM_XML))
    assert pm.nq == pm.nv == 7
    assert [pm.names[i] for i in range(1, pm.njoints)] == list(ARM_JOINTS)
    # forward kinematics and gravity agree with MuJoCo
    pd = pm.createData()
    d = mujoco.MjData(arm)
    q = np.array([-0.4, 0.2, -1.3, -1.5, -1.2, -1.4, 0.3])
    d.qpos[:] = q
    mujoco.mj_forward(arm, d)
    pin.framesForwardKinematics(pm, pd, q)
    np.testing.assert_allclose(pd.oMf[pm.getFrameId("tool")].translation, d.site("tool").xpos)
    np.testing.assert_allclose(pin.computeGeneralizedGravity(pm, pd, q), d.qfrc_bias, atol=1e-9)


# ---------------------------------------------------------------------------------------- table


def test_table_names(table) -> None:
    for c in CUPS:
        assert table.geom_matid[table.geom(f"cup_{c}").id] == table.mat("cup").id
    for name in LIGHTS:
        g = table.geom(name)
        assert table.geom_matid[g.id] == table.mat("light_off").id
        assert table.geom_contype[g.id] == table.geom_conaffinity[g.id] == 0
    for mat in ("light_on", "light_off", "cup", "cup_charred"):
        table.mat(mat)
    assert table.mat("light_on").emission > table.mat("light_off").emission
    for b in BUTTONS:
        j = table.joint(f"{b}_joint")
        assert table.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_allclose(table.jnt_axis[j.id], (0, 0, 1))
        np.testing.assert_allclose(table.jnt_range[j.id], (-0.010, 0.0))
        assert table.jnt_stiffness[j.id] > 0 and table.dof_damping[j.id] > 0
        assert table.qpos_spring[table.jnt_qposadr[j.id]] > 0, "preload above the upper stop"
        site = table.site(f"{b}_site")
        assert table.site_bodyid[site.id] == table.body(b).id
        sensor = table.sensor(f"{b}_touch")
        assert table.sensor_type[sensor.id] == mujoco.mjtSensor.mjSENS_TOUCH
        assert table.sensor_objid[sensor.id] == site.id
        cap = table.geom(f"{b}_cap")
        assert (table.geom_contype[cap.id], table.geom_conaffinity[cap.id]) == CAP_BITS
        table.geom(f"{b}_housing")
    assert not _collides(CAP_BITS, STATIC_BITS)
    assert table.nmocap == 0


def test_table_layout(table) -> None:
    d = mujoco.MjData(table)
    mujoco.mj_forward(table, d)
    top = d.geom("table_top")
    assert top.xpos[2] + table.geom_size[top.id, 2] == pytest.approx(0.75, abs=0.01)
    cups = np.array([d.geom(f"cup_{c}").xpos for c in CUPS])
    np.testing.assert_allclose(np.diff(cups[:, 1]), 0.18, atol=1e-9)  # a row along y, A at -y
    np.testing.assert_allclose(cups[:, 0], cups[0, 0])
    for i, c in enumerate(CUPS):
        robot = d.site(f"button_robot_{c}_site").xpos
        human = d.site(f"button_human_{c}_site").xpos
        assert robot[0] < cups[i, 0] < human[0], "robot's button on the robot's side (-x)"
        assert robot[1] == pytest.approx(cups[i, 1]) and human[1] == pytest.approx(cups[i, 1])
        lights = np.array([d.geom(f"light_{c}_{k}").xpos for k in (1, 2, 3)])
        assert np.all(np.linalg.norm(lights[:, :2] - cups[i, :2], axis=1) < 0.042), "under cup"


def test_rendering_settings(table, scene) -> None:
    for m in (table, scene):
        assert m.vis.quality.shadowsize == 1024
        assert int(np.sum(m.light_castshadow)) == 1


def test_overview_camera_frames_the_scene(scene) -> None:
    """Project what must be seen into a 640x480 image of the overview camera."""
    d = _at_home(scene)
    cam = scene.camera("overview")
    pos, rot = d.cam_xpos[cam.id], d.cam_xmat[cam.id].reshape(3, 3)
    f = 240 / np.tan(np.deg2rad(scene.cam_fovy[cam.id]) / 2)
    points = [d.geom(f"cup_{c}").xpos for c in CUPS]
    points += [d.geom(name).xpos for name in LIGHTS]
    points += [d.site(f"{b}_site").xpos for b in BUTTONS]
    points += [
        d.site("tool").xpos,
        d.body("elbow_flex_link").xpos,
        d.body("shoulder_lift_link").xpos,
    ]
    for p in points:
        x, y, z = rot.T @ (p - pos)
        assert z < 0, "in front of the camera"
        u, v = 320 + f * x / -z, 240 - f * y / -z
        assert 10 < u < 630 and 10 < v < 470, (p, u, v)


# ---------------------------------------------------------------------------------------- scene


def test_scene_home_keyframe(scene, arm) -> None:
    assert scene.nkey == 1
    key = scene.key("home")
    np.testing.assert_allclose(key.qpos[:7], arm.key("home").qpos)
    for b in BUTTONS:
        assert key.qpos[_qadr(scene, f"{b}_joint")] == 0
    d = _at_home(scene)
    for c in d.contact[: d.ncon]:
        assert c.dist > -1e-3, (scene.geom(c.geom1).name, scene.geom(c.geom2).name, c.dist)
    # the arm stands on the robot's side of the table, facing +x
    assert d.body("base").xpos[0] < d.geom("table_top").xpos[0] - 0.3
    tool = d.site("tool").xpos
    assert tool[2] > 0.85 and tool[0] > 0.25


def test_resting_buttons_stay_at_their_stop(scene) -> None:
    d = _at_home(scene)
    for _ in range(500):  # 1 s
        _hold_arm(scene, d)
        mujoco.mj_step(scene, d)
    for b in BUTTONS:
        q = d.qpos[_qadr(scene, f"{b}_joint")]
        assert abs(q) < 0.5e-3, (b, q)
        assert d.sensor(f"{b}_touch").data[0] == 0
    assert np.max(np.abs(d.qpos[:7] - scene.key("home").qpos[:7])) < 1e-3


@pytest.mark.parametrize("button", ["button_robot_B", "button_human_D"])
def test_button_press_and_release(button) -> None:
    """A probe with the arm's contact bits pushed down with 20 N presses the cap past 6 mm, the
    touch sensor feels it, and the spring returns the cap when the probe is lifted away."""
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    m0 = spec.compile()
    d0 = mujoco.MjData(m0)
    mujoco.mj_forward(m0, d0)
    top = d0.site(f"{button}_site").xpos  # the site is centred on the cap top face
    probe = spec.worldbody.add_body(name="probe", pos=top + 0.03 * UP)
    probe.add_joint(name="probe_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    probe.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.012, 0, 0],
        mass=0.2,
        contype=ARM_BITS[0],
        conaffinity=ARM_BITS[1],
    )
    m = spec.compile()
    d = _at_home(m)
    bid, qb, qp = m.body("probe").id, _qadr(m, f"{button}_joint"), _qadr(m, "probe_z")
    weight = m.body_mass[bid] * 9.81

    def run(steps: int, push: float) -> None:
        for _ in range(steps):
            _hold_arm(m, d)
            d.xfrc_applied[bid, 2] = weight - push  # cancel the probe's weight, then push
            mujoco.mj_step(m, d)

    run(250, 0.0)
    assert abs(d.qpos[qb]) < 0.5e-3
    run(500, 20.0)
    assert d.qpos[qb] < -0.006, "pressed past 6 mm"
    assert d.qpos[qb] > -0.0105, "held by its lower stop"
    assert d.sensor(f"{button}_touch").data[0] > 0
    d.qpos[qp], d.qvel[qp] = 0.2, 0.0  # lift the probe away
    run(250, 0.0)
    assert abs(d.qpos[qb]) < 1e-3, "sprang back"
    assert d.sensor(f"{button}_touch").data[0] == 0


# --------------------------------------------------------------------------------- reachability


def _reach(m: mujoco.MjModel, target: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Damped least-squares IK on the tool site: position, fingertip pointing down, joint limits
    by clipping, a pull towards q0 in the null space. A sanity check of the geometry only."""
    d = mujoco.MjData(m)
    sid = m.site("tool").id
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    q = q0.copy()
    for _ in range(300):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        e_pos = target - d.site_xpos[sid]
        e_rot = np.cross(d.site_xmat[sid].reshape(3, 3)[:, 0], (0, 0, -1))
        jac = np.vstack([jp[:, :7], 0.3 * jr[:, :7]])
        err = np.concatenate([e_pos, 0.3 * e_rot])
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-5 * np.eye(6))
        dq = pinv @ err + 0.2 * (np.eye(7) - pinv @ jac) @ (q0 - q)
        q = np.clip(q + 0.5 * dq, lo, hi)
    return q


def test_tool_reaches_above_every_robot_button(scene) -> None:
    home = scene.key("home").qpos[:7].copy()
    d = _at_home(scene)
    lo, hi = scene.jnt_range[:7, 0], scene.jnt_range[:7, 1]
    found = {}
    for c in CUPS:
        target = d.site(f"button_robot_{c}_site").xpos + 0.05 * UP
        q = _reach(scene, target, home)
        check = mujoco.MjData(scene)
        check.qpos[:7] = q
        mujoco.mj_forward(scene, check)
        assert np.linalg.norm(check.site("tool").xpos - target) < 1e-3, c
        assert check.site("tool").xmat.reshape(3, 3)[2, 0] < -0.999, "pointing down"
        assert np.all(q >= lo) and np.all(q <= hi)
        for qi, soft in zip(q, PR2_SOFT, strict=True):
            assert soft is None or soft[0] < qi < soft[1], "inside PR2's soft limits"
        for con in check.contact[: check.ncon]:
            assert con.dist > -1e-3, (scene.geom(con.geom1).name, scene.geom(con.geom2).name)
        found[c] = np.round(q, 3)
        # pressing: the fingertip 8 mm into the resting cap touches that cap and nothing else
        tip = scene.geom_size[scene.geom("fingertip_collision").id, 0]
        check.qpos[:7] = _reach(scene, target - (0.05 - tip + 0.008) * UP, q)
        mujoco.mj_forward(scene, check)
        pairs = {
            tuple(sorted((scene.geom(con.geom1).name, scene.geom(con.geom2).name)))
            for con in check.contact[: check.ncon]
            if con.dist < 0
        }
        assert pairs == {(f"button_robot_{c}_cap", "fingertip_collision")}, pairs
    for c, q in found.items():
        print(f"tool 5 cm above button_robot_{c}: {dict(zip(ARM_JOINTS, q.tolist(), strict=True))}")
