"""The human-subject study (§7–8) with synthetic participants: every condition, N participants
each, the same session engine and logs as real people, then the analysis (H1, H2 in simulation).

Each synthetic participant is a simulated partner (``--partner``) answering the questionnaire by
a documented rule; its session runs the whole protocol of :func:`~perturb_robot.team.session.
run_session` and writes ``DIR/<id>.jsonl``. All robots start from one offline base Q (the paper
gives every robot "equivalent initial knowledge"). Participants run in parallel processes with
results identical to a serial run.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.team.colearning import CONDITIONS, CoLearningConfig, offline_base
from perturb_robot.team.partners import make_partner

_BASE: dict = {}


def _participant_id(condition: str, i: int) -> str:
    short = {"perturbation-adapt": "PA", "perturbation-q": "PQ", "procedural-q": "SQ"}[condition]
    return f"{short}{i + 1:02d}"


def _run_one(job: tuple) -> str:
    from perturb_robot.team.session import SimulatedIO, run_session

    pid, condition, partner, path, cfg_kw, seed, thresholds = job
    cfg = CoLearningConfig(condition=condition, **cfg_kw)
    base = _BASE.get("base")
    if base is None:
        base = offline_base(cfg.offline_episodes, params=cfg.params, seed=_BASE.get("seed", 0))
    io = SimulatedIO(make_partner(partner), seed=seed)
    run_session(pid, condition, io, path, cfg=cfg, seed=seed, base=base, thresholds=thresholds)
    return str(path)


def _init(base, base_seed) -> None:
    _BASE["base"], _BASE["seed"] = base, base_seed


def run_study(
    out_dir: str | Path,
    *,
    participants: int = 12,
    partner: str = "semi-rational",
    conditions: tuple[str, ...] = CONDITIONS,
    cfg_kw: dict | None = None,
    thresholds: dict | None = None,
    seed: int = 0,
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Run every synthetic session; returns the log paths. Refuses to overwrite logs."""
    participants = check_positive_int("participants", participants)
    jobs = check_positive_int("jobs", jobs)
    make_partner(partner)
    for c in conditions:
        CoLearningConfig(condition=c, **(cfg_kw or {}))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg0 = CoLearningConfig(condition=conditions[0], **(cfg_kw or {}))
    base = offline_base(cfg0.offline_episodes, params=cfg0.params, seed=seed)
    jobs_list = []
    for ci, c in enumerate(conditions):
        for i in range(participants):
            pid = _participant_id(c, i)
            path = out / f"{pid}.jsonl"
            if path.exists():
                raise InvalidParameterError(
                    f"{path} exists: choose another --out or remove the old logs"
                )
            pseed = int(np.random.SeedSequence([seed, ci, i]).generate_state(1)[0])
            jobs_list.append((pid, c, partner, path, cfg_kw or {}, pseed, thresholds))
    paths = []
    if jobs == 1:
        _init(base, seed)
        for j in jobs_list:
            paths.append(Path(_run_one(j)))
            if progress:
                progress(1)
    else:
        with ProcessPoolExecutor(
            jobs, mp_context=mp.get_context("spawn"), initializer=_init, initargs=(base, seed)
        ) as pool:
            for p in pool.map(_run_one, jobs_list):
                paths.append(Path(p))
                if progress:
                    progress(1)
    return paths
