"""A partner fitted to logs (issue 9 item 9): the round trip from a synthetic semi-rational study
to a fitted partner that chooses as the semi-rational rule does on held-out states, the model
file's validation, the compiled rule against the Python one, and the fit-partner command."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _exchange_counts import compiled_joint_counts

from perturb_robot.cli import main
from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.experiments.partner_fit import fit_partner, fit_summary
from perturb_robot.experiments.study import run_study
from perturb_robot.team.colearning import CoLearningConfig, offline_base
from perturb_robot.team.exchange import communicate
from perturb_robot.team.fitted import (
    FittedModel,
    FittedModelError,
    FittedPartner,
    load_model,
    model_from_dict,
    shapes,
)
from perturb_robot.team.partners import SemiRationalPartner, Turn, make_partner
from perturb_robot.team.protocol import FixedThresholds, ProtocolOptions, joint_values
from perturb_robot.team.session import SimulatedIO, run_session

CFG_KW = {"offline_episodes": 2000, "round_episodes": 500, "decision_episodes": 20}
N = 6


class RecordingSemiRational(SemiRationalPartner):
    """The semi-rational rule, recording every turn it decides with its exact distribution."""

    def __init__(self) -> None:
        super().__init__()
        self.choices: list[tuple[Turn, int, list[int]]] = []
        self.openings: list[tuple[Turn, list[tuple[int, int]]]] = []

    def choose(self, turn, robot_action):
        turn = replace(turn, q=turn.q.copy())  # a view of the robot's Q, which learns after
        self.choices.append((turn, robot_action, self.candidates(turn, robot_action)))
        return super().choose(turn, robot_action)

    def initiate(self, turn):
        turn = replace(turn, q=turn.q.copy())
        pairs = [(h, r) for h in turn.feasible_h for r in turn.feasible_r]
        vals = np.array([turn.q[h, r] for h, r in pairs])
        top = np.argsort(-vals, kind="stable")[: self.top]
        self.openings.append((turn, [pairs[i] for i in top]))
        return super().initiate(turn)


@pytest.fixture(scope="module")
def study_logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit-study")
    return run_study(out, participants=4, cfg_kw=CFG_KW, seed=3, jobs=1)


@pytest.fixture(scope="module")
def fitted(study_logs, tmp_path_factory):
    doc = fit_partner(study_logs)
    path = tmp_path_factory.mktemp("model") / "P.json"
    path.write_text(json.dumps(doc))
    return doc, path


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """Sessions of new participants (other seeds, another offline base): their states and the
    robot's values there are not in the fitted logs."""
    out = tmp_path_factory.mktemp("held-out")
    partner = RecordingSemiRational()
    base = offline_base(CFG_KW["offline_episodes"], seed=99)
    for i, condition in enumerate(("perturbation-adapt", "procedural-q")):
        cfg = CoLearningConfig(condition=condition, **CFG_KW)
        run_session(f"H{i}", condition, SimulatedIO(partner, seed=100 + i), out / f"H{i}.jsonl",
                    cfg=cfg, seed=100 + i, base=base)  # fmt: skip
    return partner


def _tv(p: dict, q: dict) -> float:
    return 0.5 * sum(abs(p.get(k, 0.0) - q.get(k, 0.0)) for k in set(p) | set(q))


def test_round_trip_the_fitted_partner_chooses_as_the_semi_rational_rule(fitted, held_out):
    """Issue 9: logs of a semi-rational study -> fit -> within TV 0.1 on held-out states, both
    for the choice after the robot's update and for the a_h the partner opens with."""
    doc, _ = fitted
    fp = FittedPartner(model_from_dict(doc))
    assert doc["fit"]["decisions"]["choose"] > 300
    tv_choose = []
    for turn, a_r, cands in held_out.choices:
        hs, p = fp.choice_probs(turn, a_r)
        tv_choose.append(_tv(dict(zip(hs, p, strict=True)), {h: 1 / len(cands) for h in cands}))
    tv_open = []
    for turn, top in held_out.openings:
        pairs, p = fp.pair_probs(turn)
        mine, rule = Counter(), Counter()
        for (h, _r), x in zip(pairs, p, strict=True):
            mine[h] += x
        for h, _r in top:
            rule[h] += 1 / len(top)
        tv_open.append(_tv(mine, rule))
    assert len(tv_choose) > 50 and len(tv_open) > 50
    assert np.mean(tv_choose) < 0.1, np.mean(tv_choose)
    assert np.mean(tv_open) < 0.1, np.mean(tv_open)
    # the rule never goes below the top three: the fitted ranks 4+ hold only the smoothing
    for m in (4, 5):
        assert model_from_dict(doc).probs("choose", m - 1)[3:].sum() < 0.05


