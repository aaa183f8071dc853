"""Reaching and control of the arm under real physics: mink IK (perturb_robot.tabletop.motion),
pinocchio's
dynamics of models/pr2_arm.xml (perturb_robot.tabletop.dynamics) cross-checked against MuJoCo on
the same file,
and the joint controller (perturb_robot.tabletop.control) holding the arm with and without its
gravity
feed-forward."""

from __future__ import annotations

import numpy as np
import pytest

import perturb_robot.tabletop  # noqa: F401  (chooses MUJOCO_GL before MuJoCo loads)

mujoco = pytest.importorskip("mujoco")
pin = pytest.importorskip("pinocchio")
pytest.importorskip("mink")
pytest.importorskip("dm_control")

from perturb_robot.domains.fire import HOUSES  # noqa: E402
from perturb_robot.tabletop.control import JointController  # noqa: E402
from perturb_robot.tabletop.dynamics import ArmDynamics  # noqa: E402
from perturb_robot.tabletop.motion import HOVER, ArmIK, Segment, UnreachableTargetError, min_jerk  # noqa: E402
from perturb_robot.tabletop.scene import ARM, ARM_JOINTS, ARM_XML, FireTablePhysics  # noqa: E402

TOL = 1e-9
N_RANDOM = 25


@pytest.fixture(scope="module")
def dyn() -> ArmDynamics:
    return ArmDynamics()


@pytest.fixture(scope="module")
def arm_mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_path(str(ARM_XML))
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def scene() -> FireTablePhysics:
    return FireTablePhysics()


@pytest.fixture(scope="module")
def ik(scene) -> ArmIK:
    s = scene
    solver = ArmIK(
        s.model,
        s.arm_joints,
        f"{ARM}tool",
        arm_geoms=s.arm_geoms,
        obstacle_geoms=s.obstacle_geoms,
        dt=0.01,
    )
    solver.set_posture(s.full_q(s.home))
    return solver


def random_configurations(m: mujoco.MjModel, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 7))


# ----------------------------------------------------------------------------- min-jerk timing


def test_min_jerk_scaling() -> None:
    s = np.linspace(0.0, 1.0, 201)
    u = min_jerk(s)
    assert u[0] == 0.0 and u[-1] == pytest.approx(1.0)
    assert min_jerk(np.array(0.5)) == pytest.approx(0.5)
    assert np.all(np.diff(u) >= 0), "monotone"
    du = np.gradient(u, s)
    assert abs(du[0]) < 1e-3 and abs(du[-1]) < 1e-3, "starts and ends at rest"
    np.testing.assert_allclose(u + u[::-1], 1.0, atol=1e-12)  # symmetric


# ------------------------------------------------------------------------------ pinocchio model


def test_pinocchio_frame_for_the_tool_site(dyn) -> None:
    """The MJCF site "tool" becomes pinocchio's operational frame "tool" on wrist_roll."""
    frames = {f.name: f for f in dyn.model.frames}
    assert "tool" in frames
    tool = frames["tool"]
    assert tool.type == pin.FrameType.OP_FRAME
    assert dyn.model.names[tool.parentJoint] == "wrist_roll"
    assert dyn.joint_names == list(ARM_JOINTS)
    assert dyn.nq == dyn.model.nv == 7


def test_forward_kinematics_agree(dyn, arm_mj) -> None:
    m, d = arm_mj
    sid = m.site("tool").id
    bodies = [b for b in range(1, m.nbody) if dyn.model.existFrame(m.body(b).name)]
    assert len(bodies) >= 8
    for q in random_configurations(m, N_RANDOM, seed=1):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        tool = dyn.frame_placement(q, "tool")
        np.testing.assert_allclose(tool.translation, d.site_xpos[sid], atol=TOL)
        np.testing.assert_allclose(tool.rotation, d.site_xmat[sid].reshape(3, 3), atol=TOL)
        for b in bodies:
            frame = dyn.frame_placement(q, m.body(b).name)
            np.testing.assert_allclose(frame.translation, d.xpos[b], atol=TOL)
            np.testing.assert_allclose(frame.rotation, d.xmat[b].reshape(3, 3), atol=TOL)


