"""§6.2.1: team performance across communication thresholds and partner types (Fig. 10, Tables
1–4).

For each test task, run and threshold condition (ε_sugg, ε_acc ∈ {0, 2, 5, 10}, and the adaptive
rule) the robot adapts its library with AdaPT for K test episodes *with the simulated partner in
the loop* — every learning step is a Human-Robot-Communicate exchange (§6.1; ``learning="alone"``
learns without the partner, as in §5) — then executes the task once with the partner,
communicating every step (:func:`~perturb_robot.team.colearning.play_round`). All conditions of a
run share their random seeds (common random numbers), so they differ only by what the protocol
decides. Reported per task: each condition's mean
reward over runs; the mean and standard deviation across the 16 conditions; their coefficient of
variation (std / |mean|; the paper: 7.4 % averaged over tasks); robot control (0, 0) vs human
control (10, 10).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import TEST_TASKS
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.adapt import adapt
from perturb_robot.learning.library import QLibrary
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.team.colearning import CoLearningConfig, Robot, Round, play_round, round_seed
from perturb_robot.team.compiled import adapt_with_partner
from perturb_robot.team.partners import PARTNER_TYPES, make_partner
from perturb_robot.team.protocol import AdaptiveThresholds, FixedThresholds, check_threshold

THRESHOLDS = (0.0, 2.0, 5.0, 10.0)
LEARNING_MODES = ("with_partner", "alone")
ROBOT_CONTROL = (0.0, 0.0)
HUMAN_CONTROL = (10.0, 10.0)


@dataclass
class SweepConfig:
    partner: str = "random"
    tasks: list[tuple] = field(default_factory=lambda: list(TEST_TASKS))
    runs: int = 50
    episodes: int = 2000
    thresholds: tuple[float, ...] = THRESHOLDS
    adaptive: bool = True
    learning: str = "with_partner"
    start: str = "random"
    seed: int = 0
    params: QParams = field(default_factory=QParams)
    transfer: TransferParams = field(default_factory=TransferParams)

    def __post_init__(self) -> None:
        make_partner(self.partner)  # validates
        self.tasks = [tuple(t) for t in self.tasks]
        for t in self.tasks:
            FireTask(*t)
        self.runs = check_positive_int("runs", self.runs)
        self.episodes = check_positive_int("episodes", self.episodes)
        self.thresholds = tuple(check_threshold("threshold", x) for x in self.thresholds)
        if self.learning not in LEARNING_MODES:
            raise InvalidParameterError(
                f"learning={self.learning!r}: expected one of {', '.join(LEARNING_MODES)}"
            )

    def conditions(self) -> list[tuple[float, float]]:
        return [(a, b) for a in self.thresholds for b in self.thresholds]


def _play(task, Qs, Qrs, active, partner_kind, th, seed, params) -> float:
    robot = Robot("perturbation-adapt", Qs[0], Qrs[0], n_variants=len(Qs))
    robot.Qs, robot.Qrs, robot.active = Qs.copy(), Qrs.copy(), active
    cfg = CoLearningConfig(condition="perturbation-adapt", params=params)
    rnd = Round("sweep", 1, (int(task.wind), int(task.dryness)), active)
    steps = play_round(
        task, robot, make_partner(partner_kind), rnd, cfg, model=task, seed=seed, thresholds=th
    )
    return float(sum(s.reward for s in steps))


def _init_kwargs(th) -> dict:
    if isinstance(th, FixedThresholds):
        return {"eps_sugg": th.eps_sugg, "eps_acc": th.eps_acc}
    return {"eps_max": th.eps_max, "scale": th.scale, "rate": th.rate}


def sweep_comm(
    cfg: SweepConfig, library: QLibrary, *, progress: Callable[[int], None] | None = None
) -> dict:
    """Run the sweep; returns the JSON-ready result (see module docstring)."""
    if library.Q_local is None:
        raise ValueError("the sweep needs a library with local Q(s, a_r) (train with local=True)")
    conds = cfg.conditions()
    out_tasks = []
    for ti, key in enumerate(cfg.tasks):
        task = FireTask(*key)
        vals = np.zeros((cfg.runs, len(conds)))
        adaptive = np.zeros(cfg.runs)
        for r in range(cfg.runs):
            learn_seed = round_seed(cfg.seed, ti, r)
            play_seed = round_seed(cfg.seed, 1000 + ti, r)
            shared = None
            if cfg.learning == "alone":
                shared = adapt(
                    task,
                    library.Q,
                    cfg.episodes,
                    library_local=library.Q_local,
                    start=cfg.start,
                    params=cfg.params,
                    transfer=cfg.transfer,
                    seed=learn_seed,
                )
            ths = [FixedThresholds(es, ea) for es, ea in conds]
            if cfg.adaptive:
                ths.append(AdaptiveThresholds())
            for ci, th in enumerate(ths):
                res = shared
                if res is None:
                    res = adapt_with_partner(
                        task,
                        library.Q,
                        library.Q_local,
                        make_partner(cfg.partner),
                        th,
                        cfg.episodes,
                        start=cfg.start,
                        params=cfg.params,
                        transfer=cfg.transfer,
                        seed=learn_seed,
                    )
                    th = type(th)(**_init_kwargs(th))  # fresh state for the execution
                v = _play(
                    task,
                    res.library,
                    res.library_local,
                    res.index,
                    cfg.partner,
                    th,
                    play_seed,
                    cfg.params,
                )
                if ci < len(conds):
                    vals[r, ci] = v
                else:
                    adaptive[r] = v
            if progress:
                progress(1)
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
                }
                for ci, (es, ea) in enumerate(conds)
            ],
            "mean": m,
            "std_across_conditions": sd,
            "cv": sd / abs(m) if m else None,
        }
        if cfg.adaptive:
            entry["adaptive"] = {"mean": float(adaptive.mean()), "std": float(adaptive.std())}
        for name, c in (("robot_control", ROBOT_CONTROL), ("human_control", HUMAN_CONTROL)):
            if c in conds:
                entry[name] = float(means[conds.index(c)])
        out_tasks.append(entry)
    cvs = [t["cv"] for t in out_tasks if t["cv"] is not None]
    doc = {
        "partner": cfg.partner,
        "tasks": out_tasks,
        "cv": float(np.mean(cvs)) if cvs else None,
        "config": {
            "runs": cfg.runs,
            "episodes": cfg.episodes,
            "thresholds": list(cfg.thresholds),
            "start": cfg.start,
            "seed": cfg.seed,
            "sources": library.labels(),
            "learning": cfg.learning,
        },
    }
    if all("robot_control" in t and "human_control" in t for t in out_tasks):
        doc["robot_at_least_human"] = int(
            sum(t["robot_control"] >= t["human_control"] for t in out_tasks)
        )
    return doc


def control_tables(docs: Sequence[dict]) -> dict:
    """Tables 1–4: robot vs human control per partner, and partner vs partner per control."""
    by = {d["partner"]: d for d in docs}
    tables = {}
    for p, d in by.items():
        tables[f"control_{p}"] = {
            "robot": [t.get("robot_control") for t in d["tasks"]],
            "human": [t.get("human_control") for t in d["tasks"]],
        }
    for ctrl in ("robot_control", "human_control"):
        tables[f"partners_{ctrl}"] = {p: [t.get(ctrl) for t in d["tasks"]] for p, d in by.items()}
    return tables


def format_tables(docs: Sequence[dict]) -> str:
    """Tables 1–4 of §6.2.1: control (robot 0/0 vs human 10/10) per partner, partner vs partner."""
    by = {d["partner"]: d for d in docs}
    labels = [t["label"] for t in docs[0]["tasks"]]
    head = f"{'partner':<14} {'control':<7} " + " ".join(f"{x:>7}" for x in labels)
    lines = []

    def row(p, ctrl):
        vals = [t.get(f"{ctrl}_control") for t in by[p]["tasks"]]
        return f"{p:<14} {ctrl:<7} " + " ".join(f"{v:7.0f}" for v in vals)

    paper_no = {"random": 1, "rational": 2}
    for p in sorted(by, key=lambda p: paper_no.get(p, 9)):
        d = by[p]
        k = sum(t["robot_control"] >= t["human_control"] for t in d["tasks"])
        title = f"Table {paper_no[p]}" if p in paper_no else "Extra table"
        lines += [
            f"{title}: {p} partner — robot control >= human on {k}/{len(labels)} tasks",
            head,
            row(p, "robot"),
            row(p, "human"),
            "",
        ]
    if len(by) >= 2:
        for no, ctrl in ((3, "robot"), (4, "human")):
            lines += [f"Table {no}: dominant {ctrl}", head] + [row(p, ctrl) for p in by] + [""]
    return "\n".join(lines)


def format_sweep(doc: dict) -> str:
    lines = [
        f"threshold sweep, {doc['partner']} partner ({doc['config']['runs']} runs)",
        f"{'task':>7} {'mean':>8} {'std':>6} {'cv':>6} {'robot':>8} {'human':>8} {'adapt.':>8}",
    ]
    for t in doc["tasks"]:
        ad = t.get("adaptive", {}).get("mean")
        lines.append(
            f"{t['label']:>7} {t['mean']:8.1f} {t['std_across_conditions']:6.1f} "
            f"{100 * (t['cv'] or 0):5.1f}% {t.get('robot_control', float('nan')):8.1f} "
            f"{t.get('human_control', float('nan')):8.1f} "
            f"{ad if ad is not None else float('nan'):8.1f}"
        )
    if doc["cv"] is not None:
        lines.append(
            f"coefficient of variation across the conditions: {100 * doc['cv']:.1f} % "
            "(paper: 7.4 %)"
        )
    if "robot_at_least_human" in doc:
        lines.append(
            f"robot control (0/0) >= human control (10/10) on "
            f"{doc['robot_at_least_human']}/{len(doc['tasks'])} tasks"
        )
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
    "format_sweep",
    "plot_sweep",
    "sweep_comm",
]
