"""The shared TeamMDP machinery: joint-action coding, start modes, task keys and their errors."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from perturb_robot.domains import (
    DOMAINS,
    START_MODES,
    FireTask,
    GridTask,
    TeamMDP,
    make_task,
    parse_task,
)
from perturb_robot.domains.base import KIND_FIRE, KIND_GRID
from perturb_robot.domains.fire import decode_fire
from perturb_robot.errors import InvalidParameterError, InvalidStateError, PerturbRobotError
from perturb_robot.vocabulary import N_LEVELS


def three_agent_tasks():
    return [
        FireTask(2, 3, n_agents=3),
        GridTask((9, 9), n_agents=3, start=[(4, 4), (5, 5), (0, 0)]),
    ]


# -- joint actions ------------------------------------------------------------------------------
@pytest.mark.parametrize("task", [FireTask(0, 0), GridTask((9, 9))], ids=["fire", "grid"])
def test_two_agent_joint_action_is_human_major(task):
    n = task.n_actions
    assert task.n_joint == n * n
    seen = set()
    for a_h, a_r in itertools.product(range(n), repeat=2):
        joint = task.joint_action(a_h, a_r)
        assert joint == a_h * n + a_r
        assert task.split_joint(joint) == (a_h, a_r)
        # Names work as well as indices (case and surrounding spaces ignored).
        names = task.action_names
        assert task.joint_action(names[a_h], f" {names[a_r].lower()} ") == joint
        seen.add(joint)
    assert seen == set(range(task.n_joint))


@pytest.mark.parametrize("task", [FireTask(0, 0), GridTask((9, 9))], ids=["fire", "grid"])
def test_q_table_reshapes_to_human_by_robot(task):
    n = task.n_actions
    q = np.arange(7 * task.n_joint, dtype=float).reshape(7, task.n_joint)
    q3 = q.reshape(7, n, n)
    for joint in range(task.n_joint):
        a_h, a_r = task.split_joint(joint)
        assert q[3, joint] == q3[3, a_h, a_r]


@pytest.mark.parametrize("task", three_agent_tasks(), ids=["fire", "grid"])
def test_three_agent_joint_action_roundtrip(task):
    n = task.n_actions
    assert task.n_joint == n**3
    assert task.agent_names == ("agent0", "agent1", "agent2")
    for acts in itertools.product(range(n), repeat=3):
        joint = task.joint_action(*acts)
        assert joint == (acts[0] * n + acts[1]) * n + acts[2]
        assert task.split_joint(joint) == acts
    # Agent 0 is the most significant digit, the last agent the least.
    assert task.joint_action(1, 0, 0) == n * n
    assert task.joint_action(0, 0, 1) == 1


def test_fire_joint_names():
    task = FireTask(0, 0)
    assert task.joint_action("C", "WAIT") == 2 * 6 + 5
    assert task.split_joint(35) == (5, 5)
    assert task.agent_names == ("human", "robot")


@pytest.mark.parametrize("task", [FireTask(0, 0), GridTask((9, 9))], ids=["fire", "grid"])
def test_joint_action_errors(task):
    with pytest.raises(InvalidStateError, match="expected 2 actions"):
        task.joint_action(0)
    with pytest.raises(InvalidStateError, match="expected 2 actions"):
        task.joint_action(0, 0, 0)
    with pytest.raises(InvalidStateError, match="'FLY'"):
        task.joint_action(0, "FLY")
    with pytest.raises(InvalidStateError, match=re.escape(f"0..{task.n_actions - 1}")):
        task.joint_action(task.n_actions, 0)
    with pytest.raises(InvalidStateError, match="-1"):
        task.action_index(-1)
    for bad in (-1, task.n_joint):
        with pytest.raises(InvalidStateError, match=re.escape(f"{bad}")):
            task.split_joint(bad)
    with pytest.raises(InvalidStateError, match=re.escape(str(task.n_states))):
        task.check_state(task.n_states)


def test_unknown_action_message_lists_the_actions():
    with pytest.raises(InvalidStateError) as info:
        FireTask(0, 0).action_index("jump")
    assert "'jump'" in str(info.value)
    assert "A, B, C, D, E, WAIT" in str(info.value)


def test_errors_are_value_errors():
    assert issubclass(InvalidParameterError, ValueError)
    assert issubclass(InvalidStateError, ValueError)
    assert issubclass(InvalidStateError, PerturbRobotError)


# -- start modes --------------------------------------------------------------------------------
def test_start_modes_fire():
    task = FireTask(5, 0, initial=[(1, 0, 0, 0, 0), (0, 3, 0, 0, 2)])
    starts = task.start_states("task")
    assert starts.dtype == np.int64
    assert starts.tolist() == task.initial_states()
    assert task.start_states().tolist() == starts.tolist()  # "task" is the default
    rnd = task.start_states("random")
    assert rnd.dtype == np.int64
    assert len(rnd) == 4**5 - 1
    assert not any(task.is_goal(int(s)) for s in rnd)


def test_start_modes_grid():
    task = GridTask((9, 9))
    assert task.start_states("task").tolist() == [task.encode((4, 4), (5, 5))]
    rnd = task.start_states("random")
    assert rnd.dtype == np.int64
    assert len(rnd) == task.n_states - 1
    assert task.encode((9, 9), (9, 9)) not in set(rnd.tolist())


def test_unknown_start_mode():
    assert START_MODES == ("task", "random")
    with pytest.raises(InvalidParameterError, match=r"'anywhere'.*task, random"):
        FireTask(0, 0).start_states("anywhere")


@pytest.mark.parametrize("task", [FireTask(9, 9), GridTask((3, 3))], ids=["fire", "grid"])
def test_domain_goal_mask_matches_the_generic_one(task):
    assert np.array_equal(task.goal_mask(), TeamMDP.goal_mask(task))
    generic = TeamMDP.random_start_states(task)  # every non-goal state
    if task.domain == "grid":
        assert np.array_equal(task.random_start_states(), generic)
    else:  # the fire task starts only from fires at 0–3, never with a house already burned
        own = set(task.random_start_states().tolist())
        assert own < set(generic.tolist())
        assert len(generic) == 5**5 - 2**5


def test_plain_python_step_samples_from_the_exact_distribution():
    task = FireTask(5, 5)
    s, joint = task.initial_states()[0], task.joint_action("B", "B")
    dist = task.transition_distribution(s, joint)
    rng = np.random.default_rng(0)
    for _ in range(50):
        s2, r, done = task.step(s, joint, rng)
        assert s2 in dist
        assert r == dist[s2][1]
        assert done == task.is_goal(s2)


def test_kernel_kinds():
    assert FireTask().kernel_kind == KIND_FIRE
    assert GridTask((9, 9)).kernel_kind == KIND_GRID
    assert KIND_FIRE != KIND_GRID


# -- parse_task / make_task ---------------------------------------------------------------------
@pytest.mark.parametrize(
    ("domain", "text", "key"),
    [
        ("fire", "7,3", (7, 3)),
        ("fire", "[7,3]", (7, 3)),
        ("fire", " 1 , 9 ", (1, 9)),
        ("fire", "2.5,0", (2.5, 0)),
        ("grid", "4,6", (4, 6)),
        ("grid", "(4,6)", (4, 6)),
    ],
)
def test_parse_task(domain, text, key):
    parsed = parse_task(domain, text)
    assert parsed == key
    if domain == "fire":
        assert all(isinstance(v, int) for v, k in zip(parsed, key, strict=True) if k == int(k))
    task = make_task(domain, parsed)
    assert task.domain == domain
    assert list(task.task_key()) == list(key)


@pytest.mark.parametrize(
    ("domain", "text", "match"),
    [
        ("fire", "7", "'7'.*W,D"),
        ("fire", "x,3", "'x,3'.*W,D"),
        ("fire", "1,2,3", "'1,2,3'"),
        ("fire", "", "''"),
        ("grid", "4.5,6", "'4.5,6'.*ROW,COL"),
        ("grid", "four,6", "'four,6'"),
    ],
)
def test_parse_task_rejects_malformed_text(domain, text, match):
    with pytest.raises(InvalidParameterError, match=match):
        parse_task(domain, text)


@pytest.mark.parametrize(
    ("domain", "text", "match"),
    [
        ("fire", "10,3", r"wind=10.*0\.\.9"),
        ("fire", "3,-1", r"dryness=-1.*0\.\.9"),
        ("grid", "4,10", "off the grid"),
        ("grid", "2,5", "is a pit"),
    ],
)
def test_parse_task_checks_ranges(domain, text, match):
    with pytest.raises(InvalidParameterError, match=match):
        parse_task(domain, text)


def test_make_task():
    assert DOMAINS == ("fire", "grid")
    fire = make_task("fire", (7, 3))
    assert isinstance(fire, FireTask)
    assert (fire.wind, fire.dryness) == (7.0, 3.0)
    fire3 = make_task("fire", (1, 9), n_agents=3, max_spread=2)
    assert (fire3.n_agents, fire3.max_spread) == (3, 2)
    grid = make_task("grid", (4, 6))
    assert isinstance(grid, GridTask)
    assert grid.goal == (4, 6)
    assert make_task("grid", (4, 6), p_intended=0.7).p_intended == 0.7


@pytest.mark.parametrize("call", [make_task, parse_task], ids=["make_task", "parse_task"])
def test_unknown_domain(call):
    arg = (1, 2) if call is make_task else "1,2"
    with pytest.raises(InvalidParameterError, match=r"'chess'.*fire, grid"):
        call("chess", arg)


def test_make_task_range_errors():
    with pytest.raises(InvalidParameterError, match=r"wind=10"):
        make_task("fire", (10, 0))
    with pytest.raises(InvalidParameterError, match=r"goal cell \(0, 10\)"):
        make_task("grid", (0, 10))


@pytest.mark.parametrize("text", ["nan,3", "3,nan", "inf,3"])
def test_parse_task_rejects_nan_and_inf(text):
    with pytest.raises(InvalidParameterError, match=re.escape(repr(text))):
        parse_task("fire", text)


@pytest.mark.parametrize(("domain", "key"), [("fire", (7,)), ("grid", (1, 2, 3))])
def test_make_task_rejects_a_key_that_is_not_a_pair(domain, key):
    with pytest.raises(InvalidParameterError, match=re.escape(repr(key))):
        make_task(domain, key)


def _one_hot(value: int, size: int) -> list[float]:
    return [1.0 if k == value else 0.0 for k in range(size)]


def _plain_features(task: TeamMDP, s: int, joint: int, s2: int) -> list[float]:
    """RBDist's encoding of one ⟨s, a, s'⟩, built from the domain's own decoding: each house's
    intensity (fire) or each agent's row and column (grid), each action, one-hot."""

    def state(x: int) -> list[float]:
        if isinstance(task, FireTask):
            return [v for lvl in decode_fire(x) for v in _one_hot(lvl, N_LEVELS)]
        cells = task.decode(x)
        return [v for r, c in cells for v in _one_hot(r, task.rows) + _one_hot(c, task.cols)]

    acts = [v for a in task.split_joint(joint) for v in _one_hot(a, task.n_actions)]
    return state(s) + acts + state(s2)


@pytest.mark.parametrize(
    "task",
    [FireTask(5, 5), GridTask((4, 6)), *three_agent_tasks()],
    ids=lambda t: f"{t.domain}-{t.n_agents}",
)
def test_transition_features_are_each_digit_one_hot(task):
    rng = np.random.default_rng(7)
    s, s2 = rng.integers(task.n_states, size=(2, 200))
    joint = rng.integers(task.n_joint, size=200)
    X = task.transition_features(s, joint, s2)
    samples = zip(s.tolist(), joint.tolist(), s2.tolist(), strict=True)
    expected = np.array([_plain_features(task, *t) for t in samples])
    assert X.dtype == np.float64 and X.shape == expected.shape
    np.testing.assert_array_equal(X, expected)
    assert (X.sum(axis=1) == 2 * len(task.state_radices) + task.n_agents).all()


def test_transition_features_refuse_mismatched_samples():
    with pytest.raises(InvalidParameterError, match="one value per sample"):
        FireTask(5, 5).transition_features([0, 1], [0], [0, 1])
