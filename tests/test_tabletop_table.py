"""The embodied fire table (perturb_robot.tabletop.table, perturb_robot.tabletop.embodiment) under
real physics: the arm reaches
and presses exactly its own button for each robot action, the partner's mocap hand presses its
own, a joint action presses both, WAIT presses nothing, the tool never comes near the table top,
a press cycle fits its simulated time, failed presses raise, and through a whole episode of
``play_round`` the lights mirror the MDP state after every step.

Recording: the module's table is built with ``fps`` above the physics rate, so its ``on_frame``
hook runs after every physics step of ``FireTable.execute`` and records the tool position, every
button's travel and the contacts — the table's own execution path, observed from outside.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pytest

import perturb_robot.tabletop  # noqa: F401  (chooses MUJOCO_GL before MuJoCo loads)

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mink")
pytest.importorskip("pinocchio")
pytest.importorskip("dm_control")

from perturb_robot.domains.fire import BURNED, HOUSES, WAIT, FireTask, decode_fire  # noqa: E402
from perturb_robot.learning.q_learning import q_learning  # noqa: E402
from perturb_robot.tabletop.buttons import PRESS_TRAVEL  # noqa: E402
from perturb_robot.tabletop.embodiment import TabletopEmbodiment  # noqa: E402
from perturb_robot.tabletop.table import (  # noqa: E402
    CYCLE,
    DT_REF,
    MAX_CYCLE,
    FireTable,
    PressError,
    StepReport,
    action_house,
)
from perturb_robot.team.colearning import (  # noqa: E402
    CoLearningConfig,
    Robot,
    Round,
    play_round,
)
from perturb_robot.team.partners import make_partner  # noqa: E402

ROBOT_ACTIONS = list(range(len(HOUSES)))
TABLE_TOP_Z = 0.75


@dataclass
class Recording:
    t: list[float] = field(default_factory=list)
    tool: list[np.ndarray] = field(default_factory=list)
    travel: list[np.ndarray] = field(default_factory=list)
    contacts: set[tuple[str, str]] = field(default_factory=set)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.t), np.array(self.tool), np.array(self.travel)


class Recorder:
    """``on_frame`` hook: records the scene after every physics step."""

    def __init__(self) -> None:
        self.table: FireTable | None = None
        self.rec = Recording()

    def __call__(self, data) -> None:
        s = self.table.scene
        self.rec.t.append(float(data.time))
        self.rec.tool.append(data.site_xpos[s.tool_site].copy())
        self.rec.travel.append(s.buttons.travel(data))
        for c in data.contact[: data.ncon]:
            names = sorted((s.model.geom(c.geom1).name, s.model.geom(c.geom2).name))
            self.rec.contacts.add((names[0], names[1]))


@dataclass
class Run:
    report: StepReport
    t: np.ndarray  # s since the start of the execute
    tool: np.ndarray
    travel: np.ndarray
    contacts: set[tuple[str, str]]
    steps: int


@pytest.fixture(scope="module")
def rig() -> tuple[FireTable, Recorder]:
    rec = Recorder()
    # 1 kHz "frames" against 500 Hz physics: on_frame runs after every physics step
    table = FireTable(on_frame=rec, fps=1000.0)
    rec.table = table
    return table, rec


def execute(rig, human_action: int, robot_action: int) -> Run:
    table, recorder = rig
    recorder.rec = Recording()
    t0, n0 = table.scene.data.time, table.physics_steps
    report = table.execute(human_action, robot_action)
    t, tool, travel = recorder.rec.arrays()
    steps = table.physics_steps - n0
    assert len(t) == steps, "the recorder saw every physics step"
    return Run(report, t - t0, tool, travel, recorder.rec.contacts, steps)


def bank_index(table: FireTable, side: str, house: str) -> int:
    return table.scene.buttons.index(side, house)


# ------------------------------------------------------------------------------------ reaching


@pytest.mark.parametrize("house", HOUSES)
def test_ik_reaches_every_hover_pose_within_2_mm(rig, house) -> None:
    table, _ = rig
    assert table.reach_error(house) < 2e-3
    target = table.targets(house)["hover"]
    q = table.ik.solve(table.q_home_full, target, table.down, tol=5e-4)
    assert np.linalg.norm(table.ik.tool_position(q) - target) < 2e-3
    # the plan's hover waypoint is that pose
    qs, _, _ = table.plan(house)
    i_hover = table.segment_starts[house][1][1] - 1  # the last hover reference
    planned = table.ik.tool_position(table.scene.full_q(qs[i_hover]))
    assert np.linalg.norm(planned - target) < 2e-3


@pytest.mark.parametrize("house", HOUSES)
def test_the_physical_tool_reaches_the_hover_waypoint(rig, house) -> None:
    """Executing the plan in physics, the actual tool site is within a few mm of the hover
    target while the hover waypoint is the reference."""
    table, _ = rig
    run = execute(rig, WAIT, HOUSES.index(house))
    steps_per_ref = round(DT_REF / table.scene.model.opt.timestep)
    i_hover = table.segment_starts[house][1][1] - 1  # the last hover reference
    at_hover = run.tool[i_hover * steps_per_ref : (i_hover + 1) * steps_per_ref]
    err = np.linalg.norm(at_hover - table.targets(house)["hover"], axis=1)
    assert len(err) == steps_per_ref
    assert err.max() < 3e-3, f"{err.max() * 1e3:.2f} mm"
    # and back at the ready pose when the cycle ends
    assert np.linalg.norm(run.tool[-1] - table.ready) < 3e-3


# ------------------------------------------------------------------------------------ pressing


@pytest.mark.parametrize("house", HOUSES)
def test_each_robot_action_presses_exactly_its_button(rig, house) -> None:
    table, _ = rig
    a = HOUSES.index(house)
    run = execute(rig, WAIT, a)
    r = run.report
    assert r.robot_action == house and r.human_action == "WAIT"
    assert r.robot_press_registered is True and r.human_press_registered is None
    assert r.attempts == 1
    assert r.presses == [("robot", house)]
    i = bank_index(table, "robot", house)
    assert run.travel[:, i].max() > PRESS_TRAVEL, "pushed past the press travel"
    others = np.delete(run.travel, i, axis=1)
    assert others.max() < 1e-3, f"another button moved {others.max() * 1e3:.2f} mm"
    assert run.travel[-1, i] < 1e-3, "released at the end of the cycle"


@pytest.mark.parametrize("house", HOUSES)
def test_the_partner_presses_each_human_button(rig, house) -> None:
    table, _ = rig
    run = execute(rig, HOUSES.index(house), WAIT)
    r = run.report
    assert r.human_press_registered is True and r.robot_press_registered is None
    assert r.presses == [("human", house)]
    i = bank_index(table, "human", house)
    assert run.travel[:, i].max() > PRESS_TRAVEL
    assert np.delete(run.travel, i, axis=1).max() < 1e-3


def test_wait_and_wait_presses_nothing(rig) -> None:
    table, _ = rig
    q0 = table.scene.q
    run = execute(rig, WAIT, WAIT)
    r = run.report
    assert (r.robot_action, r.human_action) == ("WAIT", "WAIT")
    assert r.presses == [] and r.attempts == 1
    assert r.robot_press_registered is None and r.human_press_registered is None
    assert run.travel.max() < 1e-3
    assert np.abs(table.scene.q - q0).max() < 2e-3, "the arm held still"
    assert not any(a.startswith("pr2_arm/") or b.startswith("pr2_arm/") for a, b in run.contacts)


@pytest.mark.parametrize("house", ["C", "A"])
def test_both_press_at_once(rig, house) -> None:
    table, _ = rig
    a = HOUSES.index(house)
    run = execute(rig, a, a)
    r = run.report
    assert r.robot_press_registered is True and r.human_press_registered is True
    assert sorted(r.presses) == [("human", house), ("robot", house)]
    pressed = [bank_index(table, "robot", house), bank_index(table, "human", house)]
    assert np.all(run.travel[:, pressed].max(axis=0) > PRESS_TRAVEL)
    assert np.delete(run.travel, pressed, axis=1).max() < 1e-3


def test_robot_and_partner_press_different_fires(rig) -> None:
    run = execute(rig, HOUSES.index("E"), HOUSES.index("B"))
    assert sorted(run.report.presses) == [("human", "E"), ("robot", "B")]
    assert run.report.robot_press_registered and run.report.human_press_registered


@pytest.mark.parametrize("house", HOUSES)
def test_only_the_fingertip_touches_and_only_its_own_cap(rig, house) -> None:
    """No arm link touches the table or a cup: the arm's only contact is its fingertip on its
    own button's cap; the hand's only contact is its finger on the partner's own cap."""
    run = execute(rig, HOUSES.index(house), HOUSES.index(house))
    assert run.contacts == {
        (f"button_robot_{house}_cap", "pr2_arm/fingertip_collision"),
        (f"button_human_{house}_cap", "human_finger"),
    }


