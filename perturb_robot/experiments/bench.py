"""Speed benchmarks, each beside the paper's figure (§5.1.2, §5.2, §7.2) and the project's target.

Every case times a real call of the public API on a library learned with the paper's episode
counts, after the kernels are compiled; the median over ``repeats`` is reported. Compilation is
measured separately in fresh interpreters: ``compile_cold`` with an empty numba cache,
``compile_warm`` with the cache the cold run left.

Other layers register extra cases with :func:`register` (the tabletop adds its physics cases).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from perturb_robot.errors import InvalidParameterError, check_positive_int


@dataclass(frozen=True)
class BenchCase:
    """One measure. ``setup(ctx)`` returns the zero-argument callable that is timed."""

    name: str
    what: str
    setup: Callable[[dict], Callable[[], object]]
    paper_seconds: float | None = None
    paper_note: str = ""
    target_seconds: float | None = None
    repeats: int | None = None
    warm: bool = True


CASES: dict[str, BenchCase] = {}


def register(case: BenchCase) -> BenchCase:
    if case.name in CASES:
        raise InvalidParameterError(f"benchmark {case.name!r} is already registered")
    CASES[case.name] = case
    return case


def _library(ctx: dict, domain: str):
    key = f"library_{domain}"
    if key not in ctx:
        from perturb_robot.experiments.compare import default_sources
        from perturb_robot.learning import train_library
        from perturb_robot.learning.params import TRAIN_EPISODES

        t0 = time.perf_counter()
        ctx[key] = train_library(default_sources(domain), TRAIN_EPISODES[domain], seed=0)
        ctx[f"{key}_seconds"] = time.perf_counter() - t0
    return ctx[key]


def _fire_task():
    from perturb_robot.domains import FireTask

    return FireTask(5, 5)


def _grid_task():
    from perturb_robot.domains import GridTask

    return GridTask((5, 9))


def _adapt_fire(ctx):
    from perturb_robot.learning import adapt

    lib, task, it = _library(ctx, "fire"), _fire_task(), iter(range(10**9))
    return lambda: adapt(task, lib.Q, 2000, seed=next(it))


def _adapt_grid(ctx):
    from perturb_robot.learning import adapt

    lib, task, it = _library(ctx, "grid"), _grid_task(), iter(range(10**9))
    return lambda: adapt(task, lib.Q, 5000, seed=next(it))


def _qlearn_fire(ctx):
    from perturb_robot.learning import q_learning

    lib, task, it = _library(ctx, "fire"), _fire_task(), iter(range(10**9))
    return lambda: q_learning(task, 200_000, Q=lib.Q[0].copy(), start="random", seed=next(it))


def _decision_fire(ctx):
    from perturb_robot.learning import adapt

    lib, task, it = _library(ctx, "fire"), _fire_task(), iter(range(10**9))
    return lambda: adapt(task, lib.Q, 1500, library_local=lib.Q_local.copy(), seed=next(it))


def _decision_budget_fire(ctx):
    from perturb_robot.learning import adapt

    lib, task, it = _library(ctx, "fire"), _fire_task(), iter(range(10**9))
    return lambda: adapt(task, lib.Q, DECISION_EPISODES, library_local=lib.Q_local.copy(),
                         seed=next(it))  # fmt: skip


#: The robot's decision budget (issue 13): this many AdaPT fire episodes inside the paper's
#: 250 ms human reaction time (§7.2), i.e. <= 2.5 µs per episode.
DECISION_EPISODES = 100_000


def _rbdist(domain: str, hidden: int):
    def setup(ctx):
        from perturb_robot.learning import prql_rbdist
        from perturb_robot.learning.params import RBDIST_SAMPLES, TEST_EPISODES

        lib = _library(ctx, domain)
        task = _fire_task() if domain == "fire" else _grid_task()
        n, k, it = RBDIST_SAMPLES[domain], TEST_EPISODES[domain], iter(range(10**9))
        return lambda: prql_rbdist(
            task, lib.tasks, lib.Q, k, n_hidden=hidden, n_samples=n, seed=next(it),
            threads=RBDIST_THREADS,
        )  # fmt: skip

    return setup


#: PRQL-RBDist's source RBMs are independent: the bench trains and scores as many at a time as
#: this process has cores (the same RBMs and errors as one at a time; compare's runs use one each).
RBDIST_THREADS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1


register(
    BenchCase(
        "adapt_fire_2000",
        "AdaPT, 3 source Q's, 2,000 fire episodes",
        _adapt_fire,
        0.575,
        "§5.1.2",
        0.015,
    )
)
register(
    BenchCase(
        "adapt_grid_5000",
        "AdaPT, 4 source Q's, 5,000 grid episodes",
        _adapt_grid,
        2.259,
        "§5.2",
        0.060,
    )
)
register(
    BenchCase(
        "qlearn_fire_200000",
        "200,000 Q-learning fire episodes (co-learning catch-up)",
        _qlearn_fire,
        10.0,
        "§7.2: 10–50 s",
        1.0,
        repeats=3,
    )
)
register(
    BenchCase(
        "decision_fire_1500",
        "1,500 AdaPT episodes: the robot's decision budget",
        _decision_fire,
        0.25,
        "§7.2: 250 ms reaction time",
        0.010,
    )
)
register(
    BenchCase(
        "decision_budget_fire",
        f"{DECISION_EPISODES:,} AdaPT fire episodes (3 Q's and local Q's) in the reaction time",
        _decision_budget_fire,
        0.25,
        "§7.2: 250 ms reaction time",
        0.25,
        repeats=7,
    )
)
register(
    BenchCase(
        "rbdist_fire_500",
        f"PRQL-RBDist, 500 hidden units (RBMs trained and scored {RBDIST_THREADS} at a time), "
        "2,000 fire episodes",
        _rbdist("fire", 500),
        77.79,
        "§5.1.2",
        3.9,
        repeats=3,
    )
)
register(
    BenchCase(
        "rbdist_fire_1",
        f"PRQL-RBDist, 1 hidden unit ({RBDIST_THREADS} RBMs at a time), 2,000 fire episodes",
        _rbdist("fire", 1),
        1.573,
        "§5.1.2",
        1.573 / 20,
        repeats=3,
    )
)
register(
    BenchCase(
        "rbdist_grid_1",
        f"PRQL-RBDist, 1 hidden unit ({RBDIST_THREADS} RBMs at a time), 5,000 grid episodes",
        _rbdist("grid", 1),
        4.214,
        "§5.2",
        4.214 / 20,
        repeats=3,
    )
)
register(
    BenchCase(
        "rbdist_grid_500",
        f"PRQL-RBDist, 500 hidden units ({RBDIST_THREADS} RBMs at a time), 5,000 grid episodes",
        _rbdist("grid", 500),
        17.112,
        "§5.2",
        0.85,
        repeats=3,
    )
)


def _decision_comm_fire(ctx):
    from perturb_robot.team.colearning import CoLearningConfig, Robot
    from perturb_robot.team.exchange import communicate
    from perturb_robot.team.partners import Turn, make_partner
    from perturb_robot.team.protocol import FixedThresholds, joint_values

    lib, task = _library(ctx, "fire"), _fire_task()
    robot = Robot("perturbation-adapt", lib.Q[0], lib.Q_local[0])
    robot.Qs, robot.Qrs = lib.Q.copy(), lib.Q_local.copy()
    cfg, partner, th = CoLearningConfig(), make_partner("semi-rational"), FixedThresholds()
    s = task.initial_states()[0]
    rng, it = np.random.default_rng(0), iter(range(10**9))

    def step():
        k = next(it)
        robot.decide(task, s, 1500, cfg, seed=k)
        q = joint_values(robot.Q, s, task.n_actions)
        feas = task.feasible_actions(s)
        turn = Turn(s, q, feas, feas, rng, task.action_names)
        return communicate("robot" if k % 2 else "human", q, robot.Q_local[s], partner, turn, th)

    return step


register(
    BenchCase(
        "decision_comm_fire_1500",
        "test-time decision: 1,500 AdaPT episodes from the "
        "current state + one Human-Robot-Communicate exchange",
        _decision_comm_fire,
        0.25,
        "§7.2.2: 250 ms",
        0.010,
        repeats=21,
    )
)

CORE = tuple(CASES)

_COMPILE_SNIPPET = (
    "import time; t=time.perf_counter(); "
    "from perturb_robot.learning.warmup import warm_up; warm_up(); "
    "print(time.perf_counter()-t)"
)


def measure_compile(cache_dir: str | None = None) -> dict:
    """Seconds to import and compile every kernel in a fresh process: cold (empty numba cache)
    and warm (the cache the cold process wrote)."""
    with tempfile.TemporaryDirectory(prefix="perturb-robot-bench-") as tmp:
        env = {**os.environ, "PERTURB_ROBOT_CACHE": cache_dir or tmp}
        out = {}
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-c", _COMPILE_SNIPPET],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            out[label] = {
                "process_seconds": time.perf_counter() - t0,
                "warm_up_seconds": float(proc.stdout.strip().splitlines()[-1]),
            }
    return out


def run_bench(
    names: Sequence[str] | None = None,
    *,
    repeats: int = 5,
    compile_times: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run the named cases (all registered ones by default) → ``{"results": [...], ...}``."""
    from perturb_robot.learning.warmup import warm_up

    repeats = check_positive_int("repeats", repeats)
    names = list(CASES) if names is None else list(dict.fromkeys(names))  # each once
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise InvalidParameterError(
            f"unknown benchmark(s) {unknown}: expected some of {', '.join(CASES)}"
        )
    warm_up()
    ctx: dict = {}
    results = []
    for name in names:
        case = CASES[name]
        if progress:
            progress(name)
        fn = case.setup(ctx)
        if case.warm:
            fn()  # first call: any lazy compile or allocation outside the timing
        times, cpu, metrics = [], [], {}
        for _ in range(case.repeats or repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            got = fn()
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            if isinstance(got, dict) and "bench_metrics" in got:
                metrics = got["bench_metrics"]
        sec = float(np.median(times))
        row = {
            "name": name,
            "what": case.what,
            "seconds": sec,
            "min_seconds": float(min(times)),
            # this process's CPU time: on a shared machine, wall time also counts other jobs
            "cpu_seconds": float(np.median(cpu)),
            "load": os.getloadavg()[0],
            "repeats": len(times),
            "paper_seconds": case.paper_seconds,
            "paper_note": case.paper_note,
            "target_seconds": case.target_seconds,
            "meets_target": None if case.target_seconds is None else sec <= case.target_seconds,
            "speedup_vs_paper": None if case.paper_seconds is None else case.paper_seconds / sec,
            **metrics,
        }
        results.append(row)
    out: dict = {"results": results, "machine": machine_info()}
    out["library_training_seconds"] = {
        k.removeprefix("library_").removesuffix("_seconds"): v
        for k, v in ctx.items()
        if k.endswith("_seconds")
    }
    if compile_times:
        if progress:
            progress("compile")
        out["compile"] = measure_compile()
    return out


def machine_info() -> dict:
    import platform

    import numba

    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
    }