def test_jacobians_agree(dyn, arm_mj) -> None:
    m, d = arm_mj
    sid = m.site("tool").id
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for q in random_configurations(m, N_RANDOM, seed=2):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        J = dyn.frame_jacobian(q, "tool")
        assert J.shape == (6, 7)
        np.testing.assert_allclose(J[:3], jp, atol=TOL)
        np.testing.assert_allclose(J[3:], jr, atol=TOL)


def test_gravity_agrees_with_mujoco_bias(dyn, arm_mj) -> None:
    m, d = arm_mj
    d.qvel[:] = 0
    for q in random_configurations(m, N_RANDOM, seed=3):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(dyn.gravity(q), d.qfrc_bias, atol=TOL)


def test_mass_matrix_agrees_including_armature(dyn, arm_mj) -> None:
    m, d = arm_mj
    M = np.zeros((m.nv, m.nv))
    for q in random_configurations(m, 5, seed=4):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(dyn.model, dyn.data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(Mp, M, atol=TOL)


def test_inverse_dynamics_agrees_with_mj_inverse(dyn, arm_mj) -> None:
    """τ = RNEA + damping·v equals MuJoCo's mj_inverse (which includes the joint damping)."""
    m, d = arm_mj
    assert np.any(m.dof_damping > 0)
    np.testing.assert_allclose(dyn.model.damping, m.dof_damping)
    rng = np.random.default_rng(5)
    for q in random_configurations(m, N_RANDOM, seed=5):
        v, a = rng.normal(0, 1.5, 7), rng.normal(0, 3.0, 7)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, v, a
        mujoco.mj_inverse(m, d)
        np.testing.assert_allclose(dyn.inverse_dynamics(q, v, a), d.qfrc_inverse, atol=TOL)
    # and it is not just gravity: damping and inertia contribute
    assert np.abs(dyn.inverse_dynamics(q, v, a) - dyn.gravity(q)).max() > 1.0


def test_the_scene_arm_is_the_pinocchio_arm(dyn, scene) -> None:
    """The controller's model is the arm the composed scene simulates (attached at the origin)."""
    m, d = scene.model, scene.data
    arm = mujoco.MjModel.from_xml_path(str(ARM_XML))
    try:
        for q in random_configurations(arm, 10, seed=6):
            d.qpos[:] = scene.full_q(q)
            d.qvel[:] = 0
            mujoco.mj_forward(m, d)
            np.testing.assert_allclose(
                scene.tool_position(), dyn.frame_placement(q, "tool").translation, atol=TOL
            )
            np.testing.assert_allclose(d.qfrc_bias[scene.dadr], dyn.gravity(q), atol=TOL)
    finally:
        scene.reset()


# ---------------------------------------------------------------------------------------- IK


@pytest.mark.parametrize("house", HOUSES)
def test_ik_solves_every_hover_pose(scene, ik, house) -> None:
    q0 = scene.full_q(scene.home)
    down = scene.tool_rotation()
    target = scene.button_top("robot", house) + np.array([0.0, 0.0, HOVER])
    q = ik.solve(q0, target, down, tol=5e-4)
    assert np.linalg.norm(ik.tool_position(q) - target) < 2e-3
    # within the joint ranges; other joints (buttons) untouched
    m = scene.model
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    arm_ids = [m.joint(j).id for j in scene.arm_joints]
    assert np.all(q[scene.qadr] >= lo[arm_ids] - 1e-9)
    assert np.all(q[scene.qadr] <= hi[arm_ids] + 1e-9)
    np.testing.assert_allclose(q[scene.buttons.qpos_adr], 0.0, atol=1e-6)
    # the fingertip still points down
    R = ik.configuration.data.site_xmat[ik.site_id].reshape(3, 3)
    assert R[:, 0] @ [0.0, 0.0, -1.0] > 0.99


def test_ik_follow_tracks_a_straight_stroke(scene, ik) -> None:
    q0 = scene.full_q(scene.home)
    down = scene.tool_rotation()
    top = scene.button_top("robot", "C")
    hover = top + np.array([0.0, 0.0, HOVER])
    q_h = ik.solve(q0, hover, down, tol=5e-4)
    seg = Segment(hover, top + np.array([0.0, 0.0, 0.02]), 0.25, "down")
    qs, qd = ik.follow(q_h, seg, down, 0.01)
    assert qs.shape == (25, scene.model.nq) and qd.shape == qs.shape  # one per dt after q0
    assert np.abs(qd[0]).max() < 0.05 and np.all(qd[-1] == 0)  # starts and ends at rest
    tips = np.array([ik.tool_position(q) for q in qs])
    off_line = np.linalg.norm(tips[:, :2] - hover[:2], axis=1)
    assert off_line.max() < 2e-3, "a vertical stroke stays on its line"
    assert np.all(np.diff(tips[:, 2]) < 1e-4), "it goes down monotonically"
    assert np.linalg.norm(tips[-1] - seg.end) < 2e-3


def test_an_unreachable_target_raises_with_the_distance_in_mm(scene, ik) -> None:
    q0 = scene.full_q(scene.home)
    far = scene.tool_position() + np.array([3.0, 0.0, 0.0])
    with pytest.raises(UnreachableTargetError, match=r"\d+\.\d mm away") as exc:
        ik.solve(q0, far, scene.tool_rotation(), max_iters=100)
    mm = float(str(exc.value).split(": ")[1].split(" mm")[0])
    assert 1500 < mm < 3000, mm
    assert "IK steps" in str(exc.value)


# ---------------------------------------------------------------------------------- controller


def _hold(scene: FireTablePhysics, seconds: float, controller: JointController | None) -> float:
    """Hold home for ``seconds``; returns the largest joint drift (rad) seen."""
    scene.reset()
    m, d = scene.model, scene.data
    drift = 0.0
    for _ in range(round(seconds / m.opt.timestep)):
        if controller is None:  # the servos alone: ctrl = home, no feed-forward
            d.ctrl[scene.actuators] = scene.home
            d.qfrc_applied[:] = 0.0
        else:
            controller.hold(scene.home)
        mujoco.mj_step(m, d)
        drift = max(drift, float(np.abs(scene.q - scene.home).max()))
    return drift


def test_controller_holds_home_with_gravity_compensation(scene) -> None:
    c = JointController(scene)
    np.testing.assert_allclose(c.kp, scene.model.actuator_gainprm[scene.actuators, 0])
    assert np.all(c.kp > 0) and np.all(c.kv > 0)
    scene.reset()
    tool0 = scene.tool_position()
    drift = _hold(scene, 2.0, c)
    assert drift < 2e-3, f"{drift * 1e3:.3f} mrad"
    assert np.linalg.norm(scene.tool_position() - tool0) < 1e-3
    assert np.abs(scene.qd).max() < 1e-3


def test_without_gravity_compensation_the_arm_sags(scene) -> None:
    """The same servos with zero feed-forward cannot hold the arm: it sags under gravity."""
    scene.reset()
    tool0 = scene.tool_position()
    drift_gc = _hold(scene, 2.0, JointController(scene))
    drift_servo = _hold(scene, 2.0, None)
    sag = tool0[2] - scene.tool_position()[2]
    assert drift_servo > 20e-3, f"{drift_servo * 1e3:.1f} mrad"
    assert drift_servo > 100 * max(drift_gc, 1e-6)
    assert sag > 0.02, f"the fingertip drops {sag * 1e3:.0f} mm"
    scene.reset()
