"""The collaborative GridWorld of §5.2: the compiled sampler, the exact distribution and the
paper's rules, checked against each other and against rules written out here independently."""

from __future__ import annotations

import math
import re
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

from perturb_robot.domains import GridTask
from perturb_robot.domains.gridworld import grid_step, load_layout
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.learning.kernels import env_reset, env_step, seed_kernel

UP, DOWN, LEFT, RIGHT, WAIT = range(5)
LAYOUT = load_layout()
TOKENS = [tuple(c) for c in LAYOUT["tokens"]]
PITS = [tuple(c) for c in LAYOUT["pits"]]
NON_PIT_CELLS = [(r, c) for r in range(10) for c in range(10) if (r, c) not in PITS]


# -- helpers written from the paper's rules, independent of the package -------------------------
def cells_of(s: int, n_agents: int = 2, rows: int = 10, cols: int = 10):
    """State index → agent cells, agent 0 most significant."""
    n = rows * cols
    return tuple(divmod((s // n ** (n_agents - 1 - k)) % n, cols) for k in range(n_agents))


def rule_reward(task: GridTask, s: int, s2: int) -> float:
    """−1 per step; +1 per token entered alone, +5 for a token entered together; −5 per agent
    ending on a pit; +20 when every agent is on the goal."""
    before = cells_of(s, task.n_agents, task.rows, task.cols)
    after = cells_of(s2, task.n_agents, task.rows, task.cols)
    r = -1.0
    entered = Counter(a for b, a in zip(before, after, strict=True) if a in task.tokens and a != b)
    r += sum(5.0 if k >= 2 else 1.0 for k in entered.values())
    r -= 5.0 * sum(1 for a in after if a in task.pits)
    if all(a == task.goal for a in after):
        r += 20.0
    return r


def cell_dist(task: GridTask, dist: dict) -> dict:
    return {task.decode(s2): p for s2, (p, _r) in dist.items()}


def assert_cells(task: GridTask, dist: dict, expected: dict) -> None:
    got = cell_dist(task, dist)
    assert set(got) == set(expected), got
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, abs=1e-12), k


def kernel_samples(task, s: int, joint: int, n: int, seed: int):
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(64, np.int64)
    seed_kernel(seed)
    out_s2 = np.empty(n, np.int64)
    out_r = np.empty(n)
    out_done = np.empty(n, bool)
    for i in range(n):
        env_reset(kind, work)  # each sample is an episode's first step
        out_s2[i], out_r[i], out_done[i] = env_step(kind, p, cells, work, s, joint)
    return out_s2, out_r, out_done


def chi_square_pvalue(dist: dict, samples: np.ndarray) -> float:
    """Chi-square goodness of fit, pooling outcomes with expected count below 5."""
    n = len(samples)
    counts = Counter(samples.tolist())
    assert set(counts) <= set(dist), f"sampled outside the support: {set(counts) - set(dist)}"
    outcomes = sorted(dist, key=lambda o: dist[o][0])
    exp = np.array([dist[o][0] * n for o in outcomes])
    obs = np.array([counts.get(o, 0) for o in outcomes], dtype=float)
    small = exp < 5
    f_exp, f_obs = list(exp[~small]), list(obs[~small])
    if small.any():
        pooled_e, pooled_o = exp[small].sum(), obs[small].sum()
        if pooled_e < 5 and f_exp:
            f_exp[0] += pooled_e
            f_obs[0] += pooled_o
        else:
            f_exp.append(pooled_e)
            f_obs.append(pooled_o)
    if len(f_exp) < 2:
        assert f_obs[0] == n
        return 1.0
    f_exp = np.array(f_exp) * n / np.sum(f_exp)
    return float(chisquare(f_obs, f_exp).pvalue)


# -- strategies ---------------------------------------------------------------------------------
any_cell = st.tuples(st.integers(0, 9), st.integers(0, 9))
# Cells on or next to a token or pit, so that rewards other than −1 come up often.
SPECIAL = sorted(
    {
        (r + dr, c + dc)
        for r, c in TOKENS + PITS
        for dr, dc in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))
        if 0 <= r + dr < 10 and 0 <= c + dc < 10
    }
)
cell = st.one_of(any_cell, st.sampled_from(SPECIAL))


