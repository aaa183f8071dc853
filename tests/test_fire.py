"""The fire-extinguishing task of §5.1: the compiled sampler, the exact distribution and the
paper's rules, checked against each other and against rules written out here independently."""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binom, chisquare

from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import (
    DEFAULT_INITIAL,
    TEST_TASKS,
    TRAINING_TASKS,
    burnout_probability,
    decode_fire,
    draw_initial,
    encode_fire,
    fire_step,
    shipped_initials,
    spread_probability,
    task_initial,
)
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.learning.kernels import env_step, seed_kernel

A, B, C, D, E, WAIT = range(6)
N_STATES = 5**5


# -- helpers written from the paper's rules, independent of the package -------------------------
def levels(s: int) -> tuple[int, ...]:
    """State index → intensities of A–E (A most significant, base 5)."""
    return tuple((s // 5 ** (4 - i)) % 5 for i in range(5))


def state(*intensities: int) -> int:
    return sum(v * 5 ** (4 - i) for i, v in enumerate(intensities))


def rule_reward(s: int, s2: int, *, intensity_cost=1.0, mode="on_burn") -> float:
    """−10 − intensity_cost·Σ burning(s') − 100 per house burned (when it burns, or at the goal)."""
    before, after = levels(s), levels(s2)
    burning = sum(v for v in after if 1 <= v <= 3)
    r = -10.0 - intensity_cost * burning
    if mode == "on_burn":
        r -= 100.0 * sum(1 for b, a in zip(before, after, strict=True) if a == 4 and b != 4)
    elif burning == 0:
        r -= 100.0 * sum(1 for a in after if a == 4)
    return r


def probs(dist: dict) -> dict[tuple[int, ...], float]:
    """``{s2: (p, r)}`` → ``{intensities: p}``."""
    return {levels(s2): p for s2, (p, _r) in dist.items()}


def assert_dist(dist: dict, expected: dict[tuple[int, ...], float]) -> None:
    got = probs(dist)
    assert set(got) == {k for k, v in expected.items() if v > 0}, got
    for k, v in expected.items():
        if v > 0:
            assert got[k] == pytest.approx(v, abs=1e-12), k


def kernel_samples(task, s: int, joint: int, n: int, seed: int):
    """``n`` steps of the compiled sampler from the same (s, joint)."""
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(64, np.int64)
    seed_kernel(seed)
    out_s2 = np.empty(n, np.int64)
    out_r = np.empty(n)
    out_done = np.empty(n, bool)
    for i in range(n):
        out_s2[i], out_r[i], out_done[i] = env_step(kind, p, cells, work, s, joint)
    return out_s2, out_r, out_done


def chi_square_pvalue(dist: dict, samples: np.ndarray) -> float:
    """Chi-square goodness of fit of ``samples`` to the exact ``dist``, pooling outcomes whose
    expected count is below 5 (a pooled bin still below 5 joins the smallest other bin)."""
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
wind_or_dry = st.one_of(st.integers(0, 9), st.floats(0, 9, allow_nan=False))


@st.composite
def fire_tasks(draw, n_agents=None):
    return FireTask(
        draw(wind_or_dry),
        draw(wind_or_dry),
        n_agents=draw(st.integers(1, 3)) if n_agents is None else n_agents,
        intensity_cost=draw(st.sampled_from([0.0, 1.0, 2.5])),
        burn_penalty_mode=draw(st.sampled_from(["on_burn", "at_goal"])),
        max_spread=draw(st.integers(0, 8)),
        spread_ignites=draw(st.booleans()),
        spread_burns_out=draw(st.booleans()),
    )


@st.composite
def task_state_joint(draw):
    task = draw(fire_tasks())
    return task, draw(st.integers(0, N_STATES - 1)), draw(st.integers(0, task.n_joint - 1))


# -- 1. properties ------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(case=task_state_joint(), seed=st.integers(0, 2**31 - 1))
def test_sampled_next_states_are_valid_and_in_the_exact_support(case, seed):
    task, s, joint = case
    dist = task.transition_distribution(s, joint)
    s2s, rs, dones = kernel_samples(task, s, joint, 30, seed)
    for s2, r, done in zip(s2s, rs, dones, strict=True):
        assert 0 <= s2 < N_STATES
        assert all(0 <= v <= 4 for v in levels(int(s2)))
        assert int(s2) in dist, (levels(s), task.split_joint(joint), levels(int(s2)))
        assert r == pytest.approx(dist[int(s2)][1], abs=1e-9)
        assert bool(done) == task.is_goal(int(s2))


@settings(max_examples=60, deadline=None)
@given(case=task_state_joint())
def test_exact_distribution_sums_to_one_and_rewards_follow_the_rule(case):
    task, s, joint = case
    dist = task.transition_distribution(s, joint)
    assert math.fsum(p for p, _ in dist.values()) == pytest.approx(1.0, abs=1e-9)
    for s2, (p, r) in dist.items():
        assert 0 < p <= 1 + 1e-12
        assert 0 <= s2 < N_STATES
        assert r == task.reward(s, s2)
        assert r == pytest.approx(
            rule_reward(s, s2, intensity_cost=task.intensity_cost, mode=task.burn_penalty_mode),
            abs=1e-9,
        )


@settings(max_examples=200, deadline=None)
@given(s=st.integers(0, N_STATES - 1))
def test_is_goal_iff_no_fire_burns(fire_base, s):
    assert fire_base.is_goal(s) == (not any(1 <= v <= 3 for v in levels(s)))


def test_goal_mask_matches_is_goal_everywhere(fire_base):
    mask = fire_base.goal_mask()
    assert mask.shape == (N_STATES,)
    assert mask.sum() == 2**5  # every house at 0 or 4
    expected = [not any(1 <= v <= 3 for v in levels(s)) for s in range(N_STATES)]
    assert mask.tolist() == expected


@settings(max_examples=200, deadline=None)
@given(
    s=st.integers(0, N_STATES - 1),
    s2=st.integers(0, N_STATES - 1),
    mode=st.sampled_from(["on_burn", "at_goal"]),
    cost=st.sampled_from([0.0, 1.0, 3.0]),
)
def test_reward_rule_both_burn_penalty_modes(s, s2, mode, cost):
    task = FireTask(3, 3, intensity_cost=cost, burn_penalty_mode=mode)
    assert task.reward(s, s2) == pytest.approx(
        rule_reward(s, s2, intensity_cost=cost, mode=mode), abs=1e-9
    )


@settings(max_examples=100, deadline=None)
@given(s=st.integers(0, N_STATES - 1))
def test_encode_decode_roundtrip(s):
    assert decode_fire(s) == levels(s)
    assert encode_fire(levels(s)) == s


def test_burn_penalty_modes_on_a_concrete_episode():
    on_burn = FireTask(0, 9)
    at_goal = FireTask(0, 9, burn_penalty_mode="at_goal")
    # C at 3 burns out for sure (d = 9); A still burns, so this is not the goal.
    s, s2 = state(1, 0, 3, 0, 0), state(1, 0, 4, 0, 0)
    for task, r in ((on_burn, -10 - 1 - 100), (at_goal, -10 - 1)):
        assert_dist(task.transition_distribution(s, task.joint_action(WAIT, WAIT)), {levels(s2): 1})
        assert task.transition_distribution(s, task.joint_action(WAIT, WAIT))[s2][1] == r
    # Both put A out: the goal is reached with one house burned.
    s3 = state(0, 0, 4, 0, 0)
    for task, r in ((on_burn, -10), (at_goal, -10 - 100)):
        dist = task.transition_distribution(s2, task.joint_action(A, A))
        assert_dist(dist, {levels(s3): 1})
        assert dist[s3][1] == r
        assert task.is_goal(s3)


# -- 2. exact distribution vs compiled sampling (chi-square) ------------------------------------
CHI_CASES = [
    (FireTask(9, 9), (2, 3, 1, 0, 3), (B, E)),
    (FireTask(9, 9), (1, 2, 1, 2, 1), (WAIT, WAIT)),
    (FireTask(5, 0), (1, 3, 0, 2, 3), (B, B)),
    (FireTask(5, 0), (2, 2, 2, 2, 2), (A, E)),
    (FireTask(0, 5), (3, 3, 2, 3, 0), (A, D)),
    (FireTask(5, 5), (3, 3, 3, 3, 3), (WAIT, WAIT)),
    (FireTask(7, 3, burn_penalty_mode="at_goal"), (0, 2, 0, 2, 0), (B, D)),
    (FireTask(9, 2, max_spread=8), (2, 2, 2, 2, 2), (WAIT, WAIT)),
    (FireTask(4, 4, spread_ignites=False, spread_burns_out=False), (3, 1, 0, 3, 2), (A, WAIT)),
    (FireTask(3, 7, n_agents=3), (3, 2, 3, 1, 2), (A, A, C)),
    (FireTask(2.5, 6.5, intensity_cost=2.0), (3, 0, 2, 3, 1), (D, WAIT)),
]


@pytest.mark.parametrize(("task", "start", "actions"), CHI_CASES, ids=lambda x: repr(x))
def test_sampler_matches_exact_distribution(task, start, actions):
    s, joint = state(*start), task.joint_action(*actions)
    dist = task.transition_distribution(s, joint)
    s2s, rs, dones = kernel_samples(task, s, joint, 20_000, seed=12345)
    assert chi_square_pvalue(dist, s2s) > 1e-3
    exact_r = np.array([dist[int(x)][1] for x in s2s])
    np.testing.assert_allclose(rs, exact_r, rtol=0, atol=1e-9)
    assert dones.tolist() == [task.is_goal(int(x)) for x in s2s]


def test_chi_square_helper_detects_a_wrong_distribution():
    """The test's own helper must be able to fail: 20 000 fair coin flips vs a 0.45/0.55 coin."""
    rng = np.random.default_rng(0)
    flips = rng.integers(0, 2, 20_000)
    assert chi_square_pvalue({0: (0.5, 0), 1: (0.5, 0)}, flips) > 1e-3
    assert chi_square_pvalue({0: (0.45, 0), 1: (0.55, 0)}, flips) < 1e-6


# -- 3. compiled sampler == the same function run as plain Python -------------------------------
@settings(max_examples=150, deadline=None)
@given(case=task_state_joint(), seed=st.integers(0, 2**32 - 1))
def test_compiled_step_equals_plain_python_step(case, seed):
    task, s, joint = case
    p, _cells = task.kernel_params()
    np.random.seed(seed)
    expected = fire_step.py_func(p, np.zeros(64, np.int64), s, joint)
    seed_kernel(seed)
    got = fire_step(p, np.zeros(64, np.int64), s, joint)
    assert (int(got[0]), float(got[1]), bool(got[2])) == (
        int(expected[0]),
        float(expected[1]),
        bool(expected[2]),
    )


def test_compiled_and_plain_python_streams_agree_over_an_episode(fire_windy_dry):
    """Same seed, 200 chained steps: the two generators stay in lock-step."""
    task = fire_windy_dry
    p, _ = task.kernel_params()
    rng = np.random.default_rng(7)
    joints = rng.integers(0, task.n_joint, 200)

    def run(step):
        s, out = task.initial_states()[0], []
        for j in joints:
            s2, r, done = step(p, np.zeros(64, np.int64), s, int(j))
            out.append((int(s2), float(r), bool(done)))
            s = task.initial_states()[0] if done else int(s2)
        return out

    np.random.seed(99)
    expected = run(fire_step.py_func)
    seed_kernel(99)
    assert run(fire_step) == expected


# -- 4. the paper's rules -----------------------------------------------------------------------
def test_sizes(fire_base):
    assert fire_base.n_states == 3125
    assert fire_base.action_names == ("A", "B", "C", "D", "E", "WAIT")
    assert fire_base.n_actions == 6
    assert fire_base.n_joint == 36


def test_both_agents_on_one_fire_at_3():
    task = FireTask(0, 0)
    dist = task.transition_distribution(state(3, 0, 0, 0, 0), task.joint_action(A, A))
    assert_dist(dist, {(0, 0, 0, 0, 0): 0.9, (1, 0, 0, 0, 0): 0.1})


def test_separate_fires_drop_by_one_or_two():
    task = FireTask(0, 0)
    dist = task.transition_distribution(state(3, 2, 0, 0, 0), task.joint_action(A, B))
    assert_dist(
        dist,
        {
            (2, 1, 0, 0, 0): 0.9 * 0.9,
            (2, 0, 0, 0, 0): 0.9 * 0.1,
            (1, 1, 0, 0, 0): 0.1 * 0.9,
            (1, 0, 0, 0, 0): 0.1 * 0.1,
        },
    )


def test_extinguishing_never_goes_below_zero():
    task = FireTask(0, 0)
    assert_dist(
        task.transition_distribution(state(1, 0, 0, 0, 2), task.joint_action(A, WAIT)),
        {(0, 0, 0, 0, 2): 1.0},
    )
    assert_dist(
        task.transition_distribution(state(2, 0, 0, 0, 1), task.joint_action(A, A)),
        {(0, 0, 0, 0, 1): 1.0},
    )


def test_working_on_a_house_that_does_not_burn_changes_nothing():
    task = FireTask(0, 0)
    s = state(0, 4, 1, 0, 0)
    assert_dist(task.transition_distribution(s, task.joint_action(A, B)), {levels(s): 1.0})


def test_wait_wait_without_wind_or_dryness_leaves_every_state_unchanged(fire_base):
    joint = fire_base.joint_action(WAIT, WAIT)
    for s in range(N_STATES):
        dist = fire_base.transition_distribution(s, joint)
        assert list(dist) == [s]
        assert dist[s][0] == 1.0


@settings(max_examples=80, deadline=None)
@given(
    s=st.integers(0, N_STATES - 1),
    joint=st.integers(0, 35),
    dryness=st.integers(0, 9),
)
def test_wind_zero_means_no_spread(s, joint, dryness):
    task = FireTask(0, dryness)
    before = levels(s)
    for s2 in task.transition_distribution(s, joint):
        for b, a in zip(before, levels(s2), strict=True):
            # Nothing ever rises, except a fire at 3 that burns down (dryness).
            assert a <= b or (b == 3 and a == 4 and dryness > 0)


@pytest.mark.parametrize("w", range(10))
def test_spread_probability_by_intensity(w):
    assert spread_probability(w, 0) == 0.0
    assert spread_probability(w, 4) == 0.0
    if w == 0:
        assert [spread_probability(0, i) for i in (1, 2, 3)] == [0.0, 0.0, 0.0]
        return
    assert spread_probability(w, 3) == pytest.approx((10 * w + 10) / 100)
    assert spread_probability(w, 2) == pytest.approx((10 * w) / 100)
    assert spread_probability(w, 1) == pytest.approx(max(0, 10 * w - 10) / 100)


@pytest.mark.parametrize("w", [1, 4, 9])
@pytest.mark.parametrize("intensity", [1, 2, 3])
def test_a_fire_spreads_to_each_neighbour_independently(w, intensity):
    task = FireTask(w, 0)
    q = (10 * w + 10 - 10 * (3 - intensity)) / 100
    dist = task.transition_distribution(state(0, 0, intensity, 0, 0), task.joint_action(WAIT, WAIT))
    i = intensity
    assert_dist(
        dist,
        {
            (0, 0, i, 0, 0): (1 - q) ** 2,
            (0, 1, i, 0, 0): q * (1 - q),
            (0, 0, i, 1, 0): q * (1 - q),
            (0, 1, i, 1, 0): q * q,
        },
    )


def test_a_spread_raises_a_neighbour_by_one_level_and_can_burn_it_out():
    task = FireTask(9, 0)  # a fire at 3 spreads with probability 1
    dist = task.transition_distribution(state(0, 3, 2, 0, 0), task.joint_action(WAIT, WAIT))
    # B(3) → A and C for sure; C(2) → B and D with 0.9 each. B at 3 + 1 burns out.
    assert_dist(
        dist,
        {
            (1, 4, 3, 1, 0): 0.9 * 0.9,
            (1, 4, 3, 0, 0): 0.9 * 0.1,
            (1, 3, 3, 1, 0): 0.1 * 0.9,
            (1, 3, 3, 0, 0): 0.1 * 0.1,
        },
    )
    assert dist[state(1, 4, 3, 1, 0)][1] == -10 - 5 - 100


@pytest.mark.parametrize("d", range(10))
def test_dryness_burns_out_fires_at_level_3_only(d):
    task = FireTask(0, d)
    assert burnout_probability(d) == pytest.approx(0.0 if d == 0 else (10 * d + 10) / 100)
    dist = task.transition_distribution(state(1, 2, 3, 0, 4), task.joint_action(WAIT, WAIT))
    pb = 0.0 if d == 0 else (10 * d + 10) / 100
    assert_dist(dist, {(1, 2, 4, 0, 4): pb, (1, 2, 3, 0, 4): 1 - pb})
    if d:
        assert dist[state(1, 2, 4, 0, 4)][1] == -10 - 3 - 100


def test_dryness_acts_on_the_intensity_left_after_extinguishing():
    task = FireTask(0, 9)  # a fire still at 3 burns out for sure
    dist = task.transition_distribution(state(3, 0, 0, 0, 3), task.joint_action(A, WAIT))
    assert_dist(dist, {(2, 0, 0, 0, 4): 0.9, (1, 0, 0, 0, 4): 0.1})


def total_increase(before: tuple[int, ...], after: tuple[int, ...]) -> int:
    return sum(max(0, a - b) for b, a in zip(before, after, strict=True))


@pytest.mark.parametrize("cap", [0, 3, 5, 8])
def test_at_most_max_spread_increases_per_step(cap):
    """All fires at 2 with wind 9: 8 possible spreads, each with probability 0.9; a fire at 2
    takes at most two increases (2 → 4), so the total increase is min(cap, Binomial(8, 0.9))."""
    task = FireTask(9, 0, max_spread=cap)
    s = state(2, 2, 2, 2, 2)
    dist = task.transition_distribution(s, task.joint_action(WAIT, WAIT))
    by_total: dict[int, float] = {}
    for s2, (p, _) in dist.items():
        k = total_increase(levels(s), levels(s2))
        by_total[k] = by_total.get(k, 0.0) + p
    assert max(by_total) == min(cap, 8)
    for k in range(9):
        want = binom.pmf(k, 8, 0.9) if k < cap else (binom.sf(cap - 1, 8, 0.9) if k == cap else 0)
        assert by_total.get(k, 0.0) == pytest.approx(want, abs=1e-12), k


def test_default_cap_is_five_and_binds():
    assert FireTask().max_spread == 5
    task = FireTask(9, 0)
    s = state(1, 2, 1, 2, 1)
    dist = task.transition_distribution(s, task.joint_action(WAIT, WAIT))
    assert max(total_increase(levels(s), levels(x)) for x in dist) == 5
    more = FireTask(9, 0, max_spread=8).transition_distribution(s, task.joint_action(WAIT, WAIT))
    assert max(total_increase(levels(s), levels(x)) for x in more) == 8
    # The sampler honours the cap too.
    s2s, _, _ = kernel_samples(task, s, task.joint_action(WAIT, WAIT), 2000, seed=3)
    assert max(total_increase(levels(s), levels(int(x))) for x in s2s) == 5


def test_spread_to_an_extinguished_house_ignites_it_unless_disabled():
    s = state(0, 3, 0, 0, 0)
    joint = FireTask().joint_action(WAIT, WAIT)
    assert_dist(FireTask(9, 0).transition_distribution(s, joint), {(1, 3, 1, 0, 0): 1.0})
    off = FireTask(9, 0, spread_ignites=False)
    assert_dist(off.transition_distribution(s, joint), {(0, 3, 0, 0, 0): 1.0})


def test_spread_to_a_fire_at_3_burns_it_out_unless_disabled():
    s = state(3, 3, 0, 0, 0)
    joint = FireTask().joint_action(WAIT, WAIT)
    on = FireTask(9, 0).transition_distribution(s, joint)
    assert_dist(on, {(4, 4, 1, 0, 0): 1.0})
    assert on[state(4, 4, 1, 0, 0)][1] == -10 - 1 - 200
    off = FireTask(9, 0, spread_burns_out=False).transition_distribution(s, joint)
    assert_dist(off, {(3, 3, 1, 0, 0): 1.0})
    assert off[state(3, 3, 1, 0, 0)][1] == -10 - 7


def test_burned_houses_stay_burned():
    task = FireTask(9, 9)
    s = state(4, 3, 4, 0, 4)
    for joint in range(task.n_joint):
        for s2 in task.transition_distribution(s, joint):
            after = levels(s2)
            assert after[0] == after[2] == after[4] == 4


def test_three_agents():
    task = FireTask(0, 0, n_agents=3)
    assert task.n_joint == 216
    assert task.agent_names == ("agent0", "agent1", "agent2")
    s = state(3, 0, 0, 0, 3)
    # Two of three on A count as "together"; the third works E alone.
    dist = task.transition_distribution(s, task.joint_action(A, E, A))
    assert_dist(
        dist,
        {
            (0, 0, 0, 0, 2): 0.9 * 0.9,
            (0, 0, 0, 0, 1): 0.9 * 0.1,
            (1, 0, 0, 0, 2): 0.1 * 0.9,
            (1, 0, 0, 0, 1): 0.1 * 0.1,
        },
    )
    # All three on one fire are together as well.
    assert_dist(
        task.transition_distribution(s, task.joint_action(A, A, A)),
        {(0, 0, 0, 0, 3): 0.9, (1, 0, 0, 0, 3): 0.1},
    )
    # Each on its own fire: every one is alone.
    dist = task.transition_distribution(state(3, 3, 3, 0, 0), task.joint_action(A, B, C))
    expected = {}
    for drops in itertools.product([(1, 0.9), (2, 0.1)], repeat=3):
        key = (*(3 - d for d, _ in drops), 0, 0)
        expected[key] = math.prod(p for _, p in drops)
    assert_dist(dist, expected)


def test_three_agents_sampler_counts_together():
    task = FireTask(0, 0, n_agents=3)
    s, joint = state(3, 0, 0, 0, 0), task.joint_action(WAIT, A, A)
    s2s, _, _ = kernel_samples(task, s, joint, 5000, seed=11)
    assert set(s2s.tolist()) == {state(0, 0, 0, 0, 0), state(1, 0, 0, 0, 0)}
    assert np.mean(s2s == state(0, 0, 0, 0, 0)) == pytest.approx(0.9, abs=0.02)


def test_initial_and_start_states():
    task = FireTask(7, 3)
    assert task.initial_states() == [state(1, 3, 0, 2, 3)]
    assert task.start_states("task").tolist() == [state(1, 3, 0, 2, 3)]
    many = FireTask(0, 0, initial=[(1, 0, 0, 0, 0), (0, 0, 0, 0, 2)])
    assert many.initial_states() == [state(1, 0, 0, 0, 0), state(0, 0, 0, 0, 2)]
    rnd = task.start_states("random")
    assert len(rnd) == 4**5 - 1  # each fire 0–3, at least one burning
    assert all(max(levels(int(s))) <= 3 and not task.is_goal(int(s)) for s in rnd)


def test_shipped_per_task_states_are_the_seeded_draws():
    shipped = shipped_initials()
    assert set(shipped) == {(float(w), float(d)) for w, d in (*TRAINING_TASKS, *TEST_TASKS)}
    for (w, d), start in shipped.items():
        assert start == draw_initial(w, d)  # the data is the draw, not typed by hand
        assert FireTask(w, d, initial="per_task").initial == (start,)
    assert len(set(shipped.values())) == len(shipped)  # every task its own state


def test_per_task_state_of_an_unlisted_task_is_drawn_the_same_way():
    start = task_initial(2.5, 1)
    assert start == draw_initial(2.5, 1) == FireTask(2.5, 1, initial="per_task").initial[0]
    assert 1 <= max(start) <= 3
    assert draw_initial(2.5, 1, seed=1) != start or draw_initial(2.5, 1, seed=2) != start


def test_draws_are_uniform_over_the_random_start_states():
    task = FireTask(0, 0)
    allowed = {int(x) for x in task.random_start_states()}
    draws = [encode_fire(draw_initial(0, 0, seed=k)) for k in range(8000)]
    assert set(draws) <= allowed
    counts = np.bincount([sorted(allowed).index(x) for x in draws], minlength=len(allowed))
    assert chisquare(counts).pvalue > 1e-4


def test_single_start_stays_the_default_and_is_named():
    assert FireTask(7, 3).initial == FireTask(7, 3, initial="single").initial == (DEFAULT_INITIAL,)
    with pytest.raises(InvalidParameterError, match=r"initial='first'.*single, per_task"):
        FireTask(7, 3, initial="first")
    with pytest.raises(InvalidStateError, match="initial=5"):
        FireTask(7, 3, initial=5)


def test_labels_and_description():
    task = FireTask(7, 3)
    assert task.task_label() == "[7,3]"
    assert FireTask(2.5, 0).task_label() == "[2.5,0]"
    desc = task.describe()
    assert desc["domain"] == "fire"
    assert (desc["wind"], desc["dryness"]) == (7.0, 3.0)
    assert desc["initial"] == [[1, 3, 0, 2, 3]]


# -- 5. bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"wind": 10}, "10"),
        ({"wind": -1}, "-1"),
        ({"dryness": -1}, "-1"),
        ({"dryness": 9.5}, "9.5"),
    ],
)
def test_wind_and_dryness_out_of_range(kwargs, bad):
    with pytest.raises(InvalidParameterError) as info:
        FireTask(**kwargs)
    msg = str(info.value)
    assert bad in msg
    assert "0..9" in msg
    assert next(iter(kwargs)) in msg


