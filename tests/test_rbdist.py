"""RBDist (an RBM per source task, target samples scored by reconstruction error) and
PRQL-RBDist on the fire task (paper §5)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import prql_rbdist
from perturb_robot.learning.evaluation import sample_transitions
from perturb_robot.learning.prql import prql
from perturb_robot.learning.rbdist import (
    FEW_HIDDEN,
    RBM,
    RBMParams,
    _EarlyPRQL,
    _few_hidden_product,
    _hidden_row,
    _sfc64_fill,
    _sigmoid,
    _unit_error32,
    _unit_lists,
    fit_batched,
    rbdist_errors,
    reconstruction_errors,
    train_source_rbms,
    trajectory_data,
    transition_data,
)

N_SAMPLES = 2000
N_HIDDEN = 20
SOURCE_KEYS = [(0, 0), (5, 0), (0, 5)]
N_FEATURES = 5 * 5 + 2 * 6 + 5 * 5  # state digits, two agents' actions, next-state digits


@pytest.fixture(scope="module")
def sources():
    return [FireTask(w, d) for w, d in SOURCE_KEYS]


@pytest.fixture(scope="module")
def rbms(sources):
    return train_source_rbms(sources, N_SAMPLES, N_HIDDEN, seed=0)


@pytest.fixture(scope="module")
def library(sources):
    """Distinct constant Q's, so which one seeded PRQL can be read off the result."""
    task = sources[0]
    return np.stack([np.full((task.n_states, task.n_joint), -float(i)) for i in range(3)])


# -- the data -----------------------------------------------------------------------------------
def test_transition_data_is_one_hot_per_digit(sources):
    data = transition_data(sources[1], 500, start="random", horizon=30, seed=0)
    assert data.shape == (500, N_FEATURES)
    assert set(np.unique(data).tolist()) <= {0.0, 1.0}
    blocks = [5] * 5 + [6] * 2 + [5] * 5
    edges = np.cumsum([0, *blocks])
    for lo, hi in itertools.pairwise(edges):
        np.testing.assert_array_equal(data[:, lo:hi].sum(axis=1), 1.0)


def _preferring(task, joint: int) -> np.ndarray:
    """A Q whose greedy action is ``joint`` everywhere, by a margin no update can close."""
    Q = np.zeros((task.n_states, task.n_joint))
    Q[:, joint] = 1e6
    return Q


def test_trajectory_data_follows_the_sources_learning(sources):
    """ε-greedy on the learned Q: the greedy joint action in about 1 − ε + ε/36 of the samples
    (random actions: 1/36); encoded as the random-action samples are; the library unchanged."""
    task = sources[1]
    Q = _preferring(task, 8)
    data = trajectory_data(task, Q, 3000, seed=0)
    assert data.shape == (3000, N_FEATURES) and set(np.unique(data).tolist()) <= {0.0, 1.0}
    first, second = task.split_joint(8)
    acts = data[:, 25 : 25 + 12]  # the two agents' one-hot actions
    share = np.mean((acts[:, first] == 1) & (acts[:, 6 + second] == 1))
    assert 0.85 < share < 0.96, share
    assert np.all(Q[:, 8] == 1e6) and np.count_nonzero(Q) == task.n_states
    np.testing.assert_array_equal(data, trajectory_data(task, Q, 3000, seed=0))


def test_trajectory_samples_train_the_source_rbms(sources):
    library = np.stack([_preferring(m, j) for m, j in zip(sources, (0, 7, 35), strict=True)])
    a = train_source_rbms(sources, 400, 5, seed=1, source_samples="trajectories",
                          library=library)  # fmt: skip
    b = train_source_rbms(sources, 400, 5, seed=1)
    assert len(a) == 3 and not np.array_equal(a[0].W, b[0].W)
    # each source's RBM explains its own trajectories best
    for i, m in enumerate(sources):
        data = trajectory_data(m, library[i], 400, seed=50 + i)
        assert int(np.argmin([r.reconstruction_error(data) for r in a])) == i