@st.composite
def grid_cases(draw):
    goal = draw(st.one_of(st.sampled_from(NON_PIT_CELLS), st.sampled_from(TOKENS)))
    p_int = draw(st.sampled_from([0.8, 0.8, 0.6, 1.0, 0.0]))
    task = GridTask(goal, p_intended=p_int)
    near_goal = st.tuples(
        st.integers(max(0, goal[0] - 1), min(9, goal[0] + 1)),
        st.integers(max(0, goal[1] - 1), min(9, goal[1] + 1)),
    )
    cells = [draw(st.one_of(cell, near_goal)) for _ in range(2)]
    return task, task.encode(*cells), draw(st.integers(0, task.n_joint - 1))


# -- 1. properties ------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(case=grid_cases(), seed=st.integers(0, 2**31 - 1))
def test_sampled_next_states_are_valid_and_in_the_exact_support(case, seed):
    task, s, joint = case
    dist = task.transition_distribution(s, joint)
    s2s, rs, dones = kernel_samples(task, s, joint, 30, seed)
    for s2, r, done in zip(s2s, rs, dones, strict=True):
        assert 0 <= s2 < task.n_states
        assert int(s2) in dist
        # Each agent moved at most one cell (4-neighbourhood or stayed).
        for (r0, c0), (r1, c1) in zip(task.decode(s), task.decode(int(s2)), strict=True):
            assert abs(r1 - r0) + abs(c1 - c0) <= 1
        assert r == pytest.approx(dist[int(s2)][1], abs=1e-9)
        assert bool(done) == task.is_goal(int(s2))


@settings(max_examples=150, deadline=None)
@given(case=grid_cases())
def test_exact_distribution_sums_to_one_and_rewards_follow_the_rule(case):
    task, s, joint = case
    dist = task.transition_distribution(s, joint)
    assert math.fsum(p for p, _ in dist.values()) == pytest.approx(1.0, abs=1e-9)
    for s2, (p, r) in dist.items():
        assert 0 < p <= 1 + 1e-12
        assert r == task.reward(s, s2)
        assert r == rule_reward(task, s, s2)


@settings(max_examples=300, deadline=None)
@given(before=st.tuples(cell, cell), after=st.tuples(cell, cell), goal=st.sampled_from(TOKENS))
def test_reward_rule_on_arbitrary_pairs(before, after, goal):
    task = GridTask(goal)
    s, s2 = task.encode(*before), task.encode(*after)
    assert task.reward(s, s2) == rule_reward(task, s, s2)


@settings(max_examples=200, deadline=None)
@given(cells=st.tuples(any_cell, any_cell), goal=st.sampled_from(NON_PIT_CELLS))
def test_is_goal_iff_every_agent_on_the_goal(cells, goal):
    task = GridTask(goal, start=[(0, 0) if goal != (0, 0) else (0, 1), goal])
    s = task.encode(*cells)
    assert task.is_goal(s) == (cells[0] == goal and cells[1] == goal)
    assert cells_of(s) == cells
    assert task.decode(s) == cells


def test_goal_mask_has_the_single_goal_state(grid_task):
    mask = grid_task.goal_mask()
    assert mask.shape == (10_000,)
    assert np.flatnonzero(mask).tolist() == [grid_task.encode((9, 9), (9, 9))]
    assert mask.tolist() == [grid_task.is_goal(s) for s in range(grid_task.n_states)]


# -- 2. exact distribution vs compiled sampling (chi-square) ------------------------------------
def _three() -> GridTask:
    return GridTask((9, 9), n_agents=3, start=[(4, 4), (5, 5), (0, 0)])


CHI_CASES = [
    (GridTask((9, 9)), ((5, 5), (4, 4)), (UP, RIGHT)),
    (GridTask((9, 9)), ((1, 2), (0, 3)), (RIGHT, DOWN)),  # both may enter token (1, 3)
    (GridTask((9, 9)), ((2, 4), (4, 2)), (RIGHT, RIGHT)),  # pits (2, 5), (4, 3)
    (GridTask((9, 9)), ((9, 8), (8, 9)), (RIGHT, DOWN)),  # goal and walls
    (GridTask((9, 0)), ((0, 0), (0, 9)), (LEFT, UP)),  # corners
    (GridTask((1, 3)), ((1, 2), (2, 3)), (RIGHT, UP)),  # goal on a token
    (GridTask((0, 0), p_intended=0.6), ((5, 1), (6, 4)), (DOWN, RIGHT)),
    (_three(), ((1, 2), (0, 3), (1, 4)), (RIGHT, DOWN, LEFT)),  # three enter one token
]


