"""§6.2.1: team performance across communication thresholds and partner types (Fig. 10, Tables
1–4).

For each test task, run and threshold condition (ε_sugg, ε_acc ∈ {0, 2, 5, 10}, and the adaptive
rule) the robot adapts its library with AdaPT for K test episodes *with the simulated partner in
the loop* — every learning step is a Human-Robot-Communicate exchange (§6.1; ``learning="alone"``
learns without the partner, as in §5) — then executes the task once with the partner,
communicating every step (:func:`~perturb_robot.team.colearning.play_round`). All conditions of a
run share their random seeds (common random numbers), so they differ only by what the protocol
decides. Reported per task: each condition's mean
reward over runs with its standard error; the mean and standard deviation across the 16
conditions; their coefficient of variation (std / |mean|; the paper: 7.4 % averaged over tasks,
here with a bootstrap standard error over runs); robot control (0, 0) vs human control (10, 10) as
a paired difference with its standard error.

Every "k of n tasks" (:func:`count_tasks`) is the number of tasks where the first mean is at
least the second (the paper's "equal or better"), its standard error (normal approximation, each
task counting with probability Φ(d / SE_d)), and its split into wins / ties / losses at 2 SE.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from perturb_robot.domains import FireTask
from perturb_robot.executor import run_map
from perturb_robot.experiments.config import LEARNING_MODES as LEARNING_MODES
from perturb_robot.experiments.config import THRESHOLDS as THRESHOLDS
from perturb_robot.experiments.config import SweepConfig as SweepConfig
from perturb_robot.experiments.stats import SE_MARGIN as SE_MARGIN
from perturb_robot.experiments.stats import count_tasks, outcome
from perturb_robot.experiments.stats import standard_error as _se
from perturb_robot.learning.adapt import adapt
from perturb_robot.learning.library import QLibrary
from perturb_robot.team.colearning import CoLearningConfig, Robot, Round, play_round, round_seed
from perturb_robot.team.compiled import adapt_with_partner, learn_alone
from perturb_robot.team.partners import PARTNER_TYPES, make_partner
from perturb_robot.team.protocol import (
    AdaptiveThresholds,
    FixedThresholds,
    max_local,
)

ROBOT_CONTROL = (0.0, 0.0)
HUMAN_CONTROL = (10.0, 10.0)
BOOTSTRAP = 500


def _play(task, res, counts, partner_kind, th, seed, cfg: SweepConfig) -> float:
    """Execute the task once with the partner, from what the robot learned (``res``)."""
    ccfg = CoLearningConfig(condition="perturbation-adapt", params=cfg.params,
                            protocol=cfg.protocol)  # fmt: skip
    robot = Robot("perturbation-adapt", res.library[0], n_variants=len(res.library),
                  options=cfg.protocol)  # fmt: skip
    robot.Qs, robot.active = res.library.copy(), res.index
    robot.Qrs, robot.counts = res.library_local.copy(), counts.copy()
    rnd = Round("sweep", 1, (int(task.wind), int(task.dryness)), res.index)
    steps = play_round(
        task, robot, make_partner(partner_kind), rnd, ccfg, model=task, seed=seed, thresholds=th
    )
    return float(sum(s.reward for s in steps))


def _init_kwargs(th) -> dict:
    if isinstance(th, FixedThresholds):
        return {"eps_sugg": th.eps_sugg, "eps_acc": th.eps_acc}
    return {"eps_max": th.eps_max, "scale": th.scale, "rate": th.rate}


def _sweep_run(shared: tuple, item: tuple[int, int]) -> tuple[list[float], float | None]:
    """One run ``r`` of test task ``ti``: every condition's team reward (and the adaptive
    rule's). Its seeds come from (cfg.seed, ti, r) alone, so runs are independent items."""
    cfg, library = shared
    ti, r = item
    wind, dryness = cfg.tasks[ti]
    task = FireTask(wind, dryness, initial=cfg.initial)
    n, n_states = task.n_actions, task.n_states
    learn_seed = round_seed(cfg.seed, ti, r)
    play_seed = round_seed(cfg.seed, 1000 + ti, r)
    shared_res = None
    if cfg.learning == "alone":
        kw: dict[str, Any] = dict(start=cfg.start, params=cfg.params, transfer=cfg.transfer,
                                  seed=learn_seed)  # fmt: skip
        if cfg.protocol.local_value == "stored":
            shared_res = learn_alone(task, library.Q, None, cfg.episodes, **kw)
        else:
            shared_res = adapt(task, library.Q, cfg.episodes, **kw)
            shared_res.library_local = np.stack([max_local(Q, n) for Q in shared_res.library])
    ths: list[FixedThresholds | AdaptiveThresholds]
    ths = [FixedThresholds(es, ea) for es, ea in cfg.conditions()]
    if cfg.adaptive:
        ths.append(AdaptiveThresholds())
    values = []
    for th in ths:
        res = shared_res
        counts = np.zeros((n_states, n, n))
        if res is None:
            res = adapt_with_partner(
                task,
                library.Q,
                None,
                make_partner(cfg.partner),
                th,
                cfg.episodes,
                start=cfg.start,
                params=cfg.params,
                transfer=cfg.transfer,
                seed=learn_seed,
                options=cfg.protocol,
                counts=counts,
            )
            th = type(th)(**_init_kwargs(th))  # fresh state for the execution
        values.append(_play(task, res, counts, cfg.partner, th, play_seed, cfg))
    n_fixed = len(cfg.conditions())
    return values[:n_fixed], (values[n_fixed] if cfg.adaptive else None)


