"""The composed MuJoCo scene (perturb_robot.tabletop.scene), its physics buttons
(perturb_robot.tabletop.buttons) and the lights
mirror (perturb_robot.tabletop.mirror), under real physics: the PyMJCF composition carries what the
tabletop
needs and matches models/scene.xml, the partner's mocap hand presses buttons with hysteresis, and
the lights show exactly the MDP state they are given."""

from __future__ import annotations

import numpy as np
import pytest

import perturb_robot.tabletop  # noqa: F401  (chooses MUJOCO_GL before MuJoCo loads)

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("dm_control")
pytest.importorskip("pinocchio")

from perturb_robot.domains.fire import BURNED, HOUSES  # noqa: E402
from perturb_robot.tabletop.buttons import (  # noqa: E402
    PRESS_TRAVEL,
    RELEASE_TRAVEL,
    ButtonBank,
    UnknownButtonError,
    button_name,
)
from perturb_robot.tabletop.control import JointController  # noqa: E402
from perturb_robot.tabletop.mirror import LIGHT_OFF, LIGHT_ON, LightsMirror  # noqa: E402
from perturb_robot.tabletop.scene import (  # noqa: E402
    ARM,
    ARM_JOINTS,
    HAND_REST,
    SCENE_XML,
    FireTablePhysics,
    SceneError,
    arm_home,
)

TIP_OFFSET = np.array([0.0, 0.0, 0.039])  # the hand body sits this far above its tip site


@pytest.fixture(scope="module")
def scene() -> FireTablePhysics:
    return FireTablePhysics()


@pytest.fixture(scope="module")
def shipped() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """models/scene.xml at its home keyframe."""
    m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return m, d


class Hand:
    """Drives the partner's mocap hand smoothly while the arm holds home, collecting presses."""

    def __init__(self, scene: FireTablePhysics) -> None:
        self.s = scene
        self.control = JointController(scene)
        self.events: list = []
        self.travel: list[np.ndarray] = []

    def move(self, target: np.ndarray, seconds: float) -> None:
        s = self.s
        p0 = s.data.mocap_pos[s.hand_mocap].copy()
        n = max(1, round(seconds / s.model.opt.timestep))
        for k in range(n):
            u = (k + 1) / n
            u = u**3 * (10 - 15 * u + 6 * u * u)
            self.control.hold(s.home)
            s.data.mocap_pos[s.hand_mocap] = p0 + u * (target - p0)
            mujoco.mj_step(s.model, s.data)
            self.events += s.buttons.update(s.data)
            self.travel.append(s.buttons.travel(s.data))

    def over(self, house: str, height: float) -> np.ndarray:
        """Hand position with the fingertip ``height`` above the human button's top (< 0: in)."""
        return self.s.button_top("human", house) + TIP_OFFSET + np.array([0.0, 0.0, height])


# ------------------------------------------------------------------------------- composition


def test_composed_scene_has_what_the_tabletop_needs(scene) -> None:
    m = scene.model
    assert m.nq == m.nv == 7 + 10, "seven arm joints and ten button slides (no free bodies)"
    assert m.nmocap == 1
    assert scene.arm_joints == [f"{ARM}{j}" for j in ARM_JOINTS]
    assert m.nu == 7
    for i, j in enumerate(ARM_JOINTS):
        a = scene.actuators[i]
        assert m.actuator(a).name == f"{ARM}{j}"
        assert m.actuator_trnid[a, 0] == m.joint(f"{ARM}{j}").id
    assert m.site(scene.tool_site).name == f"{ARM}tool"
    assert scene.arm_geoms and all(g.startswith(ARM) for g in scene.arm_geoms)
    assert f"{ARM}fingertip_collision" in scene.arm_geoms
    assert "table_top" in scene.obstacle_geoms
    assert {f"cup_{h}_collision" for h in HOUSES} <= set(scene.obstacle_geoms)
    assert len(scene.buttons.names) == 10
    np.testing.assert_allclose(scene.home, arm_home())