def test_trajectory_samples_need_the_library(sources):
    with pytest.raises(InvalidParameterError, match="needs library"):
        train_source_rbms(sources, 100, 2, source_samples="trajectories")
    good = [np.zeros((m.n_states, m.n_joint)) for m in sources]
    trained: list[int] = []
    with pytest.raises(InvalidParameterError, match=r"library\[2\] has shape \(3, 3\)"):
        train_source_rbms(sources, 100, 2, source_samples="trajectories",
                          library=[*good[:2], np.zeros((3, 3))],
                          on_trained=lambda i, _: trained.append(i))  # fmt: skip
    assert trained == []  # refused before any RBM was trained
    with pytest.raises(InvalidParameterError, match="source_samples='replay'"):
        train_source_rbms(sources, 100, 2, source_samples="replay")


# -- the RBM ------------------------------------------------------------------------------------
def test_reconstruction_error_is_the_mean_squared_error(sources):
    data = transition_data(sources[0], 100, start="random", horizon=30, seed=1)
    rng = np.random.default_rng(0)
    rbm = RBM(data.shape[1], 7, rng, 0.1)
    recon = _sigmoid(_sigmoid(data @ rbm.W + rbm.c) @ rbm.W.T + rbm.b)
    expected = np.mean(np.sum((data - recon) ** 2, axis=1))
    assert rbm.reconstruction_error(data) == pytest.approx(expected, rel=1e-12)
    assert rbm.W.shape == (N_FEATURES, 7)


def test_reconstruction_error_drops_with_training(sources):
    data = transition_data(sources[1], N_SAMPLES, start="random", horizon=30, seed=3)
    errors = []
    for epochs in (1, 5, 20):
        rng = np.random.default_rng(0)
        rbm = RBM(data.shape[1], N_HIDDEN, rng, 0.01)
        if epochs == 1:
            errors.append(rbm.reconstruction_error(data))  # untrained
        rbm.fit(data, RBMParams(epochs=epochs), rng)
        errors.append(rbm.reconstruction_error(data))
    assert errors[0] > errors[1] > errors[2] > errors[3], errors
    assert errors[3] < 0.5 * errors[0]


def test_sigmoid_does_not_overflow():
    with np.errstate(all="raise"):
        y = _sigmoid(np.array([-1e6, -50.0, 0.0, 50.0, 1e6]))
    assert y[0] == 0.0 and y[2] == 0.5 and y[-1] == 1.0
    assert np.all(np.diff(y) >= 0)


@pytest.mark.parametrize(
    "kwargs",
    [{"cd_steps": 0}, {"epochs": 0}, {"batch_size": -1}, {"learning_rate": 0.0}, {"epochs": 1.5}],
)
def test_bad_rbm_params_are_refused(kwargs):
    with pytest.raises(InvalidParameterError):
        RBMParams(**kwargs)


def test_cd_k_with_several_steps_trains(sources):
    data = transition_data(sources[2], 500, start="random", horizon=30, seed=4)
    rng = np.random.default_rng(1)
    rbm = RBM(data.shape[1], 10, rng, 0.01)
    before = rbm.reconstruction_error(data)
    rbm.fit(data, RBMParams(cd_steps=3, epochs=5), rng)
    assert np.all(np.isfinite(rbm.W))
    assert rbm.reconstruction_error(data) < before


# -- batched against reference ------------------------------------------------------------------
#: Batched (float32) and reference (float64) reconstruction errors agree to this relative
#: tolerance; a sampled unit can flip where a uniform lies within float32 rounding of its
#: probability, after which the two trainings drift apart slightly (≤ 1.1e-2 with the paper's
#: 5,000 fire samples and 100 or 500 hidden units: the same source on 19 of the 20 fire test
#: tasks, the other a near tie; docs/readings.md).
BATCHED_RTOL = 1e-2


