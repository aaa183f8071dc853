"""Figs. 6 and 8: AdaPT, PRQL, PRQL-RBDist and Q-learning on test tasks, given limited episodes.

For each run and test task every algorithm learns for K test episodes from the same source
library, then its learned Q is scored by the mean return of greedy executions of the task
(:func:`perturb_robot.learning.evaluation.evaluate`). Per task we report AdaPT's and Q-learning's
mean over runs, PRQL's mean and min–max over its priors (uninformative, then each source's Q) and
PRQL-RBDist's mean and min–max over hidden-unit counts, as the paper's figures do, and which
source RBDist chose per hidden-unit count against PRQL's best source prior. Fire test tasks start
from their own initial states unless ``initial="single"``.

Runs are independent and seeded from ``(seed, run)``, so ``jobs > 1`` or a Ray cluster gives
results identical to a serial run. The source RBMs of PRQL-RBDist do not depend on the target, so
each run trains them once and reuses them across its test tasks; the time reported for a
PRQL-RBDist call still includes that training.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from perturb_robot.domains import TeamMDP, check_domain, make_task
from perturb_robot.domains import fire as fire_mod
from perturb_robot.domains import gridworld as grid_mod
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.executor import check_cluster, run_map
from perturb_robot.executor import single_threaded_blas_env as single_threaded_blas_env
from perturb_robot.experiments.config import ALGORITHMS as ALGORITHMS
from perturb_robot.experiments.config import DEFAULT_FIRE_INITIAL as DEFAULT_FIRE_INITIAL
from perturb_robot.experiments.config import CompareConfig as CompareConfig
from perturb_robot.experiments.stats import count_tasks, standard_error
from perturb_robot.learning.adapt import adapt
from perturb_robot.learning.evaluation import evaluate
from perturb_robot.learning.library import QLibrary, train_library
from perturb_robot.learning.prql import greedy_policies, prql
from perturb_robot.learning.q_learning import q_learning
from perturb_robot.learning.rbdist import prql_rbdist, train_source_rbms
from perturb_robot.learning.warmup import warm_up

LABELS = {
    "adapt": "AdaPT",
    "prql": "PRQL",
    "prql_rbdist": "PRQL-RBDist",
    "q_learning": "Q-learning",
}


def default_sources(domain: str) -> list[TeamMDP]:
    """The paper's source tasks: fire (0,0), (5,0), (0,5); grid goals at the four corners."""
    check_domain(domain)
    if domain == "fire":
        return [make_task("fire", k) for k in fire_mod.TRAINING_TASKS]
    return [make_task("grid", g) for g in grid_mod.training_goals()]


def default_tests(domain: str) -> list[tuple]:
    check_domain(domain)
    return list(fire_mod.TEST_TASKS) if domain == "fire" else grid_mod.test_goals()


def _seeds(seed: int, run: int, n: int) -> list[int]:
    return [int(x) for x in np.random.SeedSequence([seed, run]).generate_state(n)]