@pytest.mark.parametrize("value", ["5", None, True])
def test_wind_must_be_a_number(value):
    with pytest.raises(InvalidParameterError, match=r"wind=.*0\.\.9"):
        FireTask(wind=value)


@pytest.mark.parametrize(
    "initial",
    [(1, 2, 4, 0, 0), (1, 2, 3), (1, 2, 3, 0, 0, 1), (0, -1, 0, 0, 1), [(1, 0, 0, 0, 0), (5,) * 5]],
)
def test_invalid_initial_state(initial):
    with pytest.raises(InvalidStateError, match=r"0\.\.3"):
        FireTask(0, 0, initial=initial)


def test_invalid_initial_state_names_the_state():
    with pytest.raises(InvalidStateError, match=re.escape("(1, 2, 4, 0, 0)")):
        FireTask(0, 0, initial=(1, 2, 4, 0, 0))
    with pytest.raises(InvalidStateError, match="no fire"):
        FireTask(0, 0, initial=(0, 0, 0, 0, 0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"burn_penalty_mode": "never"}, "never"),
        ({"max_spread": -1}, "max_spread=-1"),
        ({"max_spread": 2.5}, "max_spread=2.5"),
        ({"n_agents": 0}, "n_agents=0"),
        ({"p_together": 1.5}, "p_together=1.5"),
    ],
)
def test_other_bad_parameters(kwargs, match):
    with pytest.raises(InvalidParameterError, match=re.escape(match)):
        FireTask(0, 0, **kwargs)


def test_bad_state_joint_and_action(fire_base):
    with pytest.raises(InvalidStateError, match="3125"):
        fire_base.transition_distribution(3125, 0)
    with pytest.raises(InvalidStateError, match="36"):
        fire_base.transition_distribution(0, 36)
    with pytest.raises(InvalidStateError, match="'F'"):
        fire_base.joint_action("A", "F")


@pytest.mark.parametrize("initial", [(1, 2.5, 0, 2, 3), (1.5, 3, 0, 2, 3)])
def test_non_integer_initial_intensity_is_rejected(initial):
    with pytest.raises(InvalidStateError, match=r"0\.\.3"):
        FireTask(0, 0, initial=initial)