@pytest.mark.parametrize(
    ("task", "cells", "actions"), CHI_CASES, ids=[f"{c[1]}-{c[2]}" for c in CHI_CASES]
)
def test_sampler_matches_exact_distribution(task, cells, actions):
    s, joint = task.encode(*cells), task.joint_action(*actions)
    dist = task.transition_distribution(s, joint)
    s2s, rs, dones = kernel_samples(task, s, joint, 20_000, seed=2024)
    assert chi_square_pvalue(dist, s2s) > 1e-3
    exact_r = np.array([dist[int(x)][1] for x in s2s])
    np.testing.assert_allclose(rs, exact_r, rtol=0, atol=1e-9)
    assert dones.tolist() == [task.is_goal(int(x)) for x in s2s]


def test_chain_sampler_matches_exact_distribution():
    task = GridTask((0, 4), rows=1, cols=5, n_agents=1, start=[(0, 0)], tokens=[], pits=[])
    for pos in range(5):
        for a in range(5):
            dist = task.transition_distribution(pos, a)
            s2s, rs, _ = kernel_samples(task, pos, a, 3000, seed=pos * 5 + a)
            assert chi_square_pvalue(dist, s2s) > 1e-3
            assert all(r == dist[int(x)][1] for x, r in zip(s2s, rs, strict=True))


# -- 3. compiled sampler == the same function run as plain Python -------------------------------
@settings(max_examples=200, deadline=None)
@given(case=grid_cases(), seed=st.integers(0, 2**32 - 1))
def test_compiled_step_equals_plain_python_step(case, seed):
    task, s, joint = case
    p, cells = task.kernel_params()
    np.random.seed(seed)
    expected = grid_step.py_func(p, cells, np.zeros(64, np.int64), s, joint)
    seed_kernel(seed)
    got = grid_step(p, cells, np.zeros(64, np.int64), s, joint)
    assert (int(got[0]), float(got[1]), bool(got[2])) == (
        int(expected[0]),
        float(expected[1]),
        bool(expected[2]),
    )


def test_compiled_and_plain_python_streams_agree_over_an_episode():
    task = _three()
    p, cells = task.kernel_params()
    joints = np.random.default_rng(5).integers(0, task.n_joint, 300)

    def run(step):
        s, out = task.initial_states()[0], []
        for j in joints:
            s2, r, done = step(p, cells, np.zeros(64, np.int64), s, int(j))
            out.append((int(s2), float(r), bool(done)))
            s = task.initial_states()[0] if done else int(s2)
        return out

    np.random.seed(17)
    expected = run(grid_step.py_func)
    seed_kernel(17)
    assert run(grid_step) == expected


# -- 4. the paper's rules -----------------------------------------------------------------------
def test_sizes(grid_task):
    assert grid_task.n_states == 10_000
    assert grid_task.action_names == ("UP", "DOWN", "LEFT", "RIGHT", "WAIT")
    assert grid_task.n_joint == 25
    assert grid_task.agent_names == ("human", "robot")


@pytest.mark.parametrize(
    ("action", "intended", "sides"),
    [
        (UP, (4, 5), [(5, 4), (5, 6)]),
        (DOWN, (6, 5), [(5, 4), (5, 6)]),
        (LEFT, (5, 4), [(4, 5), (6, 5)]),
        (RIGHT, (5, 6), [(4, 5), (6, 5)]),
    ],
)
def test_moves_go_the_intended_way_80_percent_and_slip_sideways(grid_task, action, intended, sides):
    s = grid_task.encode((5, 5), (0, 9))
    dist = grid_task.transition_distribution(s, grid_task.joint_action(action, WAIT))
    assert_cells(
        grid_task,
        dist,
        {(intended, (0, 9)): 0.8, (sides[0], (0, 9)): 0.1, (sides[1], (0, 9)): 0.1},
    )


