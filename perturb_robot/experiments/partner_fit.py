"""``perturb-robot fit-partner``: a participant model from session logs (beyond the paper).

Every step a partner decided is one decision of :mod:`perturb_robot.team.fitted`'s model: how it
opened (suggest or update, and the joint action in mind), what it chose after the robot's update,
and how it answered a robot suggestion — each counted by the rank of its action under the robot's
joint values the step logged (``q_values["joint"]``). Steps the partner did not decide (Fig. 9
line 4 returned the robot's suggestion, a timeout) and steps of older logs without those values
are skipped and counted. An update names only a_h, not the a_r the partner had in mind: the pair
counts are fitted by EM over a_r. Logs are read with :func:`~perturb_robot.team.log.read_logs`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from perturb_robot.domains.fire import FireTask, encode_fire
from perturb_robot.errors import InvalidParameterError, LogFileError, PerturbRobotError
from perturb_robot.team.fitted import FittedModel, ranks, shapes, smoothed
from perturb_robot.team.log import read_logs
from perturb_robot.vocabulary import N_FIRES

#: EM over the a_r an update leaves unsaid: at most this many iterations, to this tolerance.
EM_ITERATIONS = 200
EM_TOLERANCE = 1e-10
SKIPS = ("robot", "timed_out", "no_values", "infeasible")


def _zeros(n: int) -> dict[str, list[np.ndarray]]:
    return {k: [np.zeros(x) for x in v] for k, v in shapes(n).items()}


def _pair_ranks(q: np.ndarray, feas: list[int]) -> np.ndarray:
    """Ranks of the feasible pairs (a_h-major), as :class:`FittedPartner` ranks them."""
    return ranks(np.array([q[h, r] for h in feas for r in feas]))


class _Counter:
    """The decisions of one log's steps, counted."""

    def __init__(self, n: int = 6) -> None:
        self.n = n
        self.c = _zeros(n)
        self.updates: list[tuple[int, np.ndarray]] = []  # (m, ranks of the pairs with that a_h)
        self.skipped = dict.fromkeys(SKIPS, 0)
        self.task = FireTask(0, 0)  # feasibility does not depend on wind or dryness

    def step(self, rec: Mapping[str, Any], where: str) -> None:
        if rec["decided_by"] != "partner":
            self.skipped["timed_out" if rec["timed_out"] else "robot"] += 1
            return
        joint = rec["q_values"].get("joint")
        n = self.n
        if not isinstance(joint, list) or len(joint) != n * n:
            self.skipped["no_values"] += 1
            return
        if not all(isinstance(x, int | float) for x in joint):
            raise LogFileError(f"{where}: q_values['joint'] must be {n * n} numbers")
        q = np.asarray(joint, dtype=float).reshape(n, n)
        if len(rec["state"]) != N_FIRES:
            raise LogFileError(f"{where}: state {rec['state']!r} is not {N_FIRES} intensities")
        try:
            feas = self.task.feasible_actions(encode_fire(rec["state"]))
        except PerturbRobotError as exc:
            msg = f"{where}: state {rec['state']!r} is not a fire state ({exc})"
            raise LogFileError(msg) from None
        m = len(feas)
        msgs = rec["messages"]
        first = msgs[0] if msgs else {}
        a_h = rec["joint_action"][0]
        if rec["initiator"] == "human" and first.get("sender") == "human":
            a_h, a_r = first.get("human_action"), first.get("robot_action")
            suggest = first["type"] == "suggest"
            if a_h not in feas or (suggest and a_r not in feas):
                self.skipped["infeasible"] += 1
                return
            self.c["open_suggest"][m - 1][int(suggest)] += 1
            pr = _pair_ranks(q, feas)
            row = feas.index(a_h) * m
            if suggest:
                self.c["open_pair"][m - 1][pr[row + feas.index(first["robot_action"])]] += 1
            else:
                self.updates.append((m, pr[row : row + m]))
            return
        if first.get("sender") != "robot" or len(msgs) < (2 if first["type"] == "suggest" else 1):
            raise LogFileError(f"{where}: a partner's decision with messages {msgs!r}")
        a_r = first.get("robot_action")
        if first["type"] == "suggest":  # the partner answered the robot's suggestion
            answer = msgs[1]
            sugg_h = first.get("human_action")
            if sugg_h not in feas or a_r not in feas:
                self.skipped["infeasible"] += 1
                return
            k = ranks(q[feas, a_r])[feas.index(sugg_h)]
            self.c["accept"][k][int(answer["type"] == "accept")] += 1
            if answer["type"] != "reject" or answer.get("human_action") not in feas:
                return
            a_h = answer["human_action"]  # its own pick against a*_r
        if a_h not in feas or a_r not in feas:
            self.skipped["infeasible"] += 1
            return
        self.c["choose"][m - 1][ranks(q[feas, a_r])[feas.index(a_h)]] += 1

    def add(self, other: _Counter) -> None:
        for k, rows in other.c.items():
            for mine, theirs in zip(self.c[k], rows, strict=True):
                mine += theirs
        self.updates += other.updates
        for k, v in other.skipped.items():
            self.skipped[k] += v