@pytest.mark.parametrize(
    "n, hidden, params",
    [
        (N_SAMPLES, N_HIDDEN, RBMParams()),
        (500, 7, RBMParams(cd_steps=3, epochs=3, batch_size=33)),  # CD-3, a short last batch
    ],
)
def test_batched_and_reference_choose_the_same_source(sources, n, hidden, params):
    ref = train_source_rbms(sources, n, hidden, rbm=params, seed=0, method="reference")
    bat = train_source_rbms(sources, n, hidden, rbm=params, seed=0, method="batched")
    assert bat[0].W.dtype == np.float32 and ref[0].W.dtype == np.float64
    for target in [*sources, FireTask(1, 5), FireTask(7, 3)]:
        e_ref = rbdist_errors(target, ref, n, seed=3)
        e_bat = rbdist_errors(target, bat, n, seed=3)
        np.testing.assert_allclose(e_bat, e_ref, rtol=BATCHED_RTOL)
        assert int(np.argmin(e_bat)) == int(np.argmin(e_ref)), (e_ref, e_bat)


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.SFC64])
def test_batched_consumes_each_generator_as_the_reference_does(sources, bit_generator):
    """Same initial weights, orders and uniforms: the generators end in the same state, and
    with no flipped sample (CD-2, few steps) the weights agree to float32 rounding. SFC64 is
    advanced inside the compiled loop; other generators give their words up front."""
    params = RBMParams(cd_steps=2, epochs=2, batch_size=40)
    data = np.stack([transition_data(m, 130, start="random", horizon=30, seed=i)
                     for i, m in enumerate(sources)])  # fmt: skip
    ref_rngs = [np.random.Generator(bit_generator(10 + i)) for i in range(3)]
    ref = [RBM(data.shape[2], 9, r, params.init_scale).fit(d, params, r)
           for d, r in zip(data, ref_rngs, strict=True)]  # fmt: skip
    bat_rngs = [np.random.Generator(bit_generator(10 + i)) for i in range(3)]
    bat = fit_batched(data, 9, params, bat_rngs)
    for a, b, ra, rb in zip(ref, bat, ref_rngs, bat_rngs, strict=True):
        sa, sb = ra.bit_generator.state, rb.bit_generator.state
        assert repr(sa) == repr(sb)  # SFC64's state holds an array
        np.testing.assert_allclose(b.W, a.W, atol=1e-5)
        np.testing.assert_allclose(b.b, a.b, atol=1e-5)
        np.testing.assert_allclose(b.c, a.c, atol=1e-5)


@pytest.mark.parametrize("hidden", [1, FEW_HIDDEN])
def test_few_hidden_units_take_the_loop_for_the_product(sources, hidden):
    """Up to FEW_HIDDEN units the hidden-to-visible product is a compiled loop, not BLAS: the
    same product, and RBMs that agree with the reference."""
    rng = np.random.default_rng(hidden)
    H = (rng.random((50, hidden)) < 0.5).astype(np.float32) * np.float32(0.5)
    W = rng.normal(size=(N_FEATURES, hidden)).astype(np.float32)
    PV = np.full((50, N_FEATURES), np.nan, dtype=np.float32)
    _few_hidden_product(H, W, 37, PV)
    np.testing.assert_allclose(PV[:37], H[:37] @ W.T, rtol=1e-6, atol=1e-6)
    assert np.isnan(PV[37:]).all()  # only the minibatch's rows
    params = RBMParams(epochs=3)
    ref = train_source_rbms(sources, 500, hidden, rbm=params, seed=4, method="reference")
    bat = train_source_rbms(sources, 500, hidden, rbm=params, seed=4, threads=2)
    target = FireTask(7, 3)
    e_ref, e_bat = rbdist_errors(target, ref, 500, seed=5), rbdist_errors(target, bat, 500, seed=5)
    np.testing.assert_allclose(e_bat, e_ref, rtol=BATCHED_RTOL)
    assert int(np.argmin(e_bat)) == int(np.argmin(e_ref))