def format_seconds(x: float | None) -> str:
    """Seconds for a person: "4.8 ms" below a second, "1.26 s" above; "—" for none."""
    if x is None:
        return "—"
    return f"{x * 1e3:.1f} ms" if x < 1 else f"{x:.2f} s"


def format_bench(out: dict) -> str:
    lines = [
        f"{'name':<24} {'measured':>11} {'cpu':>10} {'paper':>10} {'target':>10}  {'ok':<4} "
        "speed-up"
    ]
    for r in out["results"]:
        ok = {None: "", True: "yes", False: "NO"}[r["meets_target"]]
        sp = "" if r["speedup_vs_paper"] is None else f"{r['speedup_vs_paper']:,.0f}×"
        fs = format_seconds
        lines.append(
            f"{r['name']:<24} {fs(r['seconds']):>11} {fs(r.get('cpu_seconds')):>10} "
            f"{fs(r['paper_seconds']):>10} {fs(r['target_seconds']):>10}  {ok:<4} {sp}"
        )
    loads = [r["load"] for r in out["results"] if "load" in r]
    if loads:
        lines.append(f"load average while measuring: {min(loads):.1f}–{max(loads):.1f} "
                     f"on {out.get('machine', {}).get('cpus', '?')} CPUs")  # fmt: skip
    if "compile" in out:
        c = out["compile"]
        lines.append(
            f"first process (empty cache): {c['cold']['process_seconds']:.1f} s; "
            f"later processes (cached): {c['warm']['process_seconds']:.1f} s"
        )
    return "\n".join(lines)