def sweep_comm(
    cfg: SweepConfig,
    library: QLibrary,
    *,
    jobs: int = 1,
    cluster: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Run the sweep; returns the JSON-ready result (see module docstring).

    The (task, run) pairs are independent items of :func:`perturb_robot.executor.run_map`:
    ``jobs`` local processes or ``cluster`` ("ray", "ray://HOST:PORT"), with the serial run's
    results either way. ``progress`` is called with 1 after each finished run."""
    conds = cfg.conditions()
    items = [(ti, r) for ti in range(len(cfg.tasks)) for r in range(cfg.runs)]
    runs = run_map(_sweep_run, items, shared=(cfg, library), jobs=jobs, cluster=cluster,
                   progress=progress)  # fmt: skip
    out_tasks = []
    for ti, key in enumerate(cfg.tasks):
        mine = runs[ti * cfg.runs : (ti + 1) * cfg.runs]
        vals = np.array([v for v, _ in mine], dtype=float).reshape(cfg.runs, len(conds))
        adaptive = np.array([a if a is not None else 0.0 for _, a in mine], dtype=float)
        out_tasks.append(
            _task_entry(
                FireTask(key[0], key[1], initial=cfg.initial), key, vals, adaptive, conds, cfg, ti
            )
        )
    cvs = [t["cv"] for t in out_tasks if t["cv"] is not None]
    cv_ses = [t["cv_se"] for t in out_tasks if t.get("cv_se") is not None]
    doc: dict[str, Any] = {
        "partner": cfg.partner,
        "tasks": out_tasks,
        "cv": float(np.mean(cvs)) if cvs else None,
        "cv_se": float(np.sqrt(np.sum(np.square(cv_ses))) / len(cv_ses)) if cv_ses else None,
        "config": {
            "runs": cfg.runs,
            "episodes": cfg.episodes,
            "thresholds": list(cfg.thresholds),
            "start": cfg.start,
            "initial": cfg.initial,
            "seed": cfg.seed,
            "sources": library.labels(),
            "learning": cfg.learning,
            "protocol": cfg.protocol.to_dict(),
        },
    }
    if all("robot_control" in t and "human_control" in t for t in out_tasks):
        diffs = [t["robot_minus_human"] for t in out_tasks]
        doc["robot_vs_human"] = count_tasks([d["mean"] for d in diffs], [d["se"] for d in diffs])
        doc["robot_at_least_human"] = doc["robot_vs_human"]["k"]
    return doc


def _cv(means: np.ndarray) -> float | None:
    m = float(means.mean())
    return float(means.std(ddof=1)) / abs(m) if m and len(means) > 1 else None


def _task_entry(task, key, vals, adaptive, conds, cfg: SweepConfig, ti: int) -> dict:
    means = vals.mean(axis=0)
    m, sd = float(means.mean()), float(means.std(ddof=1)) if len(means) > 1 else 0.0
    entry = {
        "task": list(key),
        "label": task.task_label(),
        "conditions": [
            {
                "eps_sugg": es,
                "eps_acc": ea,
                "mean": float(means[ci]),
                "std": float(vals[:, ci].std()),
                "se": _se(vals[:, ci]),
            }
            for ci, (es, ea) in enumerate(conds)
        ],
        "mean": m,
        "std_across_conditions": sd,
        "cv": sd / abs(m) if m else None,
    }
    if cfg.runs > 1 and len(conds) > 1:  # bootstrap over runs (the conditions stay paired)
        rng = np.random.default_rng(round_seed(cfg.seed, 5000 + ti))
        draws = [_cv(vals[rng.integers(cfg.runs, size=cfg.runs)].mean(axis=0))
                 for _ in range(BOOTSTRAP)]  # fmt: skip
        boot = [b for b in draws if b is not None]
        entry["cv_se"] = float(np.std(boot, ddof=1)) if len(boot) > 1 else None
    if cfg.adaptive:
        entry["adaptive"] = {"mean": float(adaptive.mean()), "std": float(adaptive.std()),
                             "se": _se(adaptive)}  # fmt: skip
    for name, c in (("robot_control", ROBOT_CONTROL), ("human_control", HUMAN_CONTROL)):
        if c in conds:
            entry[name] = float(means[conds.index(c)])
            entry[f"{name}_se"] = _se(vals[:, conds.index(c)])
    if ROBOT_CONTROL in conds and HUMAN_CONTROL in conds:
        d = vals[:, conds.index(ROBOT_CONTROL)] - vals[:, conds.index(HUMAN_CONTROL)]
        entry["robot_minus_human"] = {"mean": float(d.mean()), "se": _se(d),
                                      "outcome": outcome(float(d.mean()), _se(d))}  # fmt: skip
    return entry


def _pair_count(a: dict, b: dict, ctrl: str) -> dict:
    """``ctrl`` control: partner a's mean ≥ partner b's per task (independent runs)."""
    ta, tb = a["tasks"], b["tasks"]
    d = [x[ctrl] - y[ctrl] for x, y in zip(ta, tb, strict=True)]
    se = [math.hypot(x[f"{ctrl}_se"], y[f"{ctrl}_se"]) for x, y in zip(ta, tb, strict=True)]
    return count_tasks(d, se)


def control_tables(docs: Sequence[dict]) -> dict:
    """Tables 1–4: robot vs human control per partner, and partner vs partner per control, with
    standard errors; ``counts``: each "k of n tasks" with its SE and wins / ties / losses."""
    by = {d["partner"]: d for d in docs}
    tables = {}
    counts = {}
    for p, d in by.items():
        tables[f"control_{p}"] = {
            "robot": [t.get("robot_control") for t in d["tasks"]],
            "human": [t.get("human_control") for t in d["tasks"]],
            "robot_se": [t.get("robot_control_se") for t in d["tasks"]],
            "human_se": [t.get("human_control_se") for t in d["tasks"]],
        }
        if "robot_vs_human" in d:
            counts[f"robot_vs_human_{p}"] = d["robot_vs_human"]
    for ctrl in ("robot_control", "human_control"):
        tables[f"partners_{ctrl}"] = {p: [t.get(ctrl) for t in d["tasks"]] for p, d in by.items()}
        if "rational" in by and "random" in by:
            counts[f"rational_vs_random_{ctrl}"] = _pair_count(by["rational"], by["random"], ctrl)
    tables["counts"] = counts
    return tables


def _count_text(c: dict) -> str:
    return (f"{c['k']}/{c['n']} tasks (SE {c['k_se']:.1f}; at {c['margin_se']:g} SE: "
            f"{c['wins']} wins, {c['ties']} ties, {c['losses']} losses)")  # fmt: skip


def format_tables(docs: Sequence[dict]) -> str:
    """Tables 1–4 of §6.2.1: control (robot 0/0 vs human 10/10) per partner, partner vs partner;
    each mean with its standard error below it."""
    by = {d["partner"]: d for d in docs}
    labels = [t["label"] for t in docs[0]["tasks"]]
    head = f"{'partner':<14} {'control':<7} " + " ".join(f"{x:>7}" for x in labels)
    lines = []

    def row(p, ctrl):
        ts = by[p]["tasks"]
        vals = [t.get(f"{ctrl}_control") for t in ts]
        ses = [t.get(f"{ctrl}_control_se", float("nan")) for t in ts]
        return [
            f"{p:<14} {ctrl:<7} " + " ".join(f"{v:7.0f}" for v in vals),
            f"{'':<14} {'± SE':<7} " + " ".join(f"{v:7.1f}" for v in ses),
        ]

    paper_no = {"random": 1, "rational": 2}
    for p in sorted(by, key=lambda p: paper_no.get(p, 9)):
        d = by[p]
        c = d.get("robot_vs_human") or count_tasks(
            [t["robot_control"] - t["human_control"] for t in d["tasks"]], [0.0] * len(labels)
        )
        title = f"Table {paper_no[p]}" if p in paper_no else "Extra table"
        lines += [
            f"{title}: {p} partner — robot control >= human on {_count_text(c)}",
            head,
            *row(p, "robot"),
            *row(p, "human"),
            "",
        ]
    if len(by) >= 2:
        tables = control_tables(docs)["counts"]
        for no, ctrl in ((3, "robot"), (4, "human")):
            lines += [f"Table {no}: dominant {ctrl}", head]
            for p in by:
                lines += row(p, ctrl)
            c = tables.get(f"rational_vs_random_{ctrl}_control")
            if c:
                lines.append(f"rational >= random on {_count_text(c)}")
            lines.append("")
    return "\n".join(lines)


def format_sweep(doc: dict) -> str:
    lines = [
        f"threshold sweep, {doc['partner']} partner ({doc['config']['runs']} runs), "
        f"local value {doc['config'].get('protocol', {}).get('local_value', '?')}",
        f"{'task':>7} {'mean':>8} {'std':>6} {'cv':>6} {'robot':>8} {'human':>8} {'r-h':>7} "
        f"{'SE':>5} {'':>4} {'adapt.':>8}",
    ]
    nan = float("nan")
    for t in doc["tasks"]:
        ad = t.get("adaptive", {}).get("mean")
        rh = t.get("robot_minus_human", {})
        lines.append(
            f"{t['label']:>7} {t['mean']:8.1f} {t['std_across_conditions']:6.1f} "
            f"{100 * (t['cv'] or 0):5.1f}% {t.get('robot_control', nan):8.1f} "
            f"{t.get('human_control', nan):8.1f} {rh.get('mean', nan):7.1f} "
            f"{rh.get('se', nan):5.1f} {rh.get('outcome', ''):>4} "
            f"{ad if ad is not None else nan:8.1f}"
        )
    if doc["cv"] is not None:
        se = doc.get("cv_se")
        se_text = f" (SE {100 * se:.1f} %)" if se is not None else ""
        lines.append(
            f"coefficient of variation across the conditions: {100 * doc['cv']:.1f} %{se_text} "
            "(paper: 7.4 %)"
        )
    if "robot_vs_human" in doc:
        lines.append(f"robot control (0/0) >= human control (10/10) on "
                     f"{_count_text(doc['robot_vs_human'])}")  # fmt: skip
    return "\n".join(lines)


def plot_sweep(docs: Sequence[dict], path) -> object:
    """Fig. 10: per task the mean over the 16 conditions, error bars their standard deviation."""

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4), dpi=120)
    labels = [t["label"] for t in docs[0]["tasks"]]
    x = np.arange(len(labels))
    w = 0.8 / len(docs)
    for i, d in enumerate(docs):
        m = [t["mean"] for t in d["tasks"]]
        sd = [t["std_across_conditions"] for t in d["tasks"]]
        ax.bar(x + (i - (len(docs) - 1) / 2) * w, m, w, yerr=sd, capsize=3, label=d["partner"])
    ax.set_xticks(x, labels)
    ax.set_xlabel("test task (wind, dryness)")
    ax.set_ylabel("average accumulated reward")
    ax.set_title("team reward across 16 threshold settings (bars: std across settings)", fontsize=9)
    ax.legend(fontsize=8)
    from perturb_robot.experiments.plots import save_figure

    return save_figure(fig, path)


__all__ = [
    "PARTNER_TYPES",
    "SweepConfig",
    "control_tables",
    "count_tasks",
    "format_sweep",
    "plot_sweep",
    "sweep_comm",
]