def test_compiled_sfc64_is_numpys_stream():
    bg = np.random.SFC64(7)
    bg.random_raw(3)
    state = bg.state["state"]["state"].copy()
    out = np.empty(10, dtype=np.uint32)
    _sfc64_fill(state, out, 9)  # 9 words: five 64-bit draws, the last one's high half unused
    np.testing.assert_array_equal(out, bg.random_raw(5).view(np.uint32))
    np.testing.assert_array_equal(state, bg.state["state"]["state"])


@pytest.mark.parametrize("n", range(21))
def test_hidden_row_adds_as_pass_after_pass(n):
    """One pass (up to 15 units) or pass after pass (more): c, then the selected rows four at
    a time, then one at a time, the same float32 sums, bit for bit."""
    rng = np.random.default_rng(n)
    W = rng.normal(0.0, 3.0, size=(30, 37)).astype(np.float32)
    c = rng.normal(0.0, 1.0, size=37).astype(np.float32)
    act = np.full(31, 29, dtype=np.int32)  # the spare entries: rows that must not be added
    act[:n] = rng.choice(29, size=n, replace=False)
    x = c.copy()
    for g in range(0, n - n % 4, 4):
        x += (W[act[g]] + W[act[g + 1]]) + (W[act[g + 2]] + W[act[g + 3]])
    for g in range(n - n % 4, n):
        x += W[act[g]]
    want, got = np.empty_like(c), np.empty_like(c)
    _hidden_row(np.zeros(1, np.int32), 0, np.zeros((1, 37), np.float32), x, want)  # tanh(x/2)
    _hidden_row(act, n, W, c, got)
    np.testing.assert_array_equal(got, want)


def test_compiled_tanh_is_within_a_few_float32_steps():
    x = np.linspace(-12, 12, 200_001, dtype=np.float32)
    t = np.empty_like(x)  # tanh((c + nothing) / 2) with c = 2x: tanh(x)
    _hidden_row(np.zeros(1, np.int32), 0, np.zeros((1, x.size), np.float32), 2 * x, t)
    err = np.abs(t.astype(np.float64) - np.tanh(x.astype(np.float64)))
    assert err.max() < 4e-7, err.max()  # a few float32 steps (6e-8 near ±1)
    assert np.all(np.abs(t) <= 1.0)


def test_reconstruction_error_of_binary_data_is_the_dense_one(sources):
    data = transition_data(sources[0], 400, start="random", horizon=30, seed=2)
    rbm = RBM(data.shape[1], 6, np.random.default_rng(3), 0.5)
    rbm.c += 0.3
    dense = np.mean(np.sum((rbm.visible_probs(rbm.hidden_probs(data)) - data) ** 2, axis=1))
    assert rbm.reconstruction_error(data) == pytest.approx(dense, rel=1e-12)
    f32 = RBM.from_arrays(*(a.astype(np.float32) for a in (rbm.W, rbm.b, rbm.c)))
    assert f32.reconstruction_error(data) == pytest.approx(dense, rel=1e-5)  # compiled float32
    soft = data * 0.9  # not binary: the dense path
    dense = np.mean(np.sum((rbm.visible_probs(rbm.hidden_probs(soft)) - soft) ** 2, axis=1))
    assert rbm.reconstruction_error(soft) == pytest.approx(dense, rel=1e-12)


def test_float32_scores_in_blocks_as_all_at_once(sources):
    """Rows in blocks (7 at most, 100 at most: not 100, 100, 100 and 1 but four of 76 or fewer;
    all at once) give the float32 error of the dense rows, whichever the block."""
    rbm = train_source_rbms(sources[:1], 300, 8, seed=4)[0]
    target = FireTask(7, 3)
    sample = sample_transitions(target, 301, start="task", horizon=30, seed=2)
    act, cnt = _unit_lists(target.transition_actives(*sample))
    dense = transition_data(target, 301, start="task", horizon=30, seed=2).astype(np.float32)
    p = 0.5 + 0.5 * np.tanh(0.5 * (dense @ rbm.W + rbm.c))
    want = np.mean(np.sum((0.5 + 0.5 * np.tanh(0.5 * (p @ rbm.W.T + rbm.b)) - dense) ** 2, 1))
    errors = [_unit_error32(rbm, act, cnt, 4 * 8 * rows) for rows in (7, 100, 301, 10**6)]
    assert errors == pytest.approx([errors[0]] * 4, rel=1e-12)  # the same sums, in blocks
    assert errors[0] == pytest.approx(want, rel=1e-5)


