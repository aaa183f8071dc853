"""The paper's computational section (§5) in one go: Figs. 6 and 8, the claims beside them, timings.

:func:`reproduce` runs :func:`~perturb_robot.experiments.compare.compare` on both domains, then
measures the evaluation-semantics alternatives (where test-phase episodes start × how the learned
policy is scored) on the fire domain, and writes ``DIR/fire.png``, ``DIR/grid.png``,
``DIR/reproduce.json`` and ``DIR/report.md``; the report sets each result beside the paper's claim.

Profiles: ``paper`` (50 runs; the 10 fire test tasks; 50 random grid goals, as §5.2 says) and
``quick`` (a few minutes: 5 fire runs, 3 grid runs on the 6 shipped test goals; the paper's
training and test episode counts are kept in both). The fire test tasks start from their own
initial states (``initial="per_task"``; docs/readings.md, "Initial states"). ``seconds_per_part``
gives each part's wall time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from perturb_robot.domains import gridworld as grid_mod
from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.compare import (
    LABELS,
    CompareConfig,
    compare,
    default_sources,
    get_library,
)
from perturb_robot.outputs import write_atomic, write_json

PROFILES = ("quick", "paper")
#: The files reproduce writes in its folder (name -> what an earlier one is).
FILES = {"report.md": "text", "reproduce.json": "json", "fire.png": "figure", "grid.png": "figure"}

#: The paper's numbers (§5.1.2, §5.2), seconds per call.
PAPER_SECONDS = {
    "fire": {"adapt": 0.575, "prql_rbdist_1": 1.573, "prql_rbdist_500": 77.790},
    "grid": {"adapt": 2.259, "prql_rbdist_1": 4.214, "prql_rbdist_500": 17.112},
}

#: Evaluation-semantics alternatives measured on the fire domain (the faithful one is first).
ALTERNATIVES = (("random", "frozen"), ("random", "online"), ("task", "frozen"), ("task", "online"))


def profile_configs(profile: str, seed: int = 0) -> dict[str, dict]:
    """CompareConfig keyword arguments per domain for a profile."""
    if profile not in PROFILES:
        raise InvalidParameterError(f"profile {profile!r}: expected one of {', '.join(PROFILES)}")
    if profile == "paper":
        return {
            "fire": {"domain": "fire", "runs": 50, "seed": seed},
            "grid": {
                "domain": "grid",
                "runs": 50,
                "seed": seed,
                "tasks": grid_mod.random_test_goals(50, seed),
            },
        }
    return {
        "fire": {"domain": "fire", "runs": 5, "seed": seed},
        "grid": {"domain": "grid", "runs": 3, "seed": seed},
    }


def reproduce(
    out_dir: str | Path,
    *,
    profile: str = "quick",
    seed: int = 0,
    jobs: int = 1,
    cluster: str | None = None,
    alternatives: bool = True,
    initial: str | None = None,
    overrides: dict | None = None,
    progress_factory: Callable[..., Callable[[int], None]] | None = None,
) -> dict:
    """Run everything and write the figures, JSON and report; returns the JSON document.

    ``overrides`` (optional) are CompareConfig fields applied to every comparison (e.g. fewer
    episodes for a smoke test). ``initial``: the fire test tasks' initial states (CompareConfig's
    ``initial``; None: its default). ``progress_factory(label, total, unit="run")`` (optional)
    returns a callback advanced once per unit (a run, or a source of the library).
    ``jobs``/``cluster``: where the runs go (see :func:`perturb_robot.executor.run_map`); the
    results do not depend on it. ``seconds_per_part`` in the result: wall time of each part.
    """
    from perturb_robot.experiments.plots import plot_compare

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    configs = profile_configs(profile, seed)
    overrides = dict(overrides or {})
    for kw in configs.values():
        kw.update(overrides)
    if initial is not None:
        configs["fire"]["initial"] = initial
    t0 = time.perf_counter()
    doc: dict = {"profile": profile, "seed": seed, "domains": {}, "alternatives": None}
    parts: dict[str, float] = {}  # wall time per part, in the order run
    doc["seconds_per_part"] = parts

    def timed(part: str, fn: Callable, *args, **kwargs):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        parts[part] = time.perf_counter() - t
        return out

    libraries = {}
    for domain, kw in configs.items():
        cfg = CompareConfig(**kw)
        n_sources = len(default_sources(domain))
        lib_prog = (
            progress_factory(f"{domain} sources", n_sources, unit="source")
            if progress_factory
            else None
        )
        libraries[domain] = timed(
            f"{domain} training", get_library, cfg, None,
            progress=(lambda _i, p=lib_prog: p(1)) if lib_prog else None,
        )  # fmt: skip
        prog = progress_factory(f"{domain} compare", cfg.runs) if progress_factory else None
        res = timed(f"{domain} compare", compare, cfg, libraries[domain], jobs=jobs,
                    cluster=cluster, progress=prog)  # fmt: skip
        timed(f"{domain} figure", plot_compare, res, out_dir / f"{domain}.png")
        doc["domains"][domain] = res
    t_alt = time.perf_counter()
    if alternatives:
        alt_runs = overrides.get("runs", 5 if profile == "quick" else 20)
        rows = []
        prog = (
            progress_factory("fire evaluation alternatives", alt_runs * len(ALTERNATIVES))
            if progress_factory
            else None
        )
        for start, mode in ALTERNATIVES:
            kw = {
                **configs["fire"],
                "runs": alt_runs,
                "start": start,
                "eval_mode": mode,
                "algorithms": ("adapt", "prql", "q_learning"),
            }
            cfg = CompareConfig(**kw)
            res = compare(cfg, libraries["fire"], jobs=jobs, cluster=cluster, progress=prog)
            rows.append(
                {
                    "start": start,
                    "eval_mode": mode,
                    "runs": alt_runs,
                    "summary": res["summary"],
                    "tasks": [
                        {"task": t["task"], **{a: v["mean"] for a, v in t["algorithms"].items()}}
                        for t in res["tasks"]
                    ],
                }
            )
        doc["alternatives"] = rows
        parts["fire evaluation alternatives"] = time.perf_counter() - t_alt
    doc["seconds"] = time.perf_counter() - t0
    write_json(out_dir / "reproduce.json", doc)
    write_atomic(out_dir / "report.md", report_markdown(doc))
    return doc


def _claims(domain: str, res: dict, domains: dict | None = None) -> list[tuple[str, str, bool]]:
    """(paper's claim, what we measured, holds?) for one domain."""
    s, n = res["summary"], res["summary"]["n_tasks"]
    tasks = res["tasks"]
    rows = []
    algos = tasks[0]["algorithms"]
    for other in ("q_learning", "prql", "prql_rbdist"):
        if other in algos:
            k = s[f"adapt_at_least_{other}"]
            c = s.get(f"adapt_vs_{other}")
            split = (f" (SE {c['k_se']:.1f}; at {c['margin_se']:g} SE: {c['wins']} wins, "
                     f"{c['ties']} ties, {c['losses']} losses)") if c else ""  # fmt: skip
            rows.append(
                (
                    f"AdaPT at or above {LABELS[other]}"
                    + {
                        "prql": " (its mean over priors)",
                        "prql_rbdist": " (its mean over hidden units)",
                    }.get(other, "")
                    + " on most tasks",
                    f"{k}/{n} tasks{split}",
                    k > n / 2,
                )
            )
    if "q_learning" in algos:
        worst = sum(
            t["algorithms"]["q_learning"]["mean"]
            <= min(v["mean"] for v in t["algorithms"].values())
            for t in tasks
        )
        rows.append(
            (
                "Q-learning performs worst on most tasks",
                f"worst on {worst}/{n} tasks",
                worst > n / 2,
            )
        )
    noise = sum(t["algorithms"]["adapt"]["std"] for t in tasks) / n if "adapt" in algos else 0.0
    if "prql" in algos:
        rng = s["prql_mean_range"]
        rows.append(
            (
                "PRQL's performance changes drastically with the prior",
                f"mean max−min over priors {rng:.1f} vs AdaPT's run-to-run std {noise:.1f}",
                rng > noise,
            )
        )
        if domain == "grid":
            un = sum(
                t["algorithms"]["prql"]["per_prior"]["uninformative"]
                == t["algorithms"]["prql"]["min"]
                for t in tasks
            )
            rows.append(
                (
                    "Grid: PRQL's range is mainly its uninformative prior",
                    f"uninformative prior is PRQL's worst on {un}/{n} tasks",
                    un > n / 2,
                )
            )
    if "prql_rbdist" in algos:
        rng = s["prql_rbdist_mean_range"]
        rows.append(
            (
                "PRQL-RBDist is very sensitive to the number of hidden units",
                f"mean max−min over hidden units {rng:.1f} vs AdaPT's run-to-run std {noise:.1f}",
                rng > noise,
            )
        )
        fire = (domains or {}).get("fire")
        if domain == "grid" and fire and "prql_rbdist_mean_range" in fire["summary"]:
            f_rng = fire["summary"]["prql_rbdist_mean_range"]
            rows.append(
                (
                    "PRQL-RBDist's range is smaller on the grid than on fire",
                    f"grid {rng:.1f} vs fire {f_rng:.1f}",
                    rng < f_rng,
                )
            )
    return rows


def _timing_rows(domain: str, res: dict) -> list[str]:
    sec = res["seconds"]
    paper = PAPER_SECONDS[domain]
    out = []
    if "adapt" in sec:
        out.append(f"| AdaPT | {sec['adapt'] * 1e3:.1f} ms | {paper['adapt']:.3f} s |")
    per = sec.get("prql_rbdist_per_hidden", {})
    for h in ("1", "500"):
        if h in per:
            ratio = per[h] / sec["adapt"] if sec.get("adapt") else float("nan")
            p = paper[f"prql_rbdist_{h}"]
            out.append(
                f"| PRQL-RBDist, {h} hidden | {per[h]:.2f} s ({ratio:,.0f}× AdaPT) | "
                f"{p:.3f} s ({p / paper['adapt']:.1f}× AdaPT) |"
            )
    return out


def report_markdown(doc: dict) -> str:
    from perturb_robot.experiments.compare import format_table

    lines = [
        f"# perturb-robot reproduction of §5 ({doc['profile']} profile, seed {doc['seed']})",
        "",
        f"Total time {doc['seconds']:.0f} s.",
        "",
    ]
    if doc.get("seconds_per_part"):
        lines += ["| part | wall time |", "|---|---|"]
        lines += [f"| {k} | {v:,.1f} s |" for k, v in doc["seconds_per_part"].items()]
        lines.append("")
    for domain, res in doc["domains"].items():
        cfg = res["config"]
        fig = "Fig. 6" if domain == "fire" else "Fig. 8"
        lines += [
            f"## {domain} ({fig})",
            "",
            f"{cfg['runs']} runs, {len(res['tasks'])} test tasks, {cfg['episodes']:,} test "
            f"episodes, sources trained {cfg['train_episodes']:,} episodes each "
            f"({', '.join(res['sources'])}); test episodes start at `{cfg['start']}`, learned "
            f"policies scored `{cfg['eval_mode']}` over {cfg['eval_episodes']} executions"
            + (f"; initial states `{cfg['initial']}`." if cfg.get("initial") else "."),
            "",
            f"![{domain}]({domain}.png)",
            "",
            "```",
            format_table(res),
            "```",
            "",
            "| paper's claim | measured | holds |",
            "|---|---|---|",
        ]
        for claim, got, ok in _claims(domain, res, doc["domains"]):
            lines.append(f"| {claim} | {got} | {'yes' if ok else '**no**'} |")
        lines += ["", "| timing per call | measured | paper |", "|---|---|---|"]
        lines += _timing_rows(domain, res)
        lines.append("")
    if doc.get("alternatives"):
        lines += [
            "## Evaluation semantics (fire)",
            "",
            "Where test-phase learning episodes start × how the learned Q is scored "
            "(see docs/readings.md). The first row is the one used above.",
            "",
            "| start | scoring | runs | AdaPT ≥ Q-learning | AdaPT ≥ PRQL mean |",
            "|---|---|---|---|---|",
        ]
        for r in doc["alternatives"]:
            s = r["summary"]
            lines.append(
                f"| {r['start']} | {r['eval_mode']} | {r['runs']} | "
                f"{s['adapt_at_least_q_learning']}/{s['n_tasks']} | "
                f"{s['adapt_at_least_prql']}/{s['n_tasks']} |"
            )
        lines.append("")
    return "\n".join(lines)