def test_two_agents_move_independently(grid_task):
    s = grid_task.encode((5, 5), (2, 2))
    dist = grid_task.transition_distribution(s, grid_task.joint_action(UP, LEFT))
    h = {(4, 5): 0.8, (5, 4): 0.1, (5, 6): 0.1}
    r = {(2, 1): 0.8, (1, 2): 0.1, (3, 2): 0.1}
    assert_cells(grid_task, dist, {(a, b): pa * pb for a, pa in h.items() for b, pb in r.items()})


def test_bumping_into_a_wall_stays_put(grid_task):
    s = grid_task.encode((0, 5), (0, 0))
    dist = grid_task.transition_distribution(s, grid_task.joint_action(UP, LEFT))
    human = {(0, 5): 0.8, (0, 4): 0.1, (0, 6): 0.1}
    robot = {(0, 0): 0.9, (1, 0): 0.1}  # LEFT blocked (0.8), slip UP blocked (0.1), DOWN (0.1)
    assert_cells(
        grid_task, dist, {(a, b): pa * pb for a, pa in human.items() for b, pb in robot.items()}
    )


def test_wait_is_deterministic_everywhere(grid_task):
    joint = grid_task.joint_action(WAIT, WAIT)
    for s in range(grid_task.n_states):
        dist = grid_task.transition_distribution(s, joint)
        assert list(dist) == [s]
        assert dist[s][0] == 1.0
    s = grid_task.encode((3, 3), (7, 7))
    s2s, _, _ = kernel_samples(grid_task, s, joint, 200, seed=1)
    assert set(s2s.tolist()) == {s}


def test_layout_file_tokens_and_pits(grid_task, grid_layout):
    assert (grid_layout["rows"], grid_layout["cols"]) == (10, 10)
    assert grid_task.tokens == tuple(tuple(c) for c in grid_layout["tokens"])
    assert grid_task.pits == tuple(tuple(c) for c in grid_layout["pits"])
    assert grid_task.start == tuple(tuple(c) for c in grid_layout["start"])
    assert not set(grid_task.tokens) & set(grid_task.pits)
    table = grid_task.cell_table()
    assert sorted(np.flatnonzero(table == 1).tolist()) == sorted(r * 10 + c for r, c in TOKENS)
    assert sorted(np.flatnonzero(table == 2).tolist()) == sorted(r * 10 + c for r, c in PITS)
    _p, cells = grid_task.kernel_params()
    np.testing.assert_array_equal(cells[:100], table)
    index = cells[100:]
    assert sorted(index[index >= 0].tolist()) == list(range(len(TOKENS)))


def test_custom_tokens_and_pits_including_none():
    task = GridTask((9, 9), tokens=[], pits=[])
    assert task.tokens == ()
    assert task.pits == ()
    assert not task.cell_table().any()
    # Without tokens, stepping onto the layout's token cell (1, 3) earns nothing.
    s, s2 = task.encode((1, 2), (7, 7)), task.encode((1, 3), (7, 7))
    assert task.reward(s, s2) == -1.0
    task = GridTask((9, 9), tokens=[(0, 1)], pits=[(0, 2)])
    assert task.reward(task.encode((0, 0), (7, 7)), task.encode((0, 1), (0, 2))) == -1 + 1 - 5


def test_rewards_per_rule(grid_task):
    t = grid_task

    def r(before, after):
        return t.reward(t.encode(*before), t.encode(*after))

    assert r(((3, 3), (7, 7)), ((3, 4), (7, 7))) == -1  # plain step
    assert r(((1, 2), (7, 7)), ((1, 3), (7, 7))) == -1 + 1  # token alone
    assert r(((1, 2), (0, 3)), ((1, 3), (1, 3))) == -1 + 5  # token together (once)
    assert r(((1, 2), (3, 6)), ((1, 3), (3, 7))) == -1 + 1 + 1  # two tokens alone
    assert r(((1, 3), (7, 7)), ((1, 3), (7, 7))) == -1  # standing on a token earns nothing
    assert r(((1, 3), (0, 3)), ((1, 3), (1, 3))) == -1 + 1  # one enters where one stands
    assert r(((2, 4), (7, 7)), ((2, 5), (7, 7))) == -1 - 5  # one pit
    assert r(((2, 4), (4, 2)), ((2, 5), (4, 3))) == -1 - 10  # each agent on a pit
    assert r(((2, 5), (7, 7)), ((2, 5), (7, 7))) == -1 - 5  # still on a pit
    assert r(((9, 8), (8, 9)), ((9, 9), (9, 9))) == -1 + 20  # both on the goal
    assert r(((9, 8), (8, 9)), ((9, 9), (8, 9))) == -1  # only one on the goal
    on_token = GridTask((1, 3))
    s, s2 = on_token.encode((1, 2), (0, 3)), on_token.encode((1, 3), (1, 3))
    assert on_token.reward(s, s2) == -1 + 5 + 20


