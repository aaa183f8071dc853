"""The human-subject study (§7–8) with synthetic participants: every condition, N participants
each, the same session engine and logs as real people, then the analysis (H1, H2 in simulation).

Each synthetic participant is a simulated partner (``--partner``) answering the questionnaire by
a documented rule; its session runs the whole protocol of :func:`~perturb_robot.team.session.
run_session` and writes ``DIR/<id>.jsonl``. All robots start from one offline base Q (the paper
gives every robot "equivalent initial knowledge"). Participants run through the one executor
(local processes, or a Ray cluster) with results identical to a serial run.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.executor import check_cluster, run_map
from perturb_robot.team.colearning import CONDITIONS, CoLearningConfig, offline_base
from perturb_robot.team.partners import make_partner


def _participant_id(condition: str, i: int) -> str:
    short = {"perturbation-adapt": "PA", "perturbation-q": "PQ", "procedural-q": "SQ"}[condition]
    return f"{short}{i + 1:02d}"


def _run_one(base: tuple, job: tuple) -> dict[str, bytes]:
    """One synthetic session, run in a private folder wherever the executor placed it (another
    machine's disk, for a cluster); returns the files it wrote (log, checkpoint) by name."""
    from perturb_robot.team.session import SimulatedIO, run_session

    pid, condition, partner, cfg_kw, seed, thresholds = job
    cfg = CoLearningConfig(condition=condition, **cfg_kw)
    io = SimulatedIO(make_partner(partner), seed=seed)
    with tempfile.TemporaryDirectory(prefix="study-") as tmp:
        path = Path(tmp) / f"{pid}.jsonl"
        run_session(pid, condition, io, path, cfg=cfg, seed=seed, base=base, thresholds=thresholds)
        return {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}


def _save(out: Path, files: dict[str, bytes]) -> None:
    """Write one participant's files, each whole or not at all (a ``.part`` file, synced, then
    linked in place: a link never replaces an existing file)."""
    for name, data in files.items():
        path, part = out / name, out / f"{name}.part"
        exists = InvalidParameterError(
            f"{path} exists: choose another --out or remove the old logs"
        )
        try:
            with open(part, "xb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        except FileExistsError:
            raise InvalidParameterError(
                f"{part} is left from an interrupted study: remove it, or choose another --out"
            ) from None
        try:
            os.link(part, path)
        except FileExistsError:
            raise exists from None
        except OSError:  # a file system without hard links: refuse if taken, else rename
            if path.exists():
                raise exists from None
            os.rename(part, path)
        finally:
            part.unlink(missing_ok=True)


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
    cluster: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Run every synthetic session; returns the log paths. Refuses to overwrite logs.

    The sessions are independent items of :func:`perturb_robot.executor.run_map` (``jobs`` local
    processes, or ``cluster``: "ray", "ray://HOST:PORT"); each participant's files are written
    here as soon as its session ends, identical to a serial run's."""
    participants = check_positive_int("participants", participants)
    jobs = check_positive_int("jobs", jobs)
    cluster = check_cluster(cluster)
    make_partner(partner)
    for c in conditions:
        CoLearningConfig(condition=c, **(cfg_kw or {}))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg0 = CoLearningConfig(condition=conditions[0], **(cfg_kw or {}))
    base = offline_base(cfg0.offline_episodes, params=cfg0.params, seed=seed)
    jobs_list, paths = [], []
    for ci, c in enumerate(conditions):
        for i in range(participants):
            pid = _participant_id(c, i)
            path = out / f"{pid}.jsonl"
            if path.exists():
                raise InvalidParameterError(
                    f"{path} exists: choose another --out or remove the old logs"
                )
            pseed = int(np.random.SeedSequence([seed, ci, i]).generate_state(1)[0])
            jobs_list.append((pid, c, partner, cfg_kw or {}, pseed, thresholds))
            paths.append(path)
    run_map(_run_one, jobs_list, shared=base, jobs=jobs, cluster=cluster,
            on_result=lambda _i, files: _save(out, files), progress=progress)  # fmt: skip
    return paths
