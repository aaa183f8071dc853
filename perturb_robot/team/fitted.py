"""A partner fitted to people (beyond the paper): the decisions a participant's logs show,
counted by the rank of the chosen action under the robot's joint values, smoothed.

§6.2.1's simulated partners choose by the robot's value function ``Q(s, a_h, a_r)`` (rational:
the best; semi-rational: one of the top three; noisy: a softmax). A fitted partner keeps that
reading but learns *how far down the ranking* a person goes, per decision and per number of
feasible actions ``m`` (1..6: the burning fires and WAIT), as Dirichlet counts smoothed in two
levels (:meth:`FittedModel.probs`): a row's counts N toward the counts of all rows pooled by rank,
``(N + κ·p̄) / (ΣN + κ)``, and the pooled ones toward uniform, ``p̄ = (N̄ + κ/K) / (ΣN̄ + κ)``
(the smoothing of :func:`~perturb_robot.team.protocol.belief_matrix`):

- ``open_suggest[m]``: [updates, suggestions] when the partner opens the step;
- ``open_pair[m]``: the rank of the joint action ⟨a_h, a_r⟩ it has in mind among the m² feasible
  pairs (a suggestion names it; an update names only a_h, fitted by EM over a_r);
- ``choose[m]``: the rank of a_h among the feasible a_h by ``Q(s, ·, a_r)`` after the robot's
  update a_r (and the own action named in a rejection);
- ``accept[k]``: [rejections, acceptances] of a robot suggestion whose a*_h has rank k given a*_r.

Ties rank in index order, as the simulated partners break them. The model file
(:data:`FITTED_SCHEMA`, written by ``perturb-robot fit-partner``) holds the counts and κ; it is
validated on load (:func:`load_model`), every error one line. ``make_partner("fitted:P.json")``
builds a :class:`FittedPartner`. What the model can and cannot represent: docs/readings.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.partners import SimulatedPartner, Turn
from perturb_robot.team.protocol import Message
from perturb_robot.vocabulary import FITTED_PREFIX as FITTED_PREFIX

#: The model file's ``schema`` and ``version``.
FITTED_SCHEMA = "perturb-robot/fitted-partner"
FITTED_VERSION = 1
#: The decisions, in the file's ``counts``.
DECISIONS = ("open_suggest", "open_pair", "choose", "accept")


class FittedModelError(InvalidParameterError):
    """A fitted-partner file that cannot be read or is not a valid model (one line)."""


def ranks(vals: np.ndarray) -> np.ndarray:
    """The rank of each value, 0 the largest; ties in index order (stable, as ``_top``)."""
    order = np.argsort(-np.asarray(vals, dtype=float), kind="stable")
    out = np.empty(len(order), dtype=np.int64)
    out[order] = np.arange(len(order))
    return out


def smoothed(counts, prior: float) -> np.ndarray:
    """Dirichlet-smoothed probabilities: ``(N + κ/K) / (ΣN + κ)`` over the K entries."""
    c = np.asarray(counts, dtype=float)
    return (c + prior / len(c)) / (c.sum() + prior)


def shapes(n_actions: int) -> dict[str, list[int]]:
    """The length of each row of each decision's counts (row m−1: m feasible actions)."""
    ms = range(1, n_actions + 1)
    return {
        "open_suggest": [2] * n_actions,
        "open_pair": [m * m for m in ms],
        "choose": list(ms),
        "accept": [2] * n_actions,
    }