def test_a_uniform_partner_is_far_from_the_rule_on_the_same_states(held_out):
    """The measure can fail: the random partner's choices are not the semi-rational rule's."""
    tvs = []
    for turn, _a_r, cands in held_out.choices:
        hs = list(turn.feasible_h)
        if len(hs) > 3:
            tvs.append(_tv({h: 1 / len(hs) for h in hs}, {h: 1 / len(cands) for h in cands}))
    assert np.mean(tvs) > 0.2


def test_the_fit_reads_every_partner_decision_of_the_logs(fitted, study_logs):
    doc, _ = fitted
    fit = doc["fit"]
    assert sorted(fit["participants"]) == sorted(Path(p).stem for p in study_logs)
    d = fit["decisions"]
    assert d["open_suggest"] == pytest.approx(d["open_pair"])  # every opening has a pair
    assert fit["updates_em"] < d["open_suggest"]
    assert d["accept"] == 0  # Fig. 9 line 4 returns the robot's suggestions to a simulation
    summary = fit_summary(doc, "P.json")
    assert summary["model"] == "P.json" and "choose" in summary["probabilities"]
    assert sum(fit["decisions_per_participant"].values()) == d["open_suggest"] + d["choose"]


def test_answers_to_robot_suggestions_are_fitted(tmp_path):
    """With line 4 answered, a rational partner accepts a suggested a*_h that is the best given
    a*_r (rank 0, ties aside) and rejects the others."""
    cfg = CoLearningConfig(condition="procedural-q", protocol=ProtocolOptions(line4="answered"),
                           **CFG_KW)  # fmt: skip
    path = tmp_path / "R1.jsonl"
    th = {"eps_sugg": 0.0, "eps_acc": 5.0}  # the robot suggests every time it opens
    run_session("R1", "procedural-q", SimulatedIO(make_partner("rational"), seed=1), path,
                cfg=cfg, seed=1, practice=False, thresholds=th)  # fmt: skip
    doc = fit_partner([path])
    model = model_from_dict(doc)
    assert doc["fit"]["decisions"]["accept"] > 0
    answers = np.array(model.counts["accept"])  # [rejections, acceptances] per rank
    assert answers[0, 1] > 0 and answers[0, 1] >= 0.9 * answers[:, 1].sum()
    assert answers[0, 0] <= 0.1 * answers[:, 0].sum()
    assert model.probs("accept", 0)[1] > 0.8


def _model(seed: int = 0) -> FittedModel:
    rng = np.random.default_rng(seed)
    counts = {k: [rng.integers(0, 9, n).astype(float).tolist() for n in v]
              for k, v in shapes(N).items()}  # fmt: skip
    return FittedModel(N, 1.0, counts)


def test_model_file_validation(tmp_path):
    good = _model().to_dict()
    path = tmp_path / "P.json"
    path.write_text(json.dumps(good))
    model, digest = load_model(path)
    assert model == _model() and len(digest) == 64
    bad = {
        "missing.json": None,
        "text.json": "not json",
        "list.json": json.dumps([1]),
        "schema.json": json.dumps({**good, "schema": "x"}),
        "version.json": json.dumps({**good, "version": 2}),
        "field.json": json.dumps({k: v for k, v in good.items() if k != "prior"}),
        "prior.json": json.dumps({**good, "prior": 0}),
        "rows.json": json.dumps({**good, "counts": {**good["counts"], "choose": [[1.0]]}}),
        "neg.json": json.dumps({**good, "counts": {**good["counts"],
                                "accept": [[-1.0, 0.0], *good["counts"]["accept"][1:]]}}),
    }  # fmt: skip
    for name, text in bad.items():
        p = tmp_path / name
        if text is not None:
            p.write_text(text)
        with pytest.raises(FittedModelError) as err:
            load_model(p)
        assert "\n" not in str(err.value) and name in str(err.value)