@pytest.mark.parametrize("house", HOUSES)
def test_the_tool_stays_above_the_table_top(rig, house) -> None:
    table, _ = rig
    s = table.scene
    top = s.model.geom("table_top")
    top_z = s.data.geom_xpos[top.id][2] + s.model.geom_size[top.id][2]
    assert top_z == pytest.approx(TABLE_TOP_Z, abs=1e-9)
    run = execute(rig, WAIT, HOUSES.index(house))
    clearance = run.tool[:, 2].min() - top_z
    assert clearance >= 5e-3, f"tool {clearance * 1e3:.1f} mm above the table top"
    tip = s.model.geom_size[s.model.geom("pr2_arm/fingertip_collision").id, 0]
    assert clearance - tip >= 5e-3, "the fingertip's surface too"


def test_a_press_cycle_fits_its_simulated_time(rig) -> None:
    """Speed sanity in simulated time (no wall-clock asserts)."""
    table, _ = rig
    dt = table.scene.model.opt.timestep
    assert CYCLE <= 2.0
    run = execute(rig, WAIT, HOUSES.index("D"))
    assert run.steps * dt == pytest.approx(run.report.sim_seconds, abs=1e-9)
    assert run.report.sim_seconds <= 2.0
    assert run.steps <= round(2.0 / dt)
    wait = execute(rig, WAIT, WAIT)
    assert wait.report.sim_seconds == pytest.approx(CYCLE, abs=dt / 2)