def test_sources_as_active_units_train_and_score_as_the_dense_rows(sources):
    """The batched path never builds the dense rows: its RBMs and errors are those of
    fit_batched and reconstruction_errors on the dense rows of the same samples."""
    seeds = np.random.SeedSequence(5).generate_state(2 * len(sources))
    dense = np.stack([transition_data(m, 300, start="random", horizon=30, seed=int(seeds[2 * i]))
                      for i, m in enumerate(sources)])  # fmt: skip
    rngs = [np.random.Generator(np.random.SFC64(int(x))) for x in seeds[1::2]]
    want = fit_batched(dense, 8, RBMParams(), rngs)
    got = train_source_rbms(sources, 300, 8, seed=5)
    for a, b in zip(want, got, strict=True):
        np.testing.assert_array_equal(a.W, b.W)
        np.testing.assert_array_equal(a.b, b.b)
        np.testing.assert_array_equal(a.c, b.c)
    target = FireTask(7, 3)
    rows = transition_data(target, 300, start="task", horizon=30, seed=9)
    np.testing.assert_array_equal(
        rbdist_errors(target, got, 300, seed=9), reconstruction_errors(got, rows)
    )


def test_encodings_that_do_not_match_are_refused(sources, rbms):
    three = FireTask(5, 5, n_agents=3)  # one more agent's action: a wider code
    with pytest.raises(InvalidParameterError, match=r"in \[62, 62, 68\] units: expected one"):
        train_source_rbms([*sources[:2], three], 50, 3)
    with pytest.raises(InvalidParameterError, match="samples of 68 units scored by RBMs of 62"):
        rbdist_errors(three, rbms, 50)
    with pytest.raises(InvalidParameterError, match="samples of 61 units scored by RBMs of 62"):
        reconstruction_errors(rbms, np.zeros((4, 61)))


def test_threads_train_the_same_rbms(sources):
    one = train_source_rbms(sources, 300, 8, seed=2, threads=1)
    two = train_source_rbms(sources, 300, 8, seed=2, threads=2)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.W, b.W)
        np.testing.assert_array_equal(a.b, b.b)
        np.testing.assert_array_equal(a.c, b.c)
    with pytest.raises(InvalidParameterError, match="threads"):
        train_source_rbms(sources, 300, 8, threads=0)
    target = FireTask(3, 7)
    np.testing.assert_array_equal(
        rbdist_errors(target, one, 300, threads=1), rbdist_errors(target, one, 300, threads=3)
    )
    with pytest.raises(InvalidParameterError, match="threads"):
        rbdist_errors(target, one, 300, threads=0)


def test_unknown_method_is_refused(sources):
    with pytest.raises(InvalidParameterError, match="unknown RBDist method 'gpu'"):
        train_source_rbms(sources, 100, 2, method="gpu")


# -- RBDist -------------------------------------------------------------------------------------
@pytest.mark.parametrize("index", range(len(SOURCE_KEYS)))
@pytest.mark.parametrize("start", ["task", "random"])
def test_matching_source_has_the_lowest_error(rbms, index, start):
    target = FireTask(*SOURCE_KEYS[index])
    errors = rbdist_errors(target, rbms, N_SAMPLES, start=start, seed=100 + index)
    assert errors.shape == (3,)
    assert np.all(np.isfinite(errors)) and np.all(errors > 0)
    assert int(np.argmin(errors)) == index, errors