def test_make_partner_builds_a_fitted_partner(tmp_path):
    path = tmp_path / "P.json"
    path.write_text(json.dumps(_model().to_dict()))
    p = make_partner(f"fitted:{path}")
    assert isinstance(p, FittedPartner) and p.describe()["model"] == str(path)
    with pytest.raises(InvalidParameterError, match="takes no options"):
        make_partner(f"fitted:{path}", p_suggest=0.5)
    with pytest.raises(InvalidParameterError, match="fitted:PATH"):
        make_partner("clairvoyant")
    with pytest.raises(FittedModelError, match="no such file"):
        make_partner(f"fitted:{tmp_path / 'none.json'}")


@pytest.mark.parametrize("opens", ["robot", "human"])
def test_the_compiled_fitted_partner_has_the_python_distribution(opens):
    task = FireTask(5, 5)
    rng = np.random.default_rng(2)
    Q = rng.normal(-100, 20, (task.n_states, N * N))
    Qr, C = np.zeros((task.n_states, N)), np.zeros((task.n_states, N, N))
    partner = FittedPartner(_model(4))
    opts = ProtocolOptions(local_value="max", line4="answered")
    th = FixedThresholds(0.0, 5.0)
    s = int(task.initial_states()[0])
    q, f = joint_values(Q, s, N), task.feasible_actions(s)
    qr = q[f].max(axis=0)
    n = 6000
    gen = np.random.default_rng(11)
    py = Counter()
    for _ in range(n):
        ex = communicate(opens, q, qr, partner, Turn(s, q, f, f, gen), th, options=opts)
        py[ex.human_action * N + ex.robot_action] += 1
    kc = compiled_joint_counts(task, s, Q, Qr, C, N, partner, 0.0, 5.0, opts, opens, n)
    tv = 0.5 * sum(abs(py[k] - kc[k]) for k in set(py) | set(kc)) / n
    assert tv < 0.05, (tv, py.most_common(5), kc.most_common(5))


def test_old_logs_without_joint_values_are_refused(tmp_path, study_logs):
    lines = Path(study_logs[0]).read_text().splitlines()
    out = []
    for line in lines:
        rec = json.loads(line)
        if rec["kind"] == "step":
            rec["q_values"].pop("joint")
        out.append(json.dumps(rec))
    old = tmp_path / "OLD1.jsonl"
    old.write_text("\n".join(out) + "\n")
    with pytest.raises(LogFileError, match="q_values\\['joint'\\]"):
        fit_partner([old])


def test_fit_partner_command(tmp_path, study_logs, capsys):
    folder = Path(study_logs[0]).parent
    out, summary = tmp_path / "P.json", tmp_path / "fit.json"
    assert main(["fit-partner", str(folder), "--out", str(out), "--json", str(summary)]) == 0
    assert "use it as --partner fitted:" in capsys.readouterr().out
    load_model(out)
    assert json.loads(summary.read_text())["model"] == str(out)
    log = Path(study_logs[0])
    before = log.read_bytes()
    for argv in (
        ["fit-partner", str(log), "--out", str(log)],  # an input
        ["fit-partner", str(study_logs[1]), "--out", str(log)],  # a participant's log
        ["fit-partner", str(log), "--out", str(tmp_path / "Q.json"), "--prior", "0"],
        ["study", "--partner", "fitted:" + str(tmp_path / "none.json")],
        ["sweep-comm", "--partner", "clairvoyant"],
        ["session", "--participant", "X", "--condition", "procedural-q", "--partner",
         f"fitted:{log}"],  # a log is not a model
    ):  # fmt: skip
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
    assert log.read_bytes() == before


def test_a_session_with_the_fitted_partner(tmp_path, fitted, capsys):
    _, model = fitted
    argv = ["session", "--participant", "F1", "--condition", "procedural-q", "--partner",
            f"fitted:{model}", "--log-dir", str(tmp_path), "--no-practice", "--offline-episodes",
            "2000", "--round-episodes", "500", "--decision-episodes", "20"]  # fmt: skip
    assert main(argv) == 0
    header = json.loads((tmp_path / "F1.jsonl").read_text().splitlines()[0])
    assert header["config"]["partner"]["type"] == "fitted"
    assert header["config"]["partner"]["model"] == str(model)