def test_sampler_pays_the_together_bonus_once():
    t = GridTask((9, 9), p_intended=1.0)  # deterministic moves
    s = t.encode((1, 2), (0, 3))
    s2s, rs, dones = kernel_samples(t, s, t.joint_action(RIGHT, DOWN), 50, seed=0)
    assert set(s2s.tolist()) == {t.encode((1, 3), (1, 3))}
    assert set(rs.tolist()) == {-1 + 5}
    assert not dones.any()
    s = t.encode((9, 8), (8, 9))
    s2s, rs, dones = kernel_samples(t, s, t.joint_action(RIGHT, DOWN), 50, seed=0)
    assert set(rs.tolist()) == {-1 + 20}
    assert dones.all()


def test_goal_on_a_pit_is_rejected():
    for pit in PITS:
        with pytest.raises(InvalidParameterError, match=re.escape(str(pit))):
            GridTask(pit)


def test_single_agent_chain():
    task = GridTask((0, 4), rows=1, cols=5, n_agents=1, start=[(0, 0)], tokens=[], pits=[])
    assert task.n_states == 5
    assert task.n_joint == 5
    assert task.agent_names == ("agent0",)
    assert_cells(task, task.transition_distribution(0, RIGHT), {((0, 1),): 0.8, ((0, 0),): 0.2})
    assert_cells(task, task.transition_distribution(0, LEFT), {((0, 0),): 1.0})
    assert_cells(
        task,
        task.transition_distribution(2, UP),
        {((0, 2),): 0.8, ((0, 1),): 0.1, ((0, 3),): 0.1},
    )
    dist = task.transition_distribution(3, RIGHT)
    assert dist[4] == (pytest.approx(0.8), -1 + 20)
    assert task.is_goal(4) and not task.is_goal(3)
    assert task.start_states("random").tolist() == [0, 1, 2, 3]


def test_three_agents():
    task = _three()
    assert task.n_states == 100**3
    assert task.n_joint == 125
    assert task.agent_names == ("agent0", "agent1", "agent2")
    s = task.encode((1, 2), (0, 3), (1, 4))
    s2 = task.encode((1, 3), (1, 3), (1, 3))
    assert task.reward(s, s2) == -1 + 5  # three together still earn +5 once
    s3 = task.encode((1, 3), (1, 3), (3, 7))
    assert task.reward(task.encode((1, 2), (0, 3), (3, 6)), s3) == -1 + 5 + 1
    assert task.is_goal(task.encode((9, 9), (9, 9), (9, 9)))
    assert not task.is_goal(task.encode((9, 9), (9, 9), (9, 8)))


def test_labels_and_description():
    task = GridTask((4, 6))
    assert task.task_label() == "(4,6)"
    desc = task.describe()
    assert desc["domain"] == "grid"
    assert desc["goal"] == [4, 6]
    assert desc["tokens"] == LAYOUT["tokens"]


# -- 5. bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("goal", [(10, 0), (0, 10), (-1, 3), (3, -1)])
def test_goal_off_the_grid(goal):
    with pytest.raises(
        InvalidParameterError, match=re.escape(f"goal cell {goal!r} is off the grid")
    ):
        GridTask(goal)


def test_other_bad_parameters():
    with pytest.raises(InvalidParameterError, match="token cell"):
        GridTask((9, 9), tokens=[(12, 0)])
    with pytest.raises(InvalidParameterError, match=r"p_intended=1\.5"):
        GridTask((9, 9), p_intended=1.5)
    with pytest.raises(InvalidParameterError, match="n_agents=0"):
        GridTask((9, 9), n_agents=0)
    with pytest.raises(InvalidParameterError, match="3 agents"):
        GridTask((9, 9), n_agents=3)  # the layout has two start cells
    with pytest.raises(InvalidParameterError, match="starts on the goal"):
        GridTask((4, 4), start=[(4, 4), (4, 4)])
    with pytest.raises(InvalidParameterError, match="0x5"):
        GridTask((0, 0), rows=0, cols=5)