@dataclass(frozen=True)
class FittedModel:
    """The counts of each decision (see the module docstring) and the pseudo-count κ."""

    n_actions: int
    prior: float
    counts: dict[str, list[list[float]]]

    def __post_init__(self) -> None:
        n = self.n_actions
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise FittedModelError(f"n_actions={n!r}: expected an int >= 1")
        p = self.prior
        if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p) or p <= 0:
            raise FittedModelError(f"prior={p!r}: expected a number > 0")
        if not isinstance(self.counts, dict) or set(self.counts) != set(DECISIONS):
            got = sorted(self.counts) if isinstance(self.counts, dict) else self.counts
            raise FittedModelError(f"counts has {got!r}: expected the decisions {list(DECISIONS)}")
        for name, lengths in shapes(n).items():
            rows = self.counts[name]
            if not isinstance(rows, list) or [len(r) if isinstance(r, list) else None
                                              for r in rows] != lengths:  # fmt: skip
                raise FittedModelError(
                    f"counts[{name!r}] is not {len(lengths)} rows of lengths {lengths}"
                )
            for r in rows:
                for x in r:
                    ok = isinstance(x, int | float) and not isinstance(x, bool)
                    if not ok or not math.isfinite(x) or x < 0:
                        raise FittedModelError(
                            f"counts[{name!r}] holds {x!r}: expected counts (numbers >= 0)"
                        )

    def pooled(self, decision: str, size: int) -> np.ndarray:
        """The first ``size`` entries of ``decision``'s counts summed over its rows, smoothed:
        where a row's own counts are few, its probabilities lean on these."""
        rows = self.counts[decision]
        return smoothed([sum(r[k] for r in rows if len(r) > k) for k in range(size)], self.prior)

    def probs(self, decision: str, row: int) -> np.ndarray:
        """Smoothed probabilities of ``decision``'s row (m − 1, or the rank k for ``accept``):
        ``(N + κ·p̄) / (ΣN + κ)`` with p̄ the :meth:`pooled` probabilities of all rows."""
        c = np.asarray(self.counts[decision][row], dtype=float)
        return (c + self.prior * self.pooled(decision, len(c))) / (c.sum() + self.prior)

    def totals(self) -> dict[str, float]:
        """How many decisions of each kind the counts hold."""
        return {k: float(sum(map(sum, self.counts[k]))) for k in DECISIONS}

    def to_dict(self) -> dict:
        return {"schema": FITTED_SCHEMA, "version": FITTED_VERSION, "n_actions": self.n_actions,
                "prior": self.prior, "counts": self.counts}  # fmt: skip


def model_from_dict(doc, where: str = "the model") -> FittedModel:
    """A :class:`FittedModel` from its JSON object, every field checked."""
    if not isinstance(doc, dict):
        raise FittedModelError(f"{where}: expected a JSON object, got {type(doc).__name__}")
    if doc.get("schema") != FITTED_SCHEMA:
        raise FittedModelError(
            f"{where}: 'schema' is {doc.get('schema')!r}: expected {FITTED_SCHEMA!r} (a file "
            "written by perturb-robot fit-partner)"
        )
    if doc.get("version") != FITTED_VERSION:
        raise FittedModelError(
            f"{where}: version {doc.get('version')!r}: this perturb-robot reads version "
            f"{FITTED_VERSION}"
        )
    missing = [k for k in ("n_actions", "prior", "counts") if k not in doc]
    if missing:
        raise FittedModelError(f"{where}: missing field(s) {', '.join(missing)}")
    try:
        return FittedModel(doc["n_actions"], doc["prior"], doc["counts"])
    except FittedModelError as exc:
        raise FittedModelError(f"{where}: {exc}") from None