def test_train_source_rbms_is_seeded(sources):
    a = train_source_rbms(sources[:2], 300, 5, seed=4)
    b = train_source_rbms(sources[:2], 300, 5, seed=4)
    c = train_source_rbms(sources[:2], 300, 5, seed=5)
    assert len(a) == 2
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.W, y.W)
        np.testing.assert_array_equal(x.b, y.b)
    assert not np.array_equal(a[0].W, c[0].W)
    # each source gets its own stream, not the same one
    assert not np.array_equal(a[0].W, a[1].W)


def test_n_hidden_must_be_positive(sources):
    with pytest.raises(InvalidParameterError, match="n_hidden"):
        train_source_rbms(sources, 100, 0)


# -- PRQL-RBDist --------------------------------------------------------------------------------
@pytest.mark.parametrize("index", range(len(SOURCE_KEYS)))
def test_prql_rbdist_seeds_prql_with_the_argmin(sources, library, rbms, index):
    target = FireTask(*SOURCE_KEYS[index])
    result = prql_rbdist(target, sources, library, 0, rbms=rbms, n_samples=N_SAMPLES, seed=1)
    assert result.chosen == int(np.argmin(result.errors)) == index
    # zero episodes: the returned Q is exactly the prior, i.e. the chosen source's Q
    np.testing.assert_array_equal(result.Q, library[index])
    assert result.Q is result.prql.Q


def test_prql_rbdist_whole_pipeline(sources, library):
    target = FireTask(1, 5)
    result = prql_rbdist(
        target, sources, library, 20, n_hidden=N_HIDDEN, n_samples=N_SAMPLES, seed=7
    )
    assert result.errors.shape == (3,)
    assert result.chosen == int(np.argmin(result.errors))
    assert result.Q.shape == (target.n_states, target.n_joint) == (3125, 36)
    assert result.prql.returns.shape == (20,)
    assert result.prql.W.shape == (4,)  # three past policies and Π_Ω
    assert not np.array_equal(result.Q, library[result.chosen])  # PRQL learned on top of it
    np.testing.assert_array_equal(library[1], -1.0)  # the library is left alone
    again = prql_rbdist(
        target, sources, library, 20, n_hidden=N_HIDDEN, n_samples=N_SAMPLES, seed=7
    )
    np.testing.assert_array_equal(again.errors, result.errors)
    np.testing.assert_array_equal(again.Q, result.Q)
    other = prql_rbdist(
        target, sources, library, 20, n_hidden=N_HIDDEN, n_samples=N_SAMPLES, seed=8
    )
    assert not np.array_equal(other.errors, result.errors)


@pytest.mark.parametrize("method, threads", [("batched", 1), ("batched", 2), ("reference", 1)])
def test_the_pipeline_scores_each_rbm_as_trained_as_rbdist_errors_does(
    sources, library, method, threads
):
    """prql_rbdist scores each RBM in the thread that trained it: the errors of
    rbdist_errors on the RBMs train_source_rbms gives for the same seeds."""
    target = FireTask(6, 2)
    result = prql_rbdist(target, sources, library, 5, n_hidden=6, n_samples=300, seed=11,
                         method=method, threads=threads)  # fmt: skip
    s_rbm, s_target, _ = np.random.SeedSequence(11).generate_state(3)
    rbms = train_source_rbms(sources, 300, 6, seed=int(s_rbm), method=method)
    np.testing.assert_array_equal(
        result.errors, rbdist_errors(target, rbms, 300, seed=int(s_target))
    )
    with pytest.raises(InvalidParameterError, match=r"in \[62, 68\] units: expected one"):
        prql_rbdist(FireTask(5, 5, n_agents=3), sources, library, 5, n_samples=50)