def test_bad_state_joint_and_action(grid_task):
    with pytest.raises(InvalidStateError, match="10000"):
        grid_task.transition_distribution(10_000, 0)
    with pytest.raises(InvalidStateError, match="25"):
        grid_task.transition_distribution(0, 25)
    with pytest.raises(InvalidStateError, match="'JUMP'"):
        grid_task.joint_action("UP", "JUMP")
    with pytest.raises(InvalidStateError, match="expected 2 cells"):
        grid_task.encode((1, 1))
    with pytest.raises(InvalidParameterError, match="off the grid"):
        grid_task.encode((1, 1), (10, 1))


def test_token_on_a_pit_is_rejected_or_rewarded_consistently():
    try:
        task = GridTask((9, 9), tokens=[(0, 1)], pits=[(0, 1)], p_intended=1.0)
    except InvalidParameterError:
        return  # rejecting the overlap is a fine fix too
    s, joint = task.encode((0, 0), (7, 7)), task.joint_action(RIGHT, WAIT)
    dist = task.transition_distribution(s, joint)
    s2s, rs, _ = kernel_samples(task, s, joint, 5, seed=0)
    assert [dist[int(x)][1] for x in s2s] == rs.tolist()


# -- token modes --------------------------------------------------------------------------------
def _token_walk(task):
    """Human steps onto token (1,3), off, and back on; the robot waits far away."""
    return [task.encode((1, 2), (7, 7)), task.encode((1, 3), (7, 7)),
            task.encode((1, 2), (7, 7)), task.encode((1, 3), (7, 7))]  # fmt: skip


def _kernel_rewards(task, states, joint):
    """Replay a fixed path through the compiled step by choosing p_intended = 1 moves."""
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(64, np.int64)
    env_reset(kind, work)
    out = []
    for s, a in zip(states[:-1], joint, strict=True):
        s2, r, _ = env_step(kind, p, cells, work, s, a)
        out.append((int(s2), float(r)))
    return out


@pytest.mark.parametrize("mode, second", [("once", -1.0), ("every_entry", 0.0)])
def test_a_token_pays_once_per_episode_or_every_entry(mode, second):
    task = GridTask((9, 9), p_intended=1.0, token_mode=mode)
    path = _token_walk(task)
    right, left = task.joint_action(3, 4), task.joint_action(2, 4)  # human RIGHT/LEFT, robot WAIT
    got = _kernel_rewards(task, path, [right, left, right])
    assert [s2 for s2, _ in got] == path[1:]
    assert [r for _, r in got] == [0.0, -1.0, second]
    # The exact model agrees given the episode's collected tokens.
    collected = task.collected_after(path[0], path[1])
    assert collected == (frozenset({(1, 3)}) if mode == "once" else frozenset())
    assert task.reward(path[2], path[3], collected) == second


def test_reset_clears_the_collected_tokens():
    task = GridTask((9, 9), p_intended=1.0)
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(64, np.int64)
    s, right = task.encode((1, 2), (7, 7)), task.joint_action(3, 4)
    env_reset(kind, work)
    assert env_step(kind, p, cells, work, s, right)[1] == 0.0
    assert env_step(kind, p, cells, work, s, right)[1] == -1.0
    env_reset(kind, work)
    assert env_step(kind, p, cells, work, s, right)[1] == 0.0


def test_entering_together_collects_the_token_for_both():
    task = GridTask((9, 9), p_intended=1.0)
    s = task.encode((1, 2), (1, 4))
    s2 = task.encode((1, 3), (1, 3))
    assert task.reward(s, s2) == -1.0 + 5.0
    assert task.collected_after(s, s2) == frozenset({(1, 3)})
    assert task.reward(s, s2, {(1, 3)}) == -1.0


def test_unknown_token_mode_is_refused():
    with pytest.raises(InvalidParameterError, match="token_mode='sometimes'"):
        GridTask((9, 9), token_mode="sometimes")