def load_model(path: str | os.PathLike) -> tuple[FittedModel, str]:
    """Read and validate a model file; returns it with the file's sha256."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise FittedModelError(f"fitted partner {str(p)!r}: no such file") from None
    except OSError as exc:
        raise FittedModelError(f"fitted partner {str(p)!r}: cannot read it ({exc})") from None
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise FittedModelError(f"fitted partner {str(p)!r}: not JSON ({exc})") from None
    return model_from_dict(doc, f"fitted partner {str(p)!r}"), hashlib.sha256(data).hexdigest()


class FittedPartner(SimulatedPartner):
    """A simulated partner whose choices follow a :class:`FittedModel`, by the ranks of the
    robot's joint values it is shown (``turn.q``)."""

    kind = "fitted"

    def __init__(self, model: FittedModel, *, source: str | None = None, digest: str = ""):
        opened = np.array(model.counts["open_suggest"], dtype=float).sum(axis=0)
        super().__init__(float(smoothed(opened, model.prior)[1]))
        self.model, self.source, self.digest = model, source, digest

    def _check(self, turn: Turn) -> int:
        m = len(turn.feasible_h)
        n = self.model.n_actions
        if turn.q.shape != (n, n) or not 1 <= m <= n or len(turn.feasible_r) != m:
            raise InvalidParameterError(
                f"the fitted partner was fitted on {self.model.n_actions} actions; this task "
                f"has values of shape {turn.q.shape} and {m} and {len(turn.feasible_r)} feasible "
                "actions (expected the same number for both)"
            )
        return m

    def choice_probs(self, turn: Turn, a_r: int) -> tuple[list[int], np.ndarray]:
        """P(a_h | s, a_r) over the feasible a_h (in ``turn.feasible_h`` order)."""
        m = self._check(turn)
        hs = [int(h) for h in turn.feasible_h]
        return hs, self.model.probs("choose", m - 1)[ranks(turn.q[hs, a_r])]

    def pair_probs(self, turn: Turn) -> tuple[list[tuple[int, int]], np.ndarray]:
        """P(⟨a_h, a_r⟩ | s) when opening, over the feasible pairs (a_h-major order)."""
        m = self._check(turn)
        pairs = [(int(h), int(r)) for h in turn.feasible_h for r in turn.feasible_r]
        vals = np.array([turn.q[h, r] for h, r in pairs])
        return pairs, self.model.probs("open_pair", m - 1)[ranks(vals)]

    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        hs, p = self.choice_probs(turn, a_r)
        return [h for h, x in zip(hs, p, strict=True) if x > 0]

    def pick(self, turn: Turn, a_r: int) -> int:
        hs, p = self.choice_probs(turn, a_r)
        return hs[int(turn.rng.choice(len(hs), p=p))]

    def pick_pair(self, turn: Turn) -> tuple[int, int]:
        pairs, p = self.pair_probs(turn)
        return pairs[int(turn.rng.choice(len(pairs), p=p))]

    def _pick_index(self, vals, rng):
        m = math.isqrt(len(vals))
        p = self.model.probs("open_pair", m - 1)[ranks(vals)]
        return int(rng.choice(len(vals), p=p))

    def initiate(self, turn: Turn) -> Message | None:
        a_h, a_r = self.pick_pair(turn)
        m = len(turn.feasible_h)
        if turn.rng.random() < self.model.probs("open_suggest", m - 1)[1]:
            return Message("human", "suggest", a_h, a_r)
        return Message("human", "update", a_h, None)

    def accept_probability(self, turn: Turn, a_h: int, a_r: int) -> float:
        """P(accept) of the robot's suggestion ⟨a_h, a_r⟩ (by the rank of a_h given a_r)."""
        hs, _ = self.choice_probs(turn, a_r)
        if a_h not in hs:
            return 0.0
        k = int(ranks(turn.q[hs, a_r])[hs.index(a_h)])
        return float(self.model.probs("accept", k)[1])

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        """Accept with the fitted probability, else reject naming a pick other than a*_h."""
        a_h, a_r = suggestion.human_action, suggestion.robot_action
        assert a_h is not None and a_r is not None  # a suggestion names both actions
        hs, p = self.choice_probs(turn, a_r)
        others = [i for i, h in enumerate(hs) if h != a_h]
        if not others or turn.rng.random() < self.accept_probability(turn, a_h, a_r):
            return Message("human", "accept", a_h, a_r)
        q = p[others] / p[others].sum()
        return Message("human", "reject", hs[others[int(turn.rng.choice(len(others), p=q))]])

    def tables(self) -> np.ndarray:
        """The smoothed probabilities as one flat vector for the compiled exchange
        (:func:`~perturb_robot.team.compiled.partner_vector`): P(suggest | m) for m = 1..n, then
        the choose and the open-pair rank probabilities, row m − 1 padded to n and n² entries,
        then P(accept | k) for k = 0..n − 1."""
        n, mo = self.model.n_actions, self.model
        choose, pair = np.zeros((n, n)), np.zeros((n, n * n))
        for i in range(n):
            choose[i, : i + 1] = mo.probs("choose", i)
            pair[i, : (i + 1) ** 2] = mo.probs("open_pair", i)
        sugg = [mo.probs("open_suggest", i)[1] for i in range(n)]
        acc = [mo.probs("accept", k)[1] for k in range(n)]
        return np.concatenate([sugg, choose.ravel(), pair.ravel(), acc])

    def describe(self) -> dict:
        return {"type": self.kind, "model": self.source, "sha256": self.digest,
                "decisions": self.model.totals(), "prior": self.model.prior}  # fmt: skip


def load_partner(path: str | os.PathLike) -> FittedPartner:
    """The fitted partner of a model file (see :func:`load_model`)."""
    model, digest = load_model(path)
    return FittedPartner(model, source=str(path), digest=digest)