@pytest.mark.parametrize("last_error, chosen, runs", [(0.5, 1, 1), (0.05, 3, 2), (0.1, 1, 1)])
def test_the_early_prql_is_kept_only_when_the_last_rbm_does_not_win(
    sources, library, last_error, chosen, runs
):
    """Once all but one RBM are scored, PRQL seeded with the best so far starts; the last one's
    error decides whether it is kept (a tie goes to the lower index, as np.argmin) or PRQL runs
    again with the winner — either way the result of PRQL seeded with the winner."""
    target, lib = FireTask(6, 2), np.concatenate([library, library[:1] - 7.0])
    calls: list[int] = []

    def seeded(i: int):
        calls.append(i)
        return prql(target, lib, 10, prior=lib[i], seed=5)

    errors = np.array([0.3, 0.1, 0.2, np.nan])
    early = _EarlyPRQL(errors, seeded)
    for i in (2, 0, 1):
        early.scored(i)
    errors[3] = last_error
    assert int(np.argmin(errors)) == chosen
    got, want = early.result(chosen), prql(target, lib, 10, prior=lib[chosen], seed=5)
    np.testing.assert_array_equal(got.Q, want.Q)
    np.testing.assert_array_equal(got.returns, want.returns)
    assert calls[0] == 1 and len(calls) == runs and calls[-1] == chosen


def test_prql_rbdist_with_given_rbms_is_seeded(sources, library, rbms):
    target = FireTask(3, 3)
    a = prql_rbdist(target, sources, library, 10, rbms=rbms, n_samples=500, seed=2)
    b = prql_rbdist(target, sources, library, 10, rbms=rbms, n_samples=500, seed=2)
    c = prql_rbdist(target, sources, library, 10, rbms=rbms, n_samples=500, seed=3)
    np.testing.assert_array_equal(a.errors, b.errors)
    np.testing.assert_array_equal(a.Q, b.Q)
    assert not np.array_equal(a.errors, c.errors)


def test_prql_rbdist_on_the_sources_trajectories(sources, library):
    target = FireTask(1, 5)
    kw = dict(n_hidden=5, n_samples=300, seed=2, source_samples="trajectories")
    a = prql_rbdist(target, sources, library, 5, **kw)
    b = prql_rbdist(target, sources, library, 5, **kw)
    c = prql_rbdist(target, sources, library, 5, **{**kw, "source_samples": "random"})
    assert a.chosen == int(np.argmin(a.errors))
    np.testing.assert_array_equal(a.errors, b.errors)
    assert not np.array_equal(a.errors, c.errors)


def test_one_q_per_source_is_required(sources, library):
    with pytest.raises(InvalidParameterError, match="one Q per source"):
        prql_rbdist(sources[0], sources, library[:2], 5, n_samples=100, n_hidden=2)


def test_a_qlibrary_in_place_of_its_q_is_refused_before_any_training(sources, library):
    from perturb_robot.learning import adapt
    from perturb_robot.learning.library import QLibrary

    lib = QLibrary("fire", sources, library)
    for run in (
        lambda: prql_rbdist(sources[0], sources, lib, 5, n_samples=100, n_hidden=2),
        lambda: prql(sources[0], lib, 5),
        lambda: adapt(sources[0], lib, 5),
    ):
        with pytest.raises(InvalidParameterError, match=r"library is a QLibrary: pass its \.Q"):
            run()
    with pytest.raises(InvalidParameterError, match=r"library has shape \(3, 2\)"):
        prql_rbdist(sources[0], sources, np.zeros((3, 2)), 5, n_samples=100, n_hidden=2)


def test_a_minibatch_larger_than_the_samples_is_one_minibatch_of_them_all(sources):
    """The same RBM as a batch of exactly the samples, its work space sized by them."""
    n = 60
    whole = train_source_rbms(sources[:1], n, 5, rbm=RBMParams(batch_size=n), seed=2)[0]
    huge = train_source_rbms(sources[:1], n, 5, rbm=RBMParams(batch_size=10**12), seed=2)[0]
    for a, b in zip((whole.W, whole.b, whole.c), (huge.W, huge.b, huge.c), strict=True):
        np.testing.assert_array_equal(a, b)