@pytest.mark.parametrize("house", list(HOUSES))
def test_a_robot_press_cycle_lasts_its_plan_within_the_bound(rig, house) -> None:
    """The nominal cycle is CYCLE; a far button stretches the big moves (speed limits) up to
    MAX_CYCLE = 2 s."""
    table, _ = rig
    run = execute(rig, WAIT, HOUSES.index(house))
    n_refs = len(table.plan(house)[0])
    dt = table.scene.model.opt.timestep
    assert run.report.sim_seconds == pytest.approx(n_refs * DT_REF, abs=dt)
    assert CYCLE - dt <= run.report.sim_seconds <= MAX_CYCLE


# --------------------------------------------------------------------------- plan smoothness

JUNCTION_JUMP = 2e-3  # rad between consecutive references where two at-rest segments meet


def test_the_plan_is_continuous_where_segments_meet(rig) -> None:
    table, _ = rig
    jumps = {}
    for house in HOUSES:
        qs, _, _ = table.plan(house)
        for label, i in table.segment_starts[house][1:]:
            jumps[house, label] = float(np.abs(qs[i] - qs[i - 1]).max())
    bad = {k: round(v * 1e3, 1) for k, v in jumps.items() if v > JUNCTION_JUMP}
    assert not bad, f"reference jumps (mrad): {bad}"


# PR2's joint velocity limits (rad/s), from models/README.md and the pr2_arm.xml header.
PR2_VELOCITY = np.array([2.088, 2.082, 3.27, 3.3, 3.6, 3.078, 3.6])


@pytest.mark.parametrize("house", list(HOUSES))
def test_planned_joint_speeds_respect_pr2_velocity_limits(rig, house) -> None:
    table, _ = rig
    _, qds, _ = table.plan(house)
    ratio = np.abs(qds).max(axis=0) / PR2_VELOCITY
    assert ratio.max() <= 1.0, f"peak speed / PR2 limit per joint: {np.round(ratio, 2)}"


# -------------------------------------------------------------------------------------- errors