# -- cost growth (bench --scaling) ------------------------------------------------------------
#: AdaPT: library sizes N (at K = 2,000) and episode counts K (at N = 3), fire task.
SCALING_N = (3, 6, 12, 24)
SCALING_K = (1000, 2000, 4000, 8000)
#: RBDist (train the source RBMs + score the target), fire: samples (at 100 hidden units) and
#: hidden units (at 5,000 samples).
SCALING_SAMPLES = (1250, 2500, 5000, 10000)
SCALING_HIDDEN = (5, 25, 100, 500)
SCALING_BASE = {"K": 2000, "N": 3, "samples": 5000, "hidden": 100}


def fit_exponent(x: Sequence[float], y: Sequence[float]) -> dict:
    """Least-squares fits of log y = b log x + log a (``exponent`` b, ``coefficient`` a) and of
    y = c + d x (``fixed_seconds`` c, ``seconds_per_unit`` d: a fixed cost beside a linear one
    shows as a log-log exponent below 1)."""
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    b, log_a = np.polyfit(np.log(xa), np.log(ya), 1)
    d, c = np.polyfit(xa, ya, 1)
    return {
        "exponent": float(b),
        "coefficient": float(np.exp(log_a)),
        "fixed_seconds": float(c),
        "seconds_per_unit": float(d),
    }


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds of ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def _series(name: str, param: str, values, make, repeats: int, progress) -> dict:
    points = []
    for v in values:
        if progress:
            progress(f"{name} {param}={v}")
        fn = make(v)
        fn()  # a first call outside the timing (compile, allocation)
        wall, cpu = _time(fn, repeats)
        points.append({param: v, "seconds": wall, "cpu_seconds": cpu})
    xs = [p[param] for p in points]
    return {
        "name": name,
        "param": param,
        "points": points,
        "fit": fit_exponent(xs, [p["seconds"] for p in points]),
        "fit_cpu": fit_exponent(xs, [p["cpu_seconds"] for p in points]),
    }


