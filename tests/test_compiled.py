"""The compiled exchange (AdaPT with a partner in the loop) against the Python protocol."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
from _exchange_counts import compiled_joint_counts

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import adapt, q_learning
from perturb_robot.learning.kernels import seed_kernel
from perturb_robot.team.compiled import (
    adapt_with_partner,
    communicate_k,
    feasible_actions_k,
    learn_alone,
    options_vector,
    partner_vector,
    threshold_vector,
)
from perturb_robot.team.exchange import communicate
from perturb_robot.team.partners import Turn, make_partner
from perturb_robot.team.protocol import (
    LOCAL_VALUES,
    AdaptiveThresholds,
    FixedThresholds,
    ProtocolOptions,
    belief_matrix,
    joint_values,
    local_values,
    max_local,
)

N = 6


@pytest.fixture(scope="module")
def task():
    return FireTask(5, 5)


def _tables(seed, task):
    rng = np.random.default_rng(seed)
    Q = rng.normal(-100, 20, (task.n_states, N * N))
    Qr = rng.normal(-100, 20, (task.n_states, N))
    C = rng.integers(0, 6, (task.n_states, N, N)).astype(float)
    return Q, Qr, C


def _python(opens, Q, Qr, C, s, task, partner, th, opts, rng):
    """The Python exchange with the local value and belief of ``opts``."""
    q = joint_values(Q, s, N)
    f = task.feasible_actions(s)
    belief = belief_matrix(C[s], f, opts.prior) if opts.local_value == "expected" else None
    qr = local_values(q, opts.local_value, f, belief=belief, stored=Qr[s])
    turn = Turn(s, q, f, f, rng, task.action_names)
    return communicate(opens, q, qr, partner, turn, th, options=opts, belief=belief)


def _states(task, k=40, seed=0):
    rs = task.random_start_states()
    return np.random.default_rng(seed).choice(rs, k, replace=False)


def test_feasible_actions_match_the_domain(task):
    out = np.zeros(N, dtype=np.int64)
    for s in _states(task, 200):
        n = feasible_actions_k(task.kernel_kind, int(s), N, out)
        assert out[:n].tolist() == task.feasible_actions(int(s))


@pytest.mark.parametrize("local", LOCAL_VALUES)
@pytest.mark.parametrize("line4", ["returned", "answered"])
@pytest.mark.parametrize("robot_opens", [True, False])
@pytest.mark.parametrize("p_suggest", [0.0, 1.0])
@pytest.mark.parametrize("eps", [(0.0, 0.0), (5.0, 5.0), (30.0, 30.0)])
def test_rational_exchange_equals_the_python_protocol(task, local, line4, robot_opens, p_suggest,
                                                      eps):  # fmt: skip
    """With continuous values a rational partner is deterministic: both must agree exactly."""
    Q, Qr, C = _tables(1, task)
    partner = make_partner("rational", p_suggest=p_suggest)
    opts = ProtocolOptions(local_value=local, line4=line4, prior=2.0)
    pv, ov = partner_vector(partner), options_vector(opts)
    feas = np.zeros(N, dtype=np.int64)
    for s in _states(task):
        s = int(s)
        nf = feasible_actions_k(task.kernel_kind, s, N, feas)
        seed_kernel(3)
        got, chose = communicate_k(robot_opens, Q, Qr, C, s, N, pv, eps[0], eps[1], ov, feas, nf)
        ex = _python("robot" if robot_opens else "human", Q, Qr, C, s, task, partner,
                     FixedThresholds(*eps), opts, np.random.default_rng(0))  # fmt: skip
        assert got == ex.human_action * N + ex.robot_action, s
        assert chose == (ex.decided_by == "partner")


def _python_joint_counts(task, s, Q, Qr, C, partner, th, n, opens, opts):
    rng = np.random.default_rng(11)
    c = Counter()
    for _ in range(n):
        ex = _python(opens, Q, Qr, C, s, task, partner, th, opts, rng)
        c[ex.human_action * N + ex.robot_action] += 1
    return c


@pytest.mark.parametrize("kind", ["random", "semi-rational", "noisy-rational"])
@pytest.mark.parametrize("opens", ["robot", "human"])
@pytest.mark.parametrize("local", LOCAL_VALUES)
def test_stochastic_partners_have_the_python_distribution(task, kind, opens, local):
    Q, Qr, C = _tables(2, task)
    s = int(task.initial_states()[0])
    kw = {"beta": 20.0} if kind == "noisy-rational" else {}
    partner = make_partner(kind, **kw)
    th = FixedThresholds(5.0, 5.0)
    opts = ProtocolOptions(local_value=local, line4="answered")
    n = 6000
    py = _python_joint_counts(task, s, Q, Qr, C, partner, th, n, opens, opts)
    kc = compiled_joint_counts(task, s, Q, Qr, C, N, partner, 5.0, 5.0, opts, opens, n)
    keys = set(py) | set(kc)
    # Total variation distance between the two empirical distributions.
    tv = 0.5 * sum(abs(py[k] - kc[k]) for k in keys) / n
    assert tv < 0.05, (tv, py.most_common(5), kc.most_common(5))


def test_compiled_random_partner_accepts_with_the_uniform_feasible_probability(task):
    """No free ½: the random partner accepts a suggestion when its uniform pick is a*_h."""
    Q, Qr, C = _tables(3, task)
    feas = np.zeros(N, dtype=np.int64)
    pv, ov = partner_vector(make_partner("random")), options_vector(
        ProtocolOptions(line4="answered"))  # fmt: skip
    assert pv[3] == -1.0
    for s in _states(task, 5, seed=4):
        s = int(s)
        nf = feasible_actions_k(task.kernel_kind, s, N, feas)
        q = Q[s].reshape(N, N)
        rows = feas[:nf].tolist()
        sub = q[np.ix_(rows, rows)]
        i = int(np.argmax(sub))
        best = (rows[i // nf], rows[i % nf])
        seed_kernel(int(s))
        m = 4000
        hits = sum(communicate_k(True, Q, Qr, C, s, N, pv, 0.0, 0.0, ov, feas, nf)[0]
                   == best[0] * N + best[1] for _ in range(m))  # fmt: skip
        # accepted with 1/nf; a rejection names another a_h, so the joint action differs
        assert abs(hits / m - 1 / nf) <= 4 * np.sqrt((1 / nf) * (1 - 1 / nf) / m)


def test_the_compiled_robot_never_takes_an_infeasible_action(task):
    """Infeasible robot columns get the best values; no exchange may pick them."""
    Q, Qr, C = _tables(5, task)
    feas = np.zeros(N, dtype=np.int64)
    states = _states(task, 60, seed=6)
    for s in states:
        nf = feasible_actions_k(task.kernel_kind, int(s), N, feas)
        for a in set(range(N)) - set(feas[:nf].tolist()):
            Q[s, a::N] += 500.0
            Qr[s, a] += 500.0
    seed_kernel(8)
    for local in LOCAL_VALUES:
        for kind in ("rational", "random", "semi-rational"):
            for line4 in ("returned", "answered"):
                ov = options_vector(ProtocolOptions(local_value=local, line4=line4))
                pv = partner_vector(make_partner(kind))
                for s in states:
                    s = int(s)
                    nf = feasible_actions_k(task.kernel_kind, s, N, feas)
                    f = feas[:nf].tolist()
                    for opens in (True, False):
                        for eps in (0.0, 10.0, 1e9):
                            j, _ = communicate_k(opens, Q, Qr, C, s, N, pv, eps, eps, ov, feas, nf)
                            assert j % N in f and j // N in f


def test_expected_counts_grow_only_with_the_partners_own_choices(task):
    base = q_learning(FireTask(0, 0), 3000, seed=0)
    lib = base.Q[None]
    counts = np.zeros((task.n_states, N, N))
    exp = ProtocolOptions(local_value="expected")
    adapt_with_partner(task, lib, None, make_partner("random"), FixedThresholds(10, 10), 200,
                       seed=2, options=exp, counts=counts)  # fmt: skip
    assert counts.sum() > 0
    for s, _a_r, a_h in zip(*np.nonzero(counts), strict=True):
        assert a_h in task.feasible_actions(int(s))
    # robot control with line 4 as printed: after its suggestions the partner has not chosen
    robot = np.zeros_like(counts)
    adapt_with_partner(task, lib, None, make_partner("random"), FixedThresholds(0, 0), 200,
                       seed=2, options=exp, counts=robot)  # fmt: skip
    assert 0 < robot.sum() < counts.sum()
    other = np.zeros_like(counts)
    adapt_with_partner(task, lib, None, make_partner("random"), FixedThresholds(10, 10), 200,
                       seed=2, options=replace(exp, local_value="max"), counts=other)  # fmt: skip
    assert other.sum() == 0


def test_stored_local_moves_toward_the_joint_target(task):
    """local_value='stored': the table starts at max_{a_h} Q and its updates bootstrap from the
    joint Q, so it stays within the joint Q's range (never ahead of it)."""
    base = q_learning(FireTask(0, 0), 20000, seed=0)
    lib = base.Q[None]
    res = learn_alone(task, lib, None, 300, seed=3)
    init = max_local(lib[0], N)
    assert not np.array_equal(res.library_local[0], init)
    # a state never visited keeps its start value
    assert np.array_equal(res.library_local[0][0], init[0])
    res2 = adapt_with_partner(task, lib, None, make_partner("rational"), FixedThresholds(), 300,
                              seed=3, options=ProtocolOptions(local_value="stored"))  # fmt: skip
    assert not np.array_equal(res2.library_local[0], init)
    plain = adapt_with_partner(task, lib, None, make_partner("rational"), FixedThresholds(), 300,
                               seed=3, options=ProtocolOptions(local_value="max"))  # fmt: skip
    assert np.array_equal(plain.library_local[0], init)  # not kept unless stored


