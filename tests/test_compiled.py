"""The compiled exchange (AdaPT with a partner in the loop) against the Python protocol."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import adapt, q_learning
from perturb_robot.learning.kernels import seed_kernel
from perturb_robot.team.compiled import (
    adapt_with_partner,
    communicate_k,
    feasible_actions_k,
    partner_vector,
    threshold_vector,
)
from perturb_robot.team.exchange import communicate
from perturb_robot.team.partners import Turn, make_partner
from perturb_robot.team.protocol import AdaptiveThresholds, FixedThresholds

N = 6


@pytest.fixture(scope="module")
def task():
    return FireTask(5, 5)


def _tables(seed, task):
    rng = np.random.default_rng(seed)
    Q = rng.normal(-100, 20, (task.n_states, N * N))
    Qr = rng.normal(-100, 20, (task.n_states, N))
    return Q, Qr


def _states(task, k=40, seed=0):
    rs = task.random_start_states()
    return np.random.default_rng(seed).choice(rs, k, replace=False)


def test_feasible_actions_match_the_domain(task):
    out = np.zeros(N, dtype=np.int64)
    for s in _states(task, 200):
        n = feasible_actions_k(task.kernel_kind, int(s), N, out)
        assert out[:n].tolist() == task.feasible_actions(int(s))


@pytest.mark.parametrize("robot_opens", [True, False])
@pytest.mark.parametrize("p_suggest", [0.0, 1.0])
@pytest.mark.parametrize("eps", [(0.0, 0.0), (5.0, 5.0), (30.0, 30.0)])
def test_rational_exchange_equals_the_python_protocol(task, robot_opens, p_suggest, eps):
    """With continuous values a rational partner is deterministic: both must agree exactly."""
    Q, Qr = _tables(1, task)
    partner = make_partner("rational", p_suggest=p_suggest)
    pv = partner_vector(partner)
    feas = np.zeros(N, dtype=np.int64)
    for s in _states(task):
        s = int(s)
        nf = feasible_actions_k(task.kernel_kind, s, N, feas)
        seed_kernel(3)
        got = communicate_k(robot_opens, Q, Qr, s, N, pv, eps[0], eps[1], feas, nf)
        q = Q[s].reshape(N, N)
        f = task.feasible_actions(s)
        turn = Turn(s, q, f, f, np.random.default_rng(0), task.action_names)
        ex = communicate("robot" if robot_opens else "human", q, Qr[s], partner, turn,
                         FixedThresholds(*eps))  # fmt: skip
        assert got == ex.human_action * N + ex.robot_action, s


def _python_joint_counts(task, s, Q, Qr, partner, th, n, opens):
    q = Q[s].reshape(N, N)
    f = task.feasible_actions(s)
    rng = np.random.default_rng(11)
    c = Counter()
    for _ in range(n):
        ex = communicate(opens, q, Qr[s], partner, Turn(s, q, f, f, rng, task.action_names), th)
        c[ex.human_action * N + ex.robot_action] += 1
    return c


@pytest.mark.parametrize("kind", ["random", "semi-rational", "noisy-rational"])
@pytest.mark.parametrize("opens", ["robot", "human"])
def test_stochastic_partners_have_the_python_distribution(task, kind, opens):
    Q, Qr = _tables(2, task)
    s = int(task.initial_states()[0])
    kw = {"beta": 20.0} if kind == "noisy-rational" else {}
    partner = make_partner(kind, **kw)
    th = FixedThresholds(5.0, 5.0)
    n = 6000
    py = _python_joint_counts(task, s, Q, Qr, partner, th, n, opens)
    feas = np.zeros(N, dtype=np.int64)
    nf = feasible_actions_k(task.kernel_kind, s, N, feas)
    seed_kernel(5)
    pv = partner_vector(partner)
    kc = Counter(communicate_k(opens == "robot", Q, Qr, s, N, pv, 5.0, 5.0, feas, nf)
                 for _ in range(n))  # fmt: skip
    keys = set(py) | set(kc)
    # Total variation distance between the two empirical distributions.
    tv = 0.5 * sum(abs(py[k] - kc[k]) for k in keys) / n
    assert tv < 0.05, (tv, py.most_common(5), kc.most_common(5))


def test_adapt_with_partner_learns_and_returns_an_adapt_result(task):
    lib = np.stack([q_learning(FireTask(w, d), 3000, local=True, seed=i).Q
                    for i, (w, d) in enumerate([(0, 0), (5, 0)])])  # fmt: skip
    loc = np.stack([q_learning(FireTask(w, d), 3000, local=True, seed=i).Q_local
                    for i, (w, d) in enumerate([(0, 0), (5, 0)])])  # fmt: skip
    res = adapt_with_partner(task, lib, loc, make_partner("rational"), FixedThresholds(), 200,
                             seed=1)  # fmt: skip
    assert res.U.sum() == 200 and res.returns.shape == (200,)
    assert np.array_equal(res.Q, res.library[res.index])
    assert not np.array_equal(res.library, lib)  # every entry updated
    again = adapt_with_partner(task, lib, loc, make_partner("rational"), FixedThresholds(), 200,
                               seed=1)  # fmt: skip
    assert np.array_equal(again.library, res.library)


def test_a_partner_in_the_loop_changes_what_is_learned(task):
    base = q_learning(FireTask(0, 0), 3000, local=True, seed=0)
    lib, loc = base.Q[None], base.Q_local[None]
    alone = adapt(task, lib, 300, library_local=loc, start="random", seed=4)
    rnd = adapt_with_partner(task, lib, loc, make_partner("random"), FixedThresholds(10, 10), 300,
                             seed=4)  # fmt: skip
    assert not np.array_equal(alone.library, rnd.library)


def test_vectors_and_bad_input(task):
    assert threshold_vector(FixedThresholds(2, 5)).tolist()[:3] == [0.0, 2.0, 5.0]
    assert threshold_vector(AdaptiveThresholds())[0] == 1.0
    assert partner_vector(make_partner("semi-rational", top=2))[2] == 2
    with pytest.raises(InvalidParameterError, match="threshold"):
        threshold_vector(object())
    Q = np.zeros((2, task.n_states, 36))
    with pytest.raises(InvalidParameterError, match="library_local shape"):
        adapt_with_partner(task, Q, np.zeros((2, 5, 6)), make_partner("random"))