def run_scaling(
    *,
    n_values: Sequence[int] = SCALING_N,
    k_values: Sequence[int] = SCALING_K,
    sample_values: Sequence[int] = SCALING_SAMPLES,
    hidden_values: Sequence[int] = SCALING_HIDDEN,
    repeats: int = 3,
    rbdist_repeats: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Time AdaPT against the library size N and the episodes K, and RBDist against its samples
    and hidden units (fire task, the paper's library), and fit each log-log exponent. A library
    of N > 3 repeats the three learned source Q's."""
    from perturb_robot.learning import adapt
    from perturb_robot.learning.rbdist import rbdist_errors, train_source_rbms
    from perturb_robot.learning.warmup import warm_up

    repeats = check_positive_int("repeats", repeats)
    rbdist_repeats = check_positive_int("rbdist_repeats", rbdist_repeats)
    for label, vals in (("N", n_values), ("K", k_values), ("samples", sample_values),
                        ("hidden", hidden_values)):  # fmt: skip
        if len(vals) < 2 or any(int(v) != v or v < 1 for v in vals):
            raise InvalidParameterError(
                f"{label} values {list(vals)}: need at least two positive integers to fit"
            )
    warm_up()
    ctx: dict = {}
    lib, task = _library(ctx, "fire"), _fire_task()
    base = SCALING_BASE

    def adapt_n(n: int):
        Q = np.concatenate([lib.Q] * -(-n // len(lib.Q)))[:n]
        it = iter(range(10**9))
        return lambda: adapt(task, Q, base["K"], seed=next(it))

    def adapt_k(k: int):
        it = iter(range(10**9))
        return lambda: adapt(task, lib.Q[: base["N"]], k, seed=next(it))

    def rbdist(samples: int, hidden: int):
        it = iter(range(10**9))

        def run():
            seed = next(it)
            rbms = train_source_rbms(lib.tasks, samples, hidden, seed=seed)
            return rbdist_errors(task, rbms, samples, seed=seed + 1)

        return run

    series = [
        _series("adapt", "N", n_values, adapt_n, repeats, progress),
        _series("adapt", "K", k_values, adapt_k, repeats, progress),
        _series("rbdist", "samples", sample_values,
                lambda n: rbdist(n, base["hidden"]), rbdist_repeats, progress),
        _series("rbdist", "hidden", hidden_values,
                lambda h: rbdist(base["samples"], h), rbdist_repeats, progress),
    ]  # fmt: skip
    return {
        "series": series,
        "fixed": dict(base),
        "library_training_seconds": ctx.get("library_fire_seconds"),
        "machine": machine_info(),
        "load": os.getloadavg()[0],
    }


_UNITS = {"N": "library Q", "K": "episode", "samples": "sample", "hidden": "hidden unit"}


def format_scaling(out: dict) -> str:
    """One line per series: the points and the fitted exponent (wall and CPU time)."""
    fixed = out["fixed"]
    held = {
        "N": f"K={fixed['K']:,}",
        "K": f"N={fixed['N']}",
        "samples": f"{fixed['hidden']} hidden",
        "hidden": f"{fixed['samples']:,} samples",
    }
    lines = []
    for s in out["series"]:
        pts = ", ".join(f"{p[s['param']]:,}: {format_seconds(p['seconds'])}" for p in s["points"])
        f = s["fit"]
        lines.append(
            f"{s['name']:<6} vs {s['param']:<7} ({held[s['param']]}): exponent "
            f"{f['exponent']:.2f} (cpu {s['fit_cpu']['exponent']:.2f}); linear fit "
            f"{format_seconds(f['fixed_seconds'])} + {f['seconds_per_unit'] * 1e6:,.1f} µs per "
            f"{_UNITS[s['param']]}  [{pts}]"
        )
    lines.append(f"load average {out['load']:.1f} on {out['machine']['cpus']} CPUs")
    return "\n".join(lines)


def plot_scaling(out: dict, path) -> object:
    """Log-log panels, one per series, with the fitted power law."""
    from perturb_robot.experiments.plots import _pyplot, save_figure

    plt = _pyplot()
    series = out["series"]
    fig, axes = plt.subplots(1, len(series), figsize=(3.2 * len(series), 3.2), dpi=120)
    for ax, s in zip(np.atleast_1d(axes), series, strict=True):
        x = np.array([p[s["param"]] for p in s["points"]], dtype=float)
        y = np.array([p["seconds"] for p in s["points"]])
        ax.loglog(x, y, "o", color="#1b9e77" if s["name"] == "adapt" else "#d95f02")
        f = s["fit"]
        xs = np.geomspace(x.min(), x.max(), 50)
        ax.loglog(xs, f["coefficient"] * xs ** f["exponent"], "-", color="black", lw=0.8,
                  label=f"slope {f['exponent']:.2f}")  # fmt: skip
        ax.set_xticks(x, [f"{int(v):,}" for v in x])
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel(s["param"])
        ax.set_ylabel("seconds")
        ax.set_title("AdaPT" if s["name"] == "adapt" else "RBDist", fontsize=9)
        ax.legend(fontsize=8)
    return save_figure(fig, path)