def run_once(cfg: CompareConfig, library: QLibrary, run: int) -> dict:
    """One run over every test task: ``{"values": {task_index: {...}}, "seconds": {...}}``."""
    tasks = [cfg.make(t) for t in cfg.tasks]
    n_src = len(library)
    per_task = 4 + n_src + len(cfg.hidden)
    seeds = _seeds(cfg.seed, run, 1 + len(cfg.hidden) + per_task * len(tasks))
    eval_seed = seeds[0]
    seconds: dict[str, list[float]] = {a: [] for a in cfg.algorithms}
    rbms, rbm_time = {}, {}
    if "prql_rbdist" in cfg.algorithms:
        assert cfg.rbdist_samples is not None  # set by CompareConfig.__post_init__
        for i, h in enumerate(cfg.hidden):
            t0 = time.perf_counter()
            rbms[h] = train_source_rbms(
                library.tasks, cfg.rbdist_samples, h, rbm=cfg.rbm,
                horizon=cfg.params.horizon, seed=seeds[1 + i],
                source_samples=cfg.rbdist_source, library=library.Q, params=cfg.params,
            )  # fmt: skip
            rbm_time[h] = time.perf_counter() - t0
    common: dict[str, Any] = {"start": cfg.start, "params": cfg.params}
    t0 = time.perf_counter()
    policies = greedy_policies(library.Q)  # PRQL's past policies: computed once, timed per call
    policy_time = time.perf_counter() - t0

    def score(task: TeamMDP, Q: np.ndarray) -> float:
        return evaluate(
            task, Q, cfg.eval_episodes, start="task", mode=cfg.eval_mode,
            params=cfg.params, seed=eval_seed,
        )  # fmt: skip

    def timed(name: str, fn: Callable, *args, extra: float = 0.0, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        seconds[name].append(time.perf_counter() - t0 + extra)
        return out

    values: dict[int, dict] = {}
    base = 1 + len(cfg.hidden)
    for ti, task in enumerate(tasks):
        s = seeds[base + ti * per_task : base + (ti + 1) * per_task]
        out: dict = {}
        if "adapt" in cfg.algorithms:
            res = timed("adapt", adapt, task, library.Q, cfg.episodes, transfer=cfg.transfer,
                        seed=s[0], **common)  # fmt: skip
            out["adapt"] = score(task, res.Q)
            out["adapt_index"] = res.index
        if "q_learning" in cfg.algorithms:
            res = timed("q_learning", q_learning, task, cfg.episodes, seed=s[1], **common)
            out["q_learning"] = score(task, res.Q)
        if "prql" in cfg.algorithms:
            out["prql"] = []
            for pi, prior in enumerate([None, *library.Q]):
                res = timed("prql", prql, task, library.Q, cfg.episodes, prior=prior,
                            transfer=cfg.transfer, seed=s[4 + pi], policies=policies,
                            extra=policy_time, **common)  # fmt: skip
                out["prql"].append(score(task, res.Q))
        if "prql_rbdist" in cfg.algorithms:
            out["prql_rbdist"], out["rbdist_choice"] = [], []
            for hi, h in enumerate(cfg.hidden):
                res = timed("prql_rbdist", prql_rbdist, task, library.tasks, library.Q,
                            cfg.episodes, rbms=rbms[h], n_samples=cfg.rbdist_samples,
                            transfer=cfg.transfer, seed=s[4 + n_src + hi],
                            extra=rbm_time[h] + policy_time, policies=policies,
                            **common)  # fmt: skip
                out["prql_rbdist"].append(score(task, res.Q))
                out["rbdist_choice"].append(res.chosen)
        values[ti] = out
    return {"values": values, "seconds": seconds}


def _run_item(shared: tuple, run: int) -> dict:
    cfg, library = shared
    return run_once(cfg, library, run)


def get_library(cfg: CompareConfig, library: QLibrary | None, progress=None) -> QLibrary:
    if library is not None:
        if library.domain != cfg.domain:
            raise InvalidParameterError(
                f"a {library.domain} library cannot be used for the {cfg.domain} domain"
            )
        return library
    assert cfg.train_episodes is not None  # set by CompareConfig.__post_init__
    return train_library(
        default_sources(cfg.domain), cfg.train_episodes, params=cfg.params, seed=cfg.seed,
        progress=progress,
    )  # fmt: skip


def compare(
    cfg: CompareConfig,
    library: QLibrary | None = None,
    *,
    jobs: int = 1,
    cluster: str | None = None,
    progress: Callable[[int], None] | None = None,
    train_progress: Callable[[int], None] | None = None,
) -> dict:
    """Run the comparison; returns the JSON-ready result (see module docstring).

    ``library`` defaults to one trained on the paper's source tasks with ``train_episodes``.
    The runs go through :func:`perturb_robot.executor.run_map`: ``jobs`` local processes, or
    ``cluster`` ("ray", "ray://HOST:PORT"); the results are the serial run's either way.
    ``progress`` is called with 1 after each finished run; ``train_progress`` with each source's
    index as the library (when none is given) finishes training it.
    """
    jobs = check_positive_int("jobs", jobs)
    cluster = check_cluster(cluster)
    warm_up()
    t0 = time.perf_counter()
    library = get_library(cfg, library, progress=train_progress)
    train_seconds = time.perf_counter() - t0
    runs = run_map(
        _run_item, range(cfg.runs), shared=(cfg, library), jobs=jobs, cluster=cluster,
        init=warm_up, progress=progress,
    )  # fmt: skip
    result = aggregate(cfg, library, runs)
    result["seconds"]["library_training"] = train_seconds
    result["seconds"]["total"] = time.perf_counter() - t0
    return result


def aggregate(cfg: CompareConfig, library: QLibrary, runs: Sequence[dict]) -> dict:
    tasks_out = []
    for ti, key in enumerate(cfg.tasks):
        vals = [r["values"][ti] for r in runs]
        algos: dict[str, dict] = {}
        for name in ("adapt", "q_learning"):
            if name in cfg.algorithms:
                x = np.array([v[name] for v in vals])
                algos[name] = {"mean": float(x.mean()), "std": float(x.std()), "runs": x.tolist()}
        if "adapt" in cfg.algorithms:
            counts = np.bincount([v["adapt_index"] for v in vals], minlength=len(library))
            algos["adapt"]["chosen_source"] = dict(
                zip(library.labels(), counts.tolist(), strict=True)
            )
        if "prql" in cfg.algorithms:
            per = np.array([v["prql"] for v in vals]).mean(axis=0)
            names = ["uninformative", *library.labels()]
            algos["prql"] = {
                "mean": float(per.mean()), "min": float(per.min()), "max": float(per.max()),
                "per_prior": dict(zip(names, per.tolist(), strict=True)),
            }  # fmt: skip
        if "prql_rbdist" in cfg.algorithms:
            per = np.array([v["prql_rbdist"] for v in vals]).mean(axis=0)
            choices = np.array([v["rbdist_choice"] for v in vals])
            algos["prql_rbdist"] = {
                "mean": float(per.mean()), "min": float(per.min()), "max": float(per.max()),
                "per_hidden": {str(h): float(m) for h, m in zip(cfg.hidden, per, strict=True)},
                "chosen_source": {
                    str(h): dict(zip(library.labels(),
                                     np.bincount(choices[:, i], minlength=len(library)).tolist(),
                                     strict=True))
                    for i, h in enumerate(cfg.hidden)
                },
            }  # fmt: skip
            if "prql" in algos:
                # RBDist picks a source, so it is matched against PRQL's best *source* prior
                best = int(np.argmax(list(algos["prql"]["per_prior"].values())[1:]))
                algos["prql_rbdist"]["matches_prql_best"] = {
                    str(h): int(np.sum(choices[:, i] == best)) for i, h in enumerate(cfg.hidden)
                }
        if "prql" in algos:
            priors = algos["prql"]["per_prior"]
            sources = {k: v for k, v in priors.items() if k != "uninformative"}
            algos["prql"]["best_prior"] = max(sources, key=sources.__getitem__)
            algos["prql"]["best_prior_overall"] = max(priors, key=priors.__getitem__)
        task = cfg.make(key)
        row = {"task": list(key), "label": task.task_label(), "algorithms": algos}
        if "adapt" in cfg.algorithms:  # paired per run: the runs share their seeds
            row["adapt_minus"] = _paired_differences(vals, cfg.algorithms)
        if cfg.domain == "fire":
            row["initial"] = [list(st) for st in task.describe()["initial"]]
        tasks_out.append(row)
    seconds: dict[str, float | dict[str, float]] = {}
    for name in cfg.algorithms:
        xs = [x for r in runs for x in r["seconds"][name]]
        seconds[name] = float(np.mean(xs)) if xs else 0.0
    if "prql_rbdist" in cfg.algorithms:
        per_h = np.array([r["seconds"]["prql_rbdist"] for r in runs]).reshape(-1, len(cfg.hidden))
        seconds["prql_rbdist_per_hidden"] = {
            str(h): float(m) for h, m in zip(cfg.hidden, per_h.mean(axis=0), strict=True)
        }
    return {
        "domain": cfg.domain,
        "tasks": tasks_out,
        "seconds": seconds,
        "sources": library.labels(),
        "config": cfg.to_dict(),
        "summary": summarize(tasks_out, cfg.algorithms),
    }


def _paired_differences(vals: Sequence[dict], algorithms: Sequence[str]) -> dict:
    """AdaPT minus each other algorithm per run (PRQL: its mean over priors; PRQL-RBDist: over
    hidden units), as the mean difference and its standard error over runs."""
    adapt = np.array([v["adapt"] for v in vals], dtype=float)
    out = {}
    for other in algorithms:
        if other == "adapt":
            continue
        x = np.array([np.mean(v[other]) for v in vals], dtype=float)
        d = adapt - x
        out[other] = {"mean": float(d.mean()), "se": standard_error(d)}
    return out


def summarize(tasks_out: list[dict], algorithms: Sequence[str]) -> dict:
    """Counts behind the paper's claims: on how many tasks AdaPT ≥ each other algorithm."""
    out: dict = {"n_tasks": len(tasks_out)}
    if "adapt" not in algorithms:
        return out
    for other in algorithms:
        if other == "adapt":
            continue
        wins = sum(
            t["algorithms"]["adapt"]["mean"] >= t["algorithms"][other]["mean"] for t in tasks_out
        )
        out[f"adapt_at_least_{other}"] = int(wins)
        if all("adapt_minus" in t for t in tasks_out):
            diffs = [t["adapt_minus"][other] for t in tasks_out]
            out[f"adapt_vs_{other}"] = count_tasks(
                [d["mean"] for d in diffs], [d["se"] for d in diffs]
            )
    for name in ("prql", "prql_rbdist"):
        if name in algorithms:
            ranges = [
                t["algorithms"][name]["max"] - t["algorithms"][name]["min"] for t in tasks_out
            ]
            out[f"{name}_mean_range"] = float(np.mean(ranges))
    out.update(rbdist_match_summary(tasks_out))
    return out


def rbdist_match_summary(tasks_out: list[dict]) -> dict:
    """How often PRQL-RBDist's choice is PRQL's best source prior, per hidden-unit count, over
    all runs and tasks: ``{"rbdist_matches_prql_best": {h: {"matches": k, "choices": n}}}``."""
    rows = [t["algorithms"]["prql_rbdist"] for t in tasks_out if "prql_rbdist" in t["algorithms"]]
    if not rows or "matches_prql_best" not in rows[0]:
        return {}
    out = {}
    for h in rows[0]["matches_prql_best"]:
        k = sum(r["matches_prql_best"][h] for r in rows)
        n = sum(sum(r["chosen_source"][h].values()) for r in rows)
        out[h] = {"matches": int(k), "choices": int(n)}
    return {"rbdist_matches_prql_best": out}


def format_table(result: dict) -> str:
    """The result as a plain-text table, one row per test task."""
    algos = [a for a in ALGORITHMS if a in result["tasks"][0]["algorithms"]]
    # fire: each task's initial intensities A–E, e.g. 30222
    starts = ["/".join("".join(map(str, x)) for x in t.get("initial", [])) for t in result["tasks"]]
    sw = max(len("start"), *map(len, starts)) if any(starts) else 0
    head = f"{'task':>10} " + (f"{'start':>{sw}} " if sw else "")
    head += " ".join(f"{LABELS[a]:>22}" for a in algos)
    lines = [f"{result['domain']} domain: mean accumulated reward (higher is better)", head]
    for t, start in zip(result["tasks"], starts, strict=True):
        cells = []
        for a in algos:
            v = t["algorithms"][a]
            cell = f"{v['mean']:.1f}"
            if "min" in v:
                cell += f" [{v['min']:.0f},{v['max']:.0f}]"
            cells.append(f"{cell:>22}")
        lines.append(f"{t['label']:>10} " + (f"{start:>{sw}} " if sw else "") + " ".join(cells))
    lines += format_rbdist_choices(result)
    secs = result["seconds"]
    lines.append("seconds per call: " + ", ".join(f"{LABELS[a]} {secs[a]:.4f}" for a in algos))
    s = result["summary"]
    for a in algos:
        if a != "adapt" and f"adapt_at_least_{a}" in s:
            lines.append(f"AdaPT >= {LABELS[a]} on {s[f'adapt_at_least_{a}']}/{s['n_tasks']} tasks")
    return "\n".join(lines)


def format_rbdist_choices(result: dict) -> list[str]:
    """Lines: per task, PRQL's best source prior and PRQL-RBDist's choices per hidden-unit count
    (``label×runs``), with how many runs chose PRQL's best prior; empty without both."""
    tasks = result["tasks"]
    if not tasks or "matches_prql_best" not in tasks[0]["algorithms"].get("prql_rbdist", {}):
        return []
    hidden = list(tasks[0]["algorithms"]["prql_rbdist"]["chosen_source"])
    cells = []
    for t in tasks:
        p, r = t["algorithms"]["prql"], t["algorithms"]["prql_rbdist"]
        row = [t["label"], p["best_prior"]]
        for h in hidden:
            counts = r["chosen_source"][h]
            picks = " ".join(f"{k}×{v}" for k, v in counts.items() if v)
            row.append(f"{picks} ({r['matches_prql_best'][h]}/{sum(counts.values())})")
        cells.append(row)
    head = ["task", "PRQL best", *(f"{h} hidden" for h in hidden)]
    width = [max(len(x) for x in col) for col in zip(head, *cells, strict=True)]
    lines = [
        "",
        "PRQL-RBDist's chosen source per hidden-unit count (runs; how many chose PRQL's best "
        "source prior):",
    ]
    for row in [head, *cells]:
        lines.append("  ".join(x.rjust(w) for x, w in zip(row, width, strict=True)))
    total = result["summary"].get("rbdist_matches_prql_best", {})
    lines.append(
        "matches PRQL's best prior: "
        + ", ".join(f"{h} hidden {v['matches']}/{v['choices']}" for h, v in total.items())
    )
    lines.append("")
    return lines