def test_learn_alone_without_stored_tables_is_adapt_for_the_joint_q(task):
    """The robot choosing both actions is Update-QValues: the joint Q's learning does not depend
    on whether a stored local table rides along (same draws, same updates)."""
    lib = np.stack([q_learning(FireTask(w, d), 3000, seed=i).Q
                    for i, (w, d) in enumerate([(0, 0), (5, 0)])])  # fmt: skip
    a = adapt(task, lib, 200, start="random", seed=9)
    b = learn_alone(task, lib, None, 200, start="random", seed=9)
    assert np.array_equal(a.library, b.library) and a.index == b.index
    assert np.array_equal(a.W, b.W)


def test_adapt_with_partner_learns_and_returns_an_adapt_result(task):
    lib = np.stack([q_learning(FireTask(w, d), 3000, local=True, seed=i).Q
                    for i, (w, d) in enumerate([(0, 0), (5, 0)])])  # fmt: skip
    loc = np.stack([q_learning(FireTask(w, d), 3000, local=True, seed=i).Q_local
                    for i, (w, d) in enumerate([(0, 0), (5, 0)])])  # fmt: skip
    res = adapt_with_partner(task, lib, loc, make_partner("rational"), FixedThresholds(), 200,
                             seed=1)  # fmt: skip
    assert res.library_local.shape == loc.shape
    assert res.U.sum() == 200 and res.returns.shape == (200,)
    assert np.array_equal(res.Q, res.library[res.index])
    assert not np.array_equal(res.library, lib)  # every entry updated
    again = adapt_with_partner(task, lib, loc, make_partner("rational"), FixedThresholds(), 200,
                               seed=1)  # fmt: skip
    assert np.array_equal(again.library, res.library)


def test_a_partner_in_the_loop_changes_what_is_learned(task):
    base = q_learning(FireTask(0, 0), 3000, local=True, seed=0)
    lib, loc = base.Q[None], base.Q_local[None]
    alone = adapt(task, lib, 300, start="random", seed=4)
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
