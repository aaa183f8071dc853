"""Co-learning (§7.2, Fig. 11): the schedules of the three conditions, the deterministic base task
and the approximate model, the robot's knowledge (simulate / decide / learn_step), and one round
of teamwork (play_round)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from perturb_robot.domains.fire import DEFAULT_INITIAL, FireTask, encode_fire
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning.adapt import adapt, max_weight_index
from perturb_robot.learning.params import QParams
from perturb_robot.learning.q_learning import q_learning
from perturb_robot.team.colearning import (
    CONDITIONS,
    STUDY_TEST_TASKS,
    TEST_BASE_INITIAL,
    CoLearningConfig,
    Robot,
    Round,
    approximate_model,
    check_condition,
    deterministic_base_task,
    offline_base,
    play_round,
    round_seed,
    training_schedule,
)
from perturb_robot.team.colearning import test_schedule as make_test_schedule
from perturb_robot.team.compiled import learn_alone
from perturb_robot.team.partners import RandomPartner, make_partner
from perturb_robot.team.protocol import LOCAL_VALUES, ProtocolOptions, max_local

SMALL = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}
N_ACTIONS = 6  # A-E and WAIT


@pytest.fixture(scope="module")
def base():
    return offline_base(3000, seed=0)


def small_cfg(condition: str = "perturbation-adapt", **kw) -> CoLearningConfig:
    return CoLearningConfig(condition=condition, **{**SMALL, **kw})


def rows(rounds):
    return [(r.session, r.round, r.task, r.variant) for r in rounds]


# --- schedules (Fig. 11) --------------------------------------------------------------------


def test_perturbation_adapt_trains_base_wind_dryness_twice_each_on_its_own_entry():
    rounds = training_schedule("perturbation-adapt")
    assert rows(rounds) == [
        ("train-1", 1, (0, 0), 0),
        ("train-1", 2, (0, 0), 0),
        ("train-2", 1, (6, 0), 1),
        ("train-2", 2, (6, 0), 1),
        ("train-3", 1, (0, 6), 2),
        ("train-3", 2, (0, 6), 2),
    ]
    assert not any(r.test for r in rounds)
    assert all(r.initial == DEFAULT_INITIAL for r in rounds)


def test_perturbation_q_trains_the_same_tasks_on_one_q():
    rounds = training_schedule("perturbation-q")
    assert [r.task for r in rounds] == [(0, 0), (0, 0), (6, 0), (6, 0), (0, 6), (0, 6)]
    assert [r.variant for r in rounds] == [0] * 6
    assert [(r.session, r.round) for r in rounds] == [
        (f"train-{i}", k) for i in (1, 2, 3) for k in (1, 2)
    ]


def test_procedural_q_trains_the_base_task_six_times():
    rounds = training_schedule("procedural-q")
    assert rows(rounds) == [(f"train-{i}", k, (0, 0), 0) for i in (1, 2, 3) for k in (1, 2)]


def test_test_schedule_is_the_three_study_tasks_with_a_new_base_initial_state():
    rounds = make_test_schedule()
    assert STUDY_TEST_TASKS == ((0, 0), (2, 9), (9, 2))
    assert [(r.session, r.round, r.task) for r in rounds] == [
        ("test-1", 1, (0, 0)),
        ("test-2", 1, (2, 9)),
        ("test-3", 1, (9, 2)),
    ]
    assert all(r.test for r in rounds)
    assert TEST_BASE_INITIAL != DEFAULT_INITIAL
    assert [r.initial for r in rounds] == [TEST_BASE_INITIAL, DEFAULT_INITIAL, DEFAULT_INITIAL]
    for r in rounds:  # every round is a valid task
        FireTask(*r.task, initial=r.initial)


def test_test_schedule_with_other_tasks_and_base_initial():
    rounds = make_test_schedule([(4, 4), (0, 0)], base_initial=(1, 1, 1, 1, 1))
    assert [(r.session, r.task, r.initial) for r in rounds] == [
        ("test-1", (4, 4), DEFAULT_INITIAL),
        ("test-2", (0, 0), (1, 1, 1, 1, 1)),
    ]


@pytest.mark.parametrize(
    "call",
    [
        lambda: training_schedule("perturbation"),
        lambda: check_condition("bogus-condition"),
        lambda: CoLearningConfig(condition="bogus-condition"),
        lambda: Robot("bogus-condition", np.zeros((3125, 36)), np.zeros((3125, 6))),
    ],
    ids=["training_schedule", "check_condition", "config", "robot"],
)
def test_unknown_condition_is_refused_naming_it(call):
    with pytest.raises(InvalidParameterError, match=r"unknown condition '(bogus-condition|pert)"):
        call()


def test_unknown_condition_message_lists_the_valid_ones():
    with pytest.raises(InvalidParameterError) as exc:
        training_schedule("perturbation")
    assert "'perturbation'" in str(exc.value)
    for c in CONDITIONS:
        assert c in str(exc.value)


# --- the configuration ----------------------------------------------------------------------


def test_config_defaults_are_the_papers():
    cfg = CoLearningConfig()
    assert cfg.condition == "perturbation-adapt"
    assert cfg.offline_episodes == 500_000
    assert cfg.round_episodes == 200_000
    assert cfg.decision_episodes == 1500
    assert cfg.test_tasks == STUDY_TEST_TASKS
    d = cfg.to_dict()
    assert d["test_tasks"] == [[0, 0], [2, 9], [9, 2]]
    assert d["params"] == QParams().to_dict()


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"offline_episodes": 0}, "offline_episodes"),
        ({"decision_episodes": -5}, "decision_episodes"),
        ({"round_episodes": -1}, "round_episodes"),
        ({"model_noise": -1}, "model_noise"),
        ({"horizon_rounds": 0}, "horizon_rounds"),
        ({"offline_episodes": 2.5}, "offline_episodes"),
        ({"test_tasks": ((10, 0),)}, "wind"),
    ],
)
def test_config_rejects_bad_numbers(kw, match):
    with pytest.raises(InvalidParameterError, match=match):
        CoLearningConfig(**kw)


def test_config_allows_no_simulation_between_rounds_and_no_noise():
    cfg = CoLearningConfig(round_episodes=0, model_noise=0, test_tasks=[[1, 2]])
    assert cfg.round_episodes == 0 and cfg.model_noise == 0
    assert cfg.test_tasks == ((1, 2),)


# --- the deterministic base task and the approximate model ----------------------------------


STATES = [DEFAULT_INITIAL, TEST_BASE_INITIAL, (3, 3, 3, 3, 3), (1, 0, 2, 0, 3), (0, 0, 0, 0, 1)]


def test_deterministic_base_task_has_one_outcome_for_every_joint_action():
    task = deterministic_base_task()
    assert (task.wind, task.dryness) == (0.0, 0.0)
    for st in STATES:
        s = encode_fire(st)
        for joint in range(task.n_joint):
            dist = task.transition_distribution(s, joint)
            assert len(dist) == 1, (st, task.split_joint(joint), dist)
            ((s2, (p, r)),) = dist.items()
            assert p == pytest.approx(1.0)
            assert r == task.reward(s, s2)
            # sampling agrees with the distribution whatever the random stream
            for seed in range(3):
                got, reward, _ = task.step(s, joint, np.random.default_rng(seed))
                assert (got, reward) == (s2, r)


def test_deterministic_base_task_extinguishes_3_together_and_1_alone():
    task = deterministic_base_task()
    s = encode_fire((3, 2, 0, 0, 0))
    a, b = task.action_index("A"), task.action_index("B")
    (together,) = task.transition_distribution(s, task.joint_action(a, a))
    (apart,) = task.transition_distribution(s, task.joint_action(a, b))
    assert together == encode_fire((0, 2, 0, 0, 0))
    assert apart == encode_fire((2, 1, 0, 0, 0))


def test_the_ordinary_base_task_is_not_deterministic():
    task = FireTask(0, 0)
    s = encode_fire(DEFAULT_INITIAL)
    assert len(task.transition_distribution(s, task.joint_action(1, 1))) == 2


@pytest.mark.parametrize("noise", [1, 2, 4])
@pytest.mark.parametrize("key", [(0, 0), (6, 0), (0, 6), (9, 9), (2, 9), (9, 2)])
def test_approximate_model_stays_within_noise_and_range(key, noise):
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(2000):
        model = approximate_model(key, noise, rng)
        assert len(model) == 2
        for v, k in zip(model, key, strict=True):
            assert isinstance(v, int)
            assert abs(v - k) <= noise
            assert 0 <= v <= 9
        seen.add(model)
    # every value of the clipped range ±noise is drawn
    want = {
        (w, d)
        for w in range(max(0, key[0] - noise), min(9, key[0] + noise) + 1)
        for d in range(max(0, key[1] - noise), min(9, key[1] + noise) + 1)
    }
    assert seen == want


@pytest.mark.parametrize("key", [(0, 0), (6, 0), (2, 9), (9, 9)])
def test_approximate_model_without_noise_is_exact(key):
    rng = np.random.default_rng(0)
    assert all(approximate_model(key, 0, rng) == key for _ in range(20))


def test_approximate_model_is_reproducible_from_the_seed():
    a = [approximate_model((6, 0), 1, np.random.default_rng(5)) for _ in range(5)]
    assert len(set(a)) == 1


# --- the robot's knowledge ------------------------------------------------------------------


def test_library_sizes(base):
    Q, Qr = base
    adapt_robot = Robot("perturbation-adapt", Q, Qr)
    assert adapt_robot.uses_adapt
    assert adapt_robot.Qs.shape == (3, *Q.shape)
    assert adapt_robot.Qrs.shape == (3, *Qr.shape)
    assert adapt_robot.counts.shape == (3125, N_ACTIONS, N_ACTIONS)
    assert adapt_robot.active == 0
    for i in range(3):  # every entry starts from the base Q; the stored local value from it too
        np.testing.assert_array_equal(adapt_robot.Qs[i], Q)
        np.testing.assert_array_equal(adapt_robot.Qrs[i], max_local(Q, N_ACTIONS))
    for c in ("perturbation-q", "procedural-q"):
        r = Robot(c, Q, Qr)
        assert not r.uses_adapt
        assert r.Qs.shape == (1, *Q.shape) and r.Qrs.shape == (1, *Qr.shape)
    assert Robot("perturbation-adapt", Q, Qr, n_variants=5).Qs.shape[0] == 5


def test_offline_base_is_q_learning_on_the_deterministic_task(base):
    Q, Qr = base
    assert Q.shape == (3125, 36) and Qr.shape == (3125, 6)
    ref = q_learning(deterministic_base_task(), 3000, local=True, start="random", seed=0)
    np.testing.assert_array_equal(Q, ref.Q)
    np.testing.assert_array_equal(Qr, ref.Q_local)
    Q2, _ = offline_base(3000, seed=1)
    assert not np.array_equal(Q, Q2)


@pytest.mark.parametrize("local", LOCAL_VALUES)
def test_simulate_changes_only_the_active_entry(base, local):
    robot = Robot("perturbation-adapt", *base, options=ProtocolOptions(local_value=local))
    robot.active = 1
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    model, params = FireTask(6, 0), QParams()
    robot.simulate(model, 400, params, seed=3)
    for i in (0, 2):
        np.testing.assert_array_equal(robot.Qs[i], Qs0[i])
        np.testing.assert_array_equal(robot.Qrs[i], Qrs0[i])
    if local == "stored":  # the stored table learns with the joint Q (compiled loop)
        ref = learn_alone(model, Qs0[[1]], Qrs0[[1]], 400, start="random", params=params, seed=3)
        np.testing.assert_array_equal(robot.Qs[1], ref.library[0])
        np.testing.assert_array_equal(robot.Qrs[1], ref.library_local[0])
        assert not np.array_equal(robot.Qrs[1], Qrs0[1])
    else:  # Q(s, a_r) is derived from the joint Q: no table to learn
        ref = q_learning(model, 400, Q=Qs0[1], start="random", params=params, seed=3)
        np.testing.assert_array_equal(robot.Qs[1], ref.Q)
        np.testing.assert_array_equal(robot.Qrs[1], Qrs0[1])
    # the same joint Q either way: the stored table never steers the robot-only learning
    np.testing.assert_array_equal(
        robot.Qs[1], q_learning(model, 400, Q=Qs0[1], start="random", params=params, seed=3).Q
    )
    assert not np.array_equal(robot.Qs[1], Qs0[1])
    # the caller's base arrays are never touched
    np.testing.assert_array_equal(Qs0[0], base[0])


def test_simulate_zero_episodes_is_a_no_op(base):
    robot = Robot("perturbation-q", *base)
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    robot.simulate(FireTask(0, 6), 0, QParams(), seed=0)
    np.testing.assert_array_equal(robot.Qs, Qs0)
    np.testing.assert_array_equal(robot.Qrs, Qrs0)


def _robot_with(background: int, n_entries: int = 3, local: str = "stored") -> Robot:
    rng = np.random.default_rng(background)
    robot = Robot("perturbation-adapt", np.zeros((3125, 36)), np.zeros((3125, 6)),
                  options=ProtocolOptions(local_value=local))  # fmt: skip
    robot.Qs = rng.normal(size=(n_entries, 3125, 36))
    robot.Qrs = rng.normal(size=(n_entries, 3125, 6))
    return robot


def test_learn_step_is_the_q_learning_rule_on_the_active_entry_only():
    robot = _robot_with(1)
    robot.active = 1
    s, s2 = 100, 200
    a_h, a_r = 2, 4
    joint = a_h * N_ACTIONS + a_r
    robot.Qs[1, s, joint] = 2.0
    robot.Qs[1, s2, :] = -5.0
    robot.Qs[1, s2, 7] = 10.0  # max_a' Q(s2, a') = 10
    robot.Qrs[1, s, a_r] = 1.0
    robot.Qrs[1, s2, :] = -5.0
    robot.Qrs[1, s2, 3] = 20.0  # max Q_local(s2, ·) = 20: not the target any more (issue 9)
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    params = QParams(alpha=0.25, gamma=0.9)
    robot.learn_step(s, joint, -13.0, s2, False, params, N_ACTIONS, all_entries=False)
    # Q:       2 + 0.25 * (-13 + 0.9 * 10 - 2) = 0.5
    # Q_local: 1 + 0.25 * (-13 + 0.9 * 10 - 1) = -0.25 (the joint Q's target)
    assert robot.Qs[1, s, joint] == pytest.approx(0.5, abs=1e-12)
    assert robot.Qrs[1, s, a_r] == pytest.approx(-0.25, abs=1e-12)
    changed_q = np.argwhere(robot.Qs != Qs0)
    changed_r = np.argwhere(robot.Qrs != Qrs0)
    assert changed_q.tolist() == [[1, s, joint]]
    assert changed_r.tolist() == [[1, s, a_r]]
    assert robot.counts.sum() == 0  # not observed: nothing counted


def test_learn_step_keeps_no_table_when_the_local_value_is_derived():
    for local in ("max", "expected"):
        robot = _robot_with(4, local=local)
        Qrs0 = robot.Qrs.copy()
        robot.learn_step(5, 8, -10.0, 6, False, QParams(), N_ACTIONS, all_entries=True,
                         observed=True)  # fmt: skip
        np.testing.assert_array_equal(robot.Qrs, Qrs0)
        assert robot.counts[5, 8 % N_ACTIONS, 8 // N_ACTIONS] == 1.0 and robot.counts.sum() == 1


def test_learn_step_at_a_terminal_transition_ignores_the_next_state():
    robot = _robot_with(2)
    robot.active = 2
    s, s2, joint = 7, 8, 5 * N_ACTIONS + 0  # a_h = WAIT, a_r = A
    robot.Qs[2, s, joint] = 2.0
    robot.Qrs[2, s, 0] = -3.0
    params = QParams(alpha=0.5, gamma=0.9)
    robot.learn_step(s, joint, -10.0, s2, True, params, N_ACTIONS, all_entries=False)
    assert robot.Qs[2, s, joint] == pytest.approx(2.0 + 0.5 * (-10.0 - 2.0))
    assert robot.Qrs[2, s, 0] == pytest.approx(-3.0 + 0.5 * (-10.0 + 3.0))


def test_learn_step_all_entries_updates_each_entry_with_its_own_values():
    robot = _robot_with(3)
    robot.active = 0
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    s, s2, joint, r = 1234, 1233, 3 * N_ACTIONS + 1, -21.0
    params = QParams(alpha=0.05, gamma=1.0)
    robot.learn_step(s, joint, r, s2, False, params, N_ACTIONS, all_entries=True)
    for i in range(3):
        want_q = Qs0[i, s, joint] + 0.05 * (r + Qs0[i, s2].max() - Qs0[i, s, joint])
        want_r = Qrs0[i, s, 1] + 0.05 * (r + Qs0[i, s2].max() - Qrs0[i, s, 1])
        assert robot.Qs[i, s, joint] == pytest.approx(want_q, rel=1e-12)
        assert robot.Qrs[i, s, 1] == pytest.approx(want_r, rel=1e-12)
    assert np.argwhere(robot.Qs != Qs0).tolist() == [[i, s, joint] for i in range(3)]
    assert np.argwhere(robot.Qrs != Qrs0).tolist() == [[i, s, 1] for i in range(3)]


def _trained_library(base) -> Robot:
    """An AdaPT robot whose three entries differ (each simulated on its variant)."""
    robot = Robot("perturbation-adapt", *base)
    for i, key in enumerate([(0, 0), (6, 0), (0, 6)]):
        robot.active = i
        robot.simulate(FireTask(*key), 300, QParams(), seed=10 + i)
    return robot


def test_decide_with_adapt_picks_the_max_weight_entry_and_adapts_the_library(base):
    robot = _trained_library(base)
    cfg = small_cfg()
    model = FireTask(2, 9)
    s = model.initial_states()[0]
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    ref = adapt(model, Qs0, 50, start=[s], params=cfg.params, transfer=cfg.transfer, seed=7)
    robot.active = (ref.index + 1) % 3  # decide must move it
    robot.decide(model, s, 50, cfg, seed=7)
    assert robot.active == ref.index == max_weight_index(ref.W, ref.U)
    assert ref.W[ref.index] == ref.W[ref.U > 0].max()
    np.testing.assert_array_equal(robot.Qs, ref.library)
    np.testing.assert_array_equal(robot.Qrs, Qrs0)  # no stored table with the default
    assert not np.array_equal(robot.Qs, Qs0)
    np.testing.assert_array_equal(robot.Q, robot.Qs[robot.active])


def test_decide_with_a_stored_local_value_adapts_it_with_the_library(base):
    opts = ProtocolOptions(local_value="stored")
    robot = Robot("perturbation-adapt", *base, options=opts)
    cfg = small_cfg(protocol=opts)
    model = FireTask(2, 9)
    s = model.initial_states()[0]
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    ref = learn_alone(model, Qs0, Qrs0, 50, start=[s], params=cfg.params, transfer=cfg.transfer,
                      seed=7)  # fmt: skip
    robot.decide(model, s, 50, cfg, seed=7)
    assert robot.active == ref.index
    np.testing.assert_array_equal(robot.Qs, ref.library)
    np.testing.assert_array_equal(robot.Qrs, ref.library_local)
    np.testing.assert_array_equal(robot.Q_local, robot.Qrs[robot.active])


def test_local_value_max_is_exactly_the_max_over_human_actions(base):
    robot = Robot("perturbation-q", *base, options=ProtocolOptions(local_value="max"))
    q = robot.Q.reshape(-1, N_ACTIONS, N_ACTIONS)
    np.testing.assert_array_equal(robot.Q_local, q.max(axis=1))
    task = FireTask(5, 5)
    for s in task.random_start_states()[::97]:
        f = task.feasible_actions(int(s))
        qr, belief = robot.local(int(s), f)
        assert belief is None
        np.testing.assert_array_equal(qr, q[s][f].max(axis=0))  # over the feasible a_h


def test_local_value_expected_converges_to_the_partners_empirical_distribution(base):
    """P(a_h | s, a_r) from counts: uniform over the feasible a_h at first, then the partner's
    empirical frequencies; Q(s, a_r) is the expectation of the joint Q under it."""
    opts = ProtocolOptions(local_value="expected", prior=1.0)
    robot = Robot("perturbation-q", *base, options=opts)
    task = FireTask(5, 5)
    s = int(task.initial_states()[0])
    f = task.feasible_actions(s)
    q = robot.Q[s].reshape(N_ACTIONS, N_ACTIONS)
    qr, belief = robot.local(s, f)
    np.testing.assert_allclose(belief[:, f], 1 / len(f))
    np.testing.assert_allclose(qr, q[f].mean(axis=0))
    # a partner who, given a_r = 0, takes f[0] 60 %, f[1] 30 %, f[-1] 10 % of the time
    rng = np.random.default_rng(0)
    want = np.zeros(N_ACTIONS)
    want[[f[0], f[1], f[-1]]] = [0.6, 0.3, 0.1]
    for a_h in rng.choice(N_ACTIONS, size=20000, p=want):
        robot.observe(s, int(a_h), 0)
    qr, belief = robot.local(s, f)
    emp = robot.counts[s, 0] / robot.counts[s, 0].sum()
    np.testing.assert_allclose(belief[0], emp, atol=1e-3)
    np.testing.assert_allclose(belief[0], want, atol=0.02)
    assert qr[0] == pytest.approx(float(belief[0] @ q[:, 0]))
    np.testing.assert_allclose(belief[1:, f], 1 / len(f))  # other a_r: still the prior


def test_play_round_counts_only_the_partners_own_choices(base):
    opts = ProtocolOptions(local_value="expected")
    task = FireTask(6, 0)
    robot = Robot("perturbation-q", *base, options=opts)
    steps = play_round(task, robot, make_partner("random"), TRAIN, small_cfg(protocol=opts),
                       model=task, seed=5)  # fmt: skip
    own = [x for x in steps if x.exchange.decided_by == "partner"]
    assert robot.counts.sum() == len(own)
    for x in own:
        assert robot.counts[x.state, x.exchange.robot_action, x.exchange.human_action] >= 1


def test_play_round_refuses_a_robot_built_with_other_options(base):
    robot = Robot("perturbation-q", *base, options=ProtocolOptions(local_value="max"))
    with pytest.raises(InvalidParameterError, match=r"options=cfg\.protocol"):
        play_round(FireTask(6, 0), robot, make_partner("random"), TRAIN, small_cfg(),
                   model=FireTask(6, 0), seed=5)  # fmt: skip


def test_once_per_task_decides_before_the_first_step_only(base):
    task = FireTask(0, 0, initial=TEST_BASE_INITIAL)
    cfg = small_cfg(decision="once_per_task")
    ticks = [0.0]
    robot = _trained_library(base)
    calls = _spy_decide(robot, ticks)
    steps = play_round(task, robot, make_partner("semi-rational"), TEST, cfg, model=task, seed=1,
                       clock=lambda: ticks[0])  # fmt: skip
    assert len(steps) > 1 and calls == [steps[0].state]
    assert cfg.decides_at(0) and not cfg.decides_at(3)
    assert small_cfg().decides_at(3)
    with pytest.raises(InvalidParameterError, match="decision='sometimes'"):
        small_cfg(decision="sometimes")
    d = cfg.to_dict()
    assert d["decision"] == "once_per_task" and d["protocol"]["local_value"] == "expected"
    assert CoLearningConfig(**{**d, "params": QParams()}).protocol == cfg.protocol


def _reachable(task: FireTask, s: int) -> set[int]:
    """Non-goal states reachable from ``s`` under any joint actions."""
    seen, todo = {s}, [s]
    while todo:
        x = todo.pop()
        for joint in range(task.n_joint):
            for y in task.transition_distribution(x, joint):
                if y not in seen and not task.is_goal(y):
                    seen.add(y)
                    todo.append(y)
    return seen


@pytest.mark.parametrize("condition", ["perturbation-q", "procedural-q"])
def test_decide_in_a_q_condition_learns_from_the_given_state_only(base, condition):
    robot = Robot(condition, *base)
    cfg = small_cfg(condition)
    model = FireTask(0, 0)
    s = encode_fire((0, 2, 0, 1, 0))
    Q0, Qr0 = robot.Qs[0].copy(), robot.Qrs[0].copy()
    robot.decide(model, s, 50, cfg, seed=4)
    assert robot.active == 0
    ref = q_learning(model, 50, Q=Q0, start=[s], params=cfg.params, seed=4)
    np.testing.assert_array_equal(robot.Qs[0], ref.Q)
    np.testing.assert_array_equal(robot.Qrs[0], Qr0)
    changed = set(np.flatnonzero((robot.Qs[0] != Q0).any(axis=1)).tolist())
    assert s in changed
    assert changed <= _reachable(model, s)


def test_arrays_round_trip(base):
    robot = _trained_library(base)
    robot.active = 2
    other = Robot("perturbation-adapt", *base)
    other.load_arrays({k: np.array(v) for k, v in robot.arrays().items()})
    assert other.active == 2
    np.testing.assert_array_equal(other.Qs, robot.Qs)
    np.testing.assert_array_equal(other.Qrs, robot.Qrs)


# --- one round ------------------------------------------------------------------------------


TRAIN = Round("train-1", 1, (0, 0), 0)
TEST = Round("test-1", 1, (0, 0), -1, True, TEST_BASE_INITIAL)


def _spy_decide(robot: Robot, ticks: list[float], step: float = 0.25) -> list[int]:
    calls: list[int] = []
    real = robot.decide

    def decide(model, s, episodes, cfg, seed):
        calls.append(s)
        ticks[0] += step  # the decision takes 0.25 "seconds" on the fake clock
        return real(model, s, episodes, cfg, seed)

    robot.decide = decide  # instance attribute shadows the method
    return calls


def _check_round(task: FireTask, steps, horizon: int, start_state: int, start_step: int = 0):
    assert steps, "a round from a non-goal state has at least one step"
    assert [x.step for x in steps] == list(range(start_step, start_step + len(steps)))
    assert steps[0].state == start_state
    for a, b in itertools.pairwise(steps):
        assert b.state == a.next_state
        assert not a.done
    for x in steps:
        assert x.reward == task.reward(x.state, x.next_state)
        assert x.joint == task.joint_action(x.exchange.human_action, x.exchange.robot_action)
        assert x.seconds >= x.decision_seconds >= 0
    last = steps[-1]
    assert (last.done and task.is_goal(last.next_state)) or last.step == horizon - 1
    assert last.done == task.is_goal(last.next_state)


@pytest.mark.parametrize("partner", ["rational", "semi-rational", "random", "noisy-rational"])
def test_play_round_alternates_initiators_and_ends_at_the_goal_or_horizon(base, partner):
    task = FireTask(0, 0)
    robot = Robot("perturbation-q", *base)
    cfg = small_cfg("perturbation-q")
    seen = []
    steps = play_round(
        task, robot, make_partner(partner), TRAIN, cfg, model=task, seed=3, on_step=seen.append
    )
    _check_round(task, steps, cfg.horizon_rounds, task.initial_states()[0])
    assert [x.exchange.initiator for x in steps] == [
        "robot" if i % 2 == 0 else "human" for i in range(len(steps))
    ]
    assert seen == steps  # on_step saw every step, in order
    assert sum(x.reward for x in steps) < 0


def test_play_round_stops_at_the_horizon(base):
    task = FireTask(0, 0)  # DEFAULT_INITIAL needs at least three steps
    robot = Robot("procedural-q", *base)
    cfg = small_cfg("procedural-q", horizon_rounds=2)
    steps = play_round(task, robot, make_partner("random"), TRAIN, cfg, model=task, seed=0)
    assert len(steps) == 2
    assert not steps[-1].done and not task.is_goal(steps[-1].next_state)


def test_play_round_from_a_goal_state_has_no_step(base):
    task = FireTask(0, 0)
    robot = Robot("procedural-q", *base)
    goal = encode_fire((0, 4, 0, 0, 0))
    steps = play_round(
        task,
        robot,
        make_partner("random"),
        TRAIN,
        small_cfg("procedural-q"),
        model=task,
        seed=0,
        start_state=goal,
    )
    assert steps == []


def test_test_rounds_decide_every_step_and_training_rounds_never(base):
    task = FireTask(0, 0, initial=TEST_BASE_INITIAL)
    cfg = small_cfg()
    ticks = [0.0]
    clock = lambda: ticks[0]  # noqa: E731 - only decide advances the fake clock

    robot = _trained_library(base)
    calls = _spy_decide(robot, ticks)
    steps = play_round(
        task, robot, make_partner("semi-rational"), TEST, cfg, model=task, seed=1, clock=clock
    )
    assert calls == [x.state for x in steps]
    assert all(x.decision_seconds == 0.25 for x in steps)
    assert steps[0].exchange.initiator == "robot"  # §7.2: the robot opens every test session

    robot = _trained_library(base)
    calls = _spy_decide(robot, ticks)
    steps = play_round(
        task, robot, make_partner("semi-rational"), TRAIN, cfg, model=task, seed=1, clock=clock
    )
    assert calls == []
    assert all(x.decision_seconds == 0.0 for x in steps)


def test_real_test_round_decisions_take_time(base):
    task = FireTask(2, 9)
    robot = _trained_library(base)
    steps = play_round(task, robot, make_partner("random"), TEST, small_cfg(), model=task, seed=2)
    assert all(x.decision_seconds > 0 for x in steps)


def test_play_round_without_learning_leaves_the_robot_unchanged(base):
    task = FireTask(6, 0)
    robot = Robot("perturbation-adapt", *base)
    robot.active = 1
    Qs0, Qrs0 = robot.Qs.copy(), robot.Qrs.copy()
    steps = play_round(
        task, robot, make_partner("random"), TRAIN, small_cfg(), model=task, seed=5, learn=False
    )
    assert steps
    np.testing.assert_array_equal(robot.Qs, Qs0)
    np.testing.assert_array_equal(robot.Qrs, Qrs0)
    assert robot.active == 1


def test_training_round_learning_is_one_learn_step_per_executed_step(base):
    task = FireTask(6, 0)
    cfg = small_cfg()
    robot = Robot("perturbation-adapt", *base)
    robot.active = 1
    replica = Robot("perturbation-adapt", *base)
    replica.active = 1
    steps = play_round(task, robot, make_partner("random"), TRAIN, cfg, model=task, seed=5)
    for x in steps:
        replica.learn_step(
            x.state,
            x.joint,
            x.reward,
            x.next_state,
            x.done,
            cfg.params,
            N_ACTIONS,
            all_entries=False,
            observed=x.exchange.decided_by == "partner",
        )
    np.testing.assert_array_equal(robot.Qs, replica.Qs)
    np.testing.assert_array_equal(robot.Qrs, replica.Qrs)
    np.testing.assert_array_equal(robot.counts, replica.counts)
    for i in (0, 2):  # training touches only the entry being trained
        np.testing.assert_array_equal(robot.Qs[i], base[0])


def test_play_round_continues_from_a_given_step_and_state(base):
    task = FireTask(0, 0)
    robot = Robot("perturbation-q", *base)
    cfg = small_cfg("perturbation-q")
    s = encode_fire((2, 3, 0, 2, 1))
    steps = play_round(
        task,
        robot,
        make_partner("random"),
        TRAIN,
        cfg,
        model=task,
        seed=9,
        start_state=s,
        start_step=3,
    )
    _check_round(task, steps, cfg.horizon_rounds, s, start_step=3)
    assert [x.exchange.initiator for x in steps][:2] == ["human", "robot"]


def test_play_round_gives_the_partner_the_time_limit(base):
    seen = []

    class Recording(RandomPartner):
        def initiate(self, turn):
            seen.append(turn.time_limit)
            return super().initiate(turn)

        def respond(self, turn, suggestion):
            seen.append(turn.time_limit)
            return super().respond(turn, suggestion)

        def choose(self, turn, robot_action):
            seen.append(turn.time_limit)
            return super().choose(turn, robot_action)

    task = FireTask(0, 0)
    robot = Robot("procedural-q", *base)
    steps = play_round(
        task,
        robot,
        Recording(),
        TRAIN,
        small_cfg("procedural-q"),
        model=task,
        seed=0,
        time_limit=7.5,
    )
    assert len(seen) == len(steps) and set(seen) == {7.5}


def test_play_round_is_reproducible_from_its_seed(base):
    task = FireTask(2, 9)

    def run(seed):
        robot = _trained_library(base)
        steps = play_round(
            task, robot, make_partner("semi-rational"), TEST, small_cfg(), model=task, seed=seed
        )
        return [(x.state, x.joint, x.next_state, x.reward) for x in steps], robot.Qs

    a, Qa = run(4)
    b, Qb = run(4)
    assert a == b
    np.testing.assert_array_equal(Qa, Qb)


def test_round_seed_is_deterministic_and_distinct():
    seeds = {round_seed(s, i, k) for s in (0, 1) for i in range(12) for k in (-2, -1, 0, 1, 29)}
    assert len(seeds) == 2 * 12 * 5
    assert round_seed(3, 4, 5) == round_seed(3, 4, 5)
    assert all(0 <= x < 2**32 for x in seeds)