def test_composed_scene_matches_models_scene_xml(scene, shipped) -> None:
    """The PyMJCF composition puts everything where models/scene.xml does."""
    m2, d2 = shipped
    scene.reset()
    np.testing.assert_allclose(scene.home, m2.key("home").qpos[:7])
    np.testing.assert_allclose(scene.tool_position(), d2.site("tool").xpos, atol=1e-12)
    for side in ("robot", "human"):
        for h in HOUSES:
            np.testing.assert_allclose(
                scene.button_top(side, h), d2.site(f"button_{side}_{h}_site").xpos, atol=1e-12
            )
    for h in HOUSES:
        for k in (1, 2, 3):
            np.testing.assert_allclose(
                scene.light_position(h, k), d2.geom(f"light_{h}_{k}").xpos, atol=1e-12
            )
    assert scene.model.opt.timestep == m2.opt.timestep == 0.002


def test_composed_scene_uses_the_scene_xml_integrator(scene, shipped) -> None:
    m2, _ = shipped
    implicitfast = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m2.opt.integrator == implicitfast
    assert scene.model.opt.integrator == implicitfast


def test_reset_puts_the_arm_home_and_everything_at_rest(scene) -> None:
    d = scene.data
    d.qpos[scene.qadr] += 0.1
    d.qpos[scene.buttons.qpos_adr] = -0.005
    d.mocap_pos[scene.hand_mocap] = [0.0, 0.0, 2.0]
    scene.buttons.down[:] = True
    scene.reset()
    np.testing.assert_allclose(scene.q, scene.home)
    np.testing.assert_allclose(d.ctrl[scene.actuators], scene.home)
    np.testing.assert_allclose(d.mocap_pos[scene.hand_mocap], HAND_REST)
    assert np.all(scene.buttons.travel(d) == 0) and not scene.buttons.down.any()
    assert d.time == 0
    # home: the fingertip hovers above the table, pointing down
    assert scene.tool_position()[2] > 0.75 + 0.1
    assert scene.tool_rotation()[:, 0] @ [0, 0, -1] > 0.999
    full = scene.full_q(scene.home + 0.01)
    np.testing.assert_allclose(full[scene.qadr], scene.home + 0.01)
    assert np.all(full[scene.buttons.qpos_adr] == 0)


def test_the_resting_scene_presses_nothing(scene) -> None:
    """One second of the arm holding home and the hand at rest: no travel, no touch, no press."""
    scene.reset()
    hand = Hand(scene)
    hand.move(HAND_REST, 1.0)
    assert hand.events == []
    assert np.max(hand.travel) < 0.5e-3
    assert np.all(scene.buttons.touch(scene.data) == 0)


def test_unknown_fire_raises_scene_error_naming_it(scene) -> None:
    with pytest.raises(SceneError, match="'F'"):
        scene.button_top("robot", "F")


def test_unknown_button_names() -> None:
    assert button_name("robot", "C") == "button_robot_C"
    with pytest.raises(UnknownButtonError, match="'F'"):
        button_name("human", "F")
    with pytest.raises(UnknownButtonError, match="'left'"):
        button_name("left", "A")


def test_button_bank_rejects_inverted_hysteresis(scene) -> None:
    with pytest.raises(ValueError, match="release"):
        ButtonBank(scene.model, press=0.003, release=0.006)
    with pytest.raises(UnknownButtonError):
        ButtonBank(scene.model, prefix="nope/")
    assert 0 < RELEASE_TRAVEL < PRESS_TRAVEL < 0.010


# ------------------------------------------------------------------------------ button physics


@pytest.mark.parametrize("house", HOUSES)
def test_the_hand_presses_each_human_button(scene, house) -> None:
    scene.reset()
    hand = Hand(scene)
    hand.move(hand.over(house, 0.03), 0.3)
    hand.move(hand.over(house, -0.009), 0.25)
    hand.move(hand.over(house, -0.009), 0.1)
    i = scene.buttons.index("human", house)
    travel = np.array(hand.travel)
    assert [(e.side, e.house) for e in hand.events] == [("human", house)]
    assert travel[:, i].max() > PRESS_TRAVEL
    assert np.delete(travel, i, axis=1).max() < 1e-3, "no other button moves beyond 1 mm"