def _em_pairs(suggested: list[np.ndarray], updates, prior: float) -> list[np.ndarray]:
    """The pair-rank counts with each update's unsaid a_r filled in by EM: the counts of the
    suggestions plus each update spread over its pairs by the current smoothed P(rank)."""
    counts = [c.copy() for c in suggested]
    for _ in range(EM_ITERATIONS):
        theta = [smoothed(c, prior) for c in counts]
        new = [c.copy() for c in suggested]
        for m, pr in updates:
            w = theta[m - 1][pr]
            new[m - 1][pr] += w / w.sum()
        change = max(float(np.abs(a - b).max()) for a, b in zip(new, counts, strict=True))
        counts = new
        if change < EM_TOLERANCE:
            break
    return counts


def fit_partner(paths: Iterable[str | os.PathLike], *, prior: float = 1.0) -> dict:
    """Fit a partner model to the logs at ``paths``; returns the model file's JSON object (the
    model, and under ``fit`` what it was fitted on)."""
    if isinstance(prior, bool) or not (
        isinstance(prior, int | float) and math.isfinite(prior) and prior > 0
    ):
        raise InvalidParameterError(f"prior={prior!r}: expected a number > 0")
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise InvalidParameterError("no logs to fit: give one or more <id>.jsonl files or folders")
    logs = read_logs(paths)
    total = _Counter()
    per: dict[str, int] = {}
    for pid, records in logs.items():
        one = _Counter()
        for rec in records:
            if rec["kind"] == "step":
                one.step(rec, f"participant {pid!r}, line {rec['seq'] + 1}")
        per[pid] = int(sum(c.sum() for k in ("open_suggest", "choose", "accept") for c in one.c[k]))
        total.add(one)
    pairs = _em_pairs(total.c["open_pair"], total.updates, prior)
    counts = {k: [[float(x) for x in r] for r in v] for k, v in total.c.items()}
    counts["open_pair"] = [[float(x) for x in r] for r in pairs]
    model = FittedModel(total.n, float(prior), counts)
    decided = model.totals()
    if decided["choose"] + decided["open_suggest"] + decided["accept"] == 0:
        raise LogFileError(
            f"the {len(paths)} log(s) hold no partner decision with the robot's joint values "
            f"(skipped: {total.skipped}): logs written before perturb-robot logged "
            "q_values['joint'] cannot be fitted"
        )
    return {
        **model.to_dict(),
        "fit": {
            "logs": paths,
            "participants": sorted(logs),
            "decisions_per_participant": per,
            "decisions": decided,
            "updates_em": len(total.updates),
            "skipped": total.skipped,
        },
    }


def format_fit(doc: dict) -> str:
    """A short account of a fitted model: what it was fitted on, and its choice probabilities."""
    from perturb_robot.team.fitted import model_from_dict

    model = model_from_dict(doc)
    fit = doc.get("fit", {})
    d = model.totals()
    lines = [
        f"fitted partner: {len(fit.get('participants', []))} participant(s), "
        f"{d['open_suggest']:g} openings ({fit.get('updates_em', 0)} updates by EM), "
        f"{d['choose']:g} choices, {d['accept']:g} answers to robot suggestions; "
        f"skipped {fit.get('skipped', {})}",
        "P(rank of a_h by the robot's Q(s, ., a_r)) after the robot's update, per feasible count:",
    ]
    for m in range(1, model.n_actions + 1):
        n = sum(model.counts["choose"][m - 1])
        if n:
            p = " ".join(f"{x:.2f}" for x in model.probs("choose", m - 1))
            su = model.probs("open_suggest", m - 1)[1]
            lines.append(f"  m={m}: {p}  (n={n:g}; P(suggest | opens)={su:.2f})")
    return "\n".join(lines)


def fit_summary(doc: dict, out: str | os.PathLike | None = None) -> dict:
    """The fit's account for ``--json``: what it was fitted on and the smoothed probabilities of
    each decision (rows with data), keyed by the number of feasible actions m (accept: rank k)."""
    from perturb_robot.team.fitted import model_from_dict

    model = model_from_dict(doc)
    probs: dict[str, dict[str, list[float]]] = {}
    for name, rows in model.counts.items():
        probs[name] = {
            str(i + 1 if name != "accept" else i): [float(x) for x in model.probs(name, i)]
            for i, r in enumerate(rows)
            if sum(r)
        }
    return {"model": None if out is None else os.fspath(out), "prior": model.prior,
            **doc.get("fit", {}), "probabilities": probs}  # fmt: skip