def test_action_house_maps_actions_and_rejects_unknown_ones() -> None:
    assert [action_house(a) for a in ROBOT_ACTIONS] == list(HOUSES)
    assert action_house(WAIT) is None
    for bad in (7, -1, 6):
        with pytest.raises(ValueError, match=f"unknown fire action {bad}:"):
            action_house(bad)


def test_execute_rejects_an_unknown_action_before_moving(rig) -> None:
    table, _ = rig
    t0 = table.scene.data.time
    with pytest.raises(ValueError, match="action 7:"):
        table.execute(WAIT, 7)
    with pytest.raises(ValueError, match="action 9:"):
        table.execute(9, WAIT)
    assert table.scene.data.time == t0


def test_a_press_that_cannot_register_is_retried_then_raises() -> None:
    """Physically prevent the press (the cap's travel limited to 4 mm): one retry, then
    PressError with the report; the partner's side likewise."""
    table = FireTable()
    m = table.scene.model
    m.jnt_range[m.joint("button_robot_B_joint").id] = [-0.004, 0.0]
    with pytest.raises(PressError, match="robot's press of B") as exc:
        table.execute(WAIT, HOUSES.index("B"))
    rep = exc.value.report
    assert rep["attempts"] == 2 and rep["robot_press_registered"] is False
    assert rep["presses"] == []
    assert rep["sim_seconds"] > 2 * CYCLE - 1e-9
    m.jnt_range[m.joint("button_human_D_joint").id] = [-0.004, 0.0]
    with pytest.raises(PressError, match="partner's press of D") as exc:
        table.execute(HOUSES.index("D"), HOUSES.index("A"))
    rep = exc.value.report
    assert rep["attempts"] == 2
    assert rep["robot_press_registered"] is True, "the robot's press is not repeated"
    assert rep["human_press_registered"] is False
    assert rep["presses"] == [["robot", "A"]]


# ----------------------------------------------------------------------- a whole embodied round


def lit(levels) -> tuple[int, ...]:
    return tuple(x if 1 <= x <= 3 else 0 for x in levels)


def test_lights_match_the_mdp_through_an_episode() -> None:
    task = FireTask(9, 2)
    res = q_learning(task, 30_000, local=True, seed=0)
    robot = Robot("perturbation-q", res.Q, res.Q_local)
    cfg = CoLearningConfig(
        condition="perturbation-q", offline_episodes=1, round_episodes=0, decision_episodes=1
    )
    rnd = Round("train-1", 1, (9, 2), 0)
    io = TabletopEmbodiment()
    partner = make_partner("rational")
    scene = io.table.scene
    s0 = task.initial_states()[0]
    io.round_started(rnd, task, s0)
    assert scene.lights.read() == lit(decode_fire(s0))

    seen: list[tuple] = []

    def on_step(r) -> None:
        io.step_done(task, r, [])
        levels = decode_fire(r.next_state)
        cups = scene.model.geom_rgba[scene.lights.cups]
        charred = [bool(np.allclose(c, scene.lights.charred)) for c in cups]
        seen.append((r, scene.lights.read(), levels, charred))

    steps = play_round(
        task, robot, partner, rnd, cfg, model=task, seed=1, on_step=on_step, execute=io.perform
    )
    assert steps and len(seen) == len(steps) == len(io.reports)
    assert len(io.lights_checked) == len(steps) and all(io.lights_checked)
    burned_seen = False
    for r, shown, levels, charred in seen:
        assert shown == lit(levels), (decode_fire(r.state), shown, levels)
        assert charred == [x == BURNED for x in levels]
        burned_seen |= any(charred)
        emb = r.embodiment
        names = task.action_names
        assert emb["robot_action"] == names[r.exchange.robot_action]
        assert emb["human_action"] == names[r.exchange.human_action]
        assert emb["robot_press_registered"] is (None if r.exchange.robot_action == WAIT else True)
        assert emb["human_press_registered"] is (None if r.exchange.human_action == WAIT else True)
    assert burned_seen, "wind 9 burns a house out in this episode: the charred cup was checked"
    for a, b in itertools.pairwise(steps):
        assert b.state == a.next_state
    assert steps[-1].done or len(steps) == cfg.horizon_rounds
    io.close()
    assert io.frames == 0, "no renderer, no frames"