def test_hysteresis_one_event_per_press(scene) -> None:
    """Pressed and held: one event. Released past the re-arm travel and pressed again: a second
    event. A partial release (cap still beyond 3 mm) does not re-arm."""
    scene.reset()
    hand = Hand(scene)
    i = scene.buttons.index("human", "B")
    hand.move(hand.over("B", 0.02), 0.3)
    assert hand.events == []
    hand.move(hand.over("B", -0.009), 0.3)
    assert len(hand.events) == 1
    first = hand.events[0]
    assert (first.side, first.house) == ("human", "B")
    assert first.time == pytest.approx(scene.data.time, abs=0.3)
    hand.move(hand.over("B", -0.009), 1.0)  # hold
    assert len(hand.events) == 1, "holding the button down is one press"
    assert scene.buttons.down[i]
    hand.travel.clear()
    hand.move(hand.over("B", -0.0045), 0.3)  # partial release: the cap stays beyond 3 mm
    hand.move(hand.over("B", -0.009), 0.3)
    assert min(t[i] for t in hand.travel) > RELEASE_TRAVEL
    assert len(hand.events) == 1, "a partial release does not re-arm"
    hand.move(hand.over("B", 0.02), 0.3)  # full release
    assert scene.buttons.travel(scene.data)[i] < RELEASE_TRAVEL
    assert not scene.buttons.down[i]
    hand.move(hand.over("B", -0.009), 0.3)
    assert [(e.side, e.house) for e in hand.events] == [("human", "B")] * 2
    assert hand.events[1].time > first.time + 1.5


def test_touch_without_travel_is_no_press(scene) -> None:
    """Resting the fingertip on the cap (touch > 0, travel below 6 mm) does not register."""
    scene.reset()
    hand = Hand(scene)
    i = scene.buttons.index("human", "E")
    hand.move(hand.over("E", 0.02), 0.3)
    hand.move(hand.over("E", -0.003), 0.3)
    assert scene.buttons.touch(scene.data)[i] > 0
    assert 0 < scene.buttons.travel(scene.data)[i] < PRESS_TRAVEL
    assert hand.events == []


# ---------------------------------------------------------------------------------- the lights


@pytest.mark.parametrize(
    "state", [(0, 0, 0, 0, 0), (3, 0, 1, 0, 4), (1, 2, 3, 2, 1), (4, 4, 4, 4, 4), (0, 4, 2, 3, 1)]
)
def test_lights_show_exactly_the_state(scene, state) -> None:
    lights = scene.lights
    lights.show(state)
    expected = tuple(x if 1 <= x <= 3 else 0 for x in state)
    assert lights.read() == expected
    assert lights.state == state
    m = scene.model
    for i, x in enumerate(state):
        for k in range(3):
            rgba = m.geom_rgba[lights.lights[i, k]]
            np.testing.assert_allclose(rgba, LIGHT_ON if k < expected[i] else LIGHT_OFF)
        cup = m.geom_rgba[lights.cups[i]]
        if x == BURNED:
            np.testing.assert_allclose(cup, lights.charred)
        else:
            np.testing.assert_allclose(cup, lights.cup_rgba[i])


def test_a_house_burned_then_shown_again_gets_its_cup_back(scene) -> None:
    scene.lights.show((4, 4, 4, 4, 4))
    scene.lights.show((0, 1, 0, 1, 0))
    np.testing.assert_allclose(scene.model.geom_rgba[scene.lights.cups], scene.lights.cup_rgba)
    assert scene.lights.read() == (0, 1, 0, 1, 0)


@pytest.mark.parametrize("bad", [(1, 2, 3), (0, 0, 0, 0, 5), (0, -1, 0, 0, 0)])
def test_lights_reject_a_bad_state(scene, bad) -> None:
    before = scene.model.geom_rgba.copy()
    with pytest.raises(ValueError, match="intensities"):
        scene.lights.show(bad)
    np.testing.assert_array_equal(scene.model.geom_rgba, before)


def test_lights_mirror_needs_the_geoms(scene) -> None:
    with pytest.raises(KeyError, match="light_X_k"):
        LightsMirror(scene.model, prefix="nope/")
