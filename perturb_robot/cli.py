"""``perturb-robot``: the command line.

Subcommands import what they need when they run, so ``--help`` and the light commands stay fast
and the heavy layers (MuJoCo tabletop, hardware) load only for the commands that use them. Every
command that produces results prints them and, with ``--json PATH``, writes them as JSON.
Errors in the input exit with status 2 and one line naming the bad value.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from perturb_robot import __version__
from perturb_robot.errors import PerturbRobotError

EXIT_USAGE = 2
PARTNER_CHOICES = ("rational", "semi-rational", "random", "noisy-rational")  # team.partners
DEFAULT_HIDDEN = (1, 5, 100, 500)  # = learning.params.RBDIST_HIDDEN, kept here so --help is fast


def _bar(desc: str, total: int, unit: str = "run"):
    """Progress on stderr: a bar on a terminal, else a line every 10 s and at the end."""
    from perturb_robot.progress import progress

    return progress(desc, total, unit=unit)


def _write_json(path: str | None, doc: dict) -> None:
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".part")
        tmp.write_text(json.dumps(doc, indent=1))
        os.replace(tmp, p)
        print(f"wrote {p}")


def _finish(args: argparse.Namespace, result, plot=None) -> int:
    """Write ``--json`` and, given a plot function, ``--plot``."""
    _write_json(args.json, result)
    if plot is not None and getattr(args, "plot", None):
        print(f"wrote {plot(result, args.plot)}")
    return 0


def _tasks(domain: str, texts: Sequence[str] | None) -> list[tuple] | None:
    from perturb_robot.domains import parse_task

    return None if not texts else [parse_task(domain, t) for t in texts]


# -- train -----------------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace) -> int:
    import time

    from perturb_robot.domains import make_task
    from perturb_robot.experiments.compare import default_sources
    from perturb_robot.learning import train_library
    from perturb_robot.learning.params import TRAIN_EPISODES
    from perturb_robot.learning.warmup import warm_up

    keys = _tasks(args.domain, args.tasks)
    tasks = (
        default_sources(args.domain) if keys is None else [make_task(args.domain, k) for k in keys]
    )
    episodes = TRAIN_EPISODES[args.domain] if args.episodes is None else args.episodes
    warm_up()
    bar = _bar("training sources", len(tasks))
    t0 = time.perf_counter()
    lib = train_library(tasks, episodes, seed=args.seed, progress=lambda i: bar.update(1))
    bar.close()
    seconds = time.perf_counter() - t0
    path = lib.save(args.out)
    print(
        f"{args.domain} library: {', '.join(lib.labels())}; {episodes:,} episodes each, "
        f"seed {args.seed}, {seconds:.1f} s → {path}"
    )
    _write_json(
        args.json,
        {
            "library": str(path),
            "domain": args.domain,
            "tasks": lib.labels(),
            "episodes": episodes,
            "seed": args.seed,
            "seconds": seconds,
        },
    )
    return 0


# -- compare ---------------------------------------------------------------------------------
def cmd_compare(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.compare import CompareConfig, compare, format_table
    from perturb_robot.learning import QLibrary

    cfg = CompareConfig(
        domain=args.domain,
        tasks=_tasks(args.domain, args.tasks) or [],
        runs=args.runs,
        episodes=args.episodes,
        train_episodes=args.train_episodes,
        eval_episodes=args.eval_episodes,
        start=args.start,
        eval_mode=args.eval_mode,
        hidden=tuple(args.hidden),
        algorithms=tuple(args.algorithms),
        seed=args.seed,
    )
    library = QLibrary.load(args.library, domain=args.domain) if args.library else None
    if library is None:
        print(
            f"training the {args.domain} source library ({cfg.train_episodes:,} episodes each)…",
            file=sys.stderr,
        )
    bar = None

    def progress(n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = _bar(f"{args.domain} runs", cfg.runs)
        bar.update(n)

    result = compare(cfg, library, jobs=args.jobs, progress=progress)
    if bar is not None:
        bar.close()
    print(format_table(result))
    _write_json(args.json, result)
    if args.plot:
        from perturb_robot.experiments.plots import plot_compare

        print(f"wrote {plot_compare(result, args.plot)}")
    return 0


# -- reproduce -------------------------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.reproduce import reproduce

    bars = []

    def factory(label: str, total: int):
        bar = _bar(label, total)
        bars.append(bar)
        return lambda n: bar.update(n)

    profile = "quick" if args.quick else "paper"
    doc = reproduce(
        args.out,
        profile=profile,
        seed=args.seed,
        jobs=args.jobs,
        alternatives=not args.no_alternatives,
        progress_factory=factory,
    )
    for bar in bars:
        bar.close()
    print((Path(args.out) / "report.md").read_text())
    print(f"wrote {args.out}/report.md, reproduce.json, fire.png, grid.png")
    _write_json(args.json, doc)
    return 0


# -- bench -----------------------------------------------------------------------------------
def cmd_bench(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.bench import CASES, format_bench, run_bench

    def counting(bar):
        # told as each item starts: count the one before as finished, name the one running
        started = []

        def progress(name: str) -> None:
            if started:
                bar.update(1)
            started.append(name)
            bar.set_postfix_str(name)

        def close() -> None:
            bar.update(1 if started else 0)
            bar.close()

        return progress, close

    if args.scaling:
        from perturb_robot.experiments.bench import (
            SCALING_HIDDEN,
            SCALING_K,
            SCALING_N,
            SCALING_SAMPLES,
            format_scaling,
            plot_scaling,
            run_scaling,
        )

        total = len(SCALING_N) + len(SCALING_K) + len(SCALING_SAMPLES) + len(SCALING_HIDDEN)
        progress, close = counting(_bar("bench --scaling", total, unit="point"))
        out = run_scaling(repeats=args.repeats, progress=progress)
        close()
        print(format_scaling(out))
        return _finish(args, out, plot_scaling)
    if args.plot:
        print("perturb-robot bench: error: --plot needs --scaling", file=sys.stderr)
        return EXIT_USAGE

    try:  # the MuJoCo layer adds its measures when it is installed
        from perturb_robot.tabletop.bench import register_all

        register_all()
    except ImportError:
        pass

    names = args.only or list(CASES)
    progress, close = counting(_bar("bench", len(names) + (not args.no_compile), unit="case"))
    out = run_bench(
        names, repeats=args.repeats, compile_times=not args.no_compile, progress=progress
    )
    close()
    print(format_bench(out))
    _write_json(args.json, out)
    return 0


# -- team: session, sweep-comm, study, analyze -----------------------------------------------
def _colearning_kw(args: argparse.Namespace) -> dict:
    kw = {}
    if getattr(args, "quick", False):
        kw.update(offline_episodes=100_000, round_episodes=50_000)
    for name in ("offline_episodes", "round_episodes", "decision_episodes"):
        v = getattr(args, name, None)
        if v is not None:
            kw[name] = v
    if getattr(args, "test_tasks", None):
        kw["test_tasks"] = tuple(_tasks("fire", args.test_tasks))
    return kw


def cmd_session(args: argparse.Namespace) -> int:
    from perturb_robot.team.colearning import CoLearningConfig, check_condition
    from perturb_robot.team.session import SimulatedIO, run_session, test_rewards

    check_condition(args.condition)
    path = Path(args.log_dir) / f"{args.participant}.jsonl"
    if path.exists() and not args.resume:
        print(
            f"perturb-robot session: error: {path} exists: add --resume to continue it, or "
            "choose another --participant",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.resume and not path.exists():
        print(
            f"perturb-robot session: error: nothing to resume: {path} does not exist",
            file=sys.stderr,
        )
        return EXIT_USAGE
    cfg = CoLearningConfig(condition=args.condition, **_colearning_kw(args))
    emulator = None
    if args.io == "hardware":
        io, emulator = _hardware_io(args)
    elif args.partner:
        from perturb_robot.team.partners import make_partner

        io = SimulatedIO(
            make_partner(args.partner), seed=args.seed, echo=print if args.echo else None
        )
    else:
        from perturb_robot.team.console import ConsoleIO

        io = ConsoleIO()
    if args.embodiment == "tabletop" and args.io != "hardware":
        from perturb_robot.tabletop.embodiment import TabletopIO  # MuJoCo loads only when asked

        io = TabletopIO(io, video=args.video)
    try:
        res = run_session(
            args.participant,
            args.condition,
            io,
            path,
            cfg=cfg,
            seed=args.seed,
            thresholds={"eps_sugg": args.eps_sugg, "eps_acc": args.eps_acc},
            practice=not args.no_practice,
            resume=args.resume,
            progress=lambda msg: print(f"robot: {msg}…", file=sys.stderr),
        )
    finally:
        if hasattr(io, "close"):
            io.close()
        if emulator is not None:
            emulator.stop()
    tests = test_rewards(res)
    print(
        f"{args.participant} ({args.condition}): "
        + ", ".join(f"{k} {v:g}" for k, v in tests.items())
        + f"; log {path}"
    )
    _write_json(
        args.json,
        {
            "participant": args.participant,
            "condition": args.condition,
            "log": str(path),
            "team_rewards": res.team_rewards,
        },
    )
    return 0


def _hardware_io(args: argparse.Namespace):
    """The board (``--port URL``, or ``emulator`` for one in this process), speech in and out,
    and, with ``--embodiment tabletop``, the robot's presses on the MuJoCo table."""
    from perturb_robot.hardware.link import BoardLink
    from perturb_robot.hardware.session_io import (
        HardwareIO,
        SpokenPartner,
        microphone_voice,
        scripted_voice,
    )
    from perturb_robot.hardware.speech.recognizer import make_recognizer
    from perturb_robot.hardware.speech.tts import Speaker

    if not args.port:
        raise PerturbRobotError("--io hardware needs --port URL (or --port emulator)")
    emulator = None
    url = args.port
    if url == "emulator":
        from perturb_robot.hardware.emulator import Emulator

        emulator = Emulator().start()
        url = emulator.url
    link = BoardLink(url)
    link.open()
    recognizer = make_recognizer("auto", args.vosk_model)
    speaker = Speaker(play=not args.partner)
    if args.partner:
        from perturb_robot.team.partners import make_partner

        voice = scripted_voice(make_partner(args.partner), recognizer)
    else:
        voice = microphone_voice(recognizer)
    press = None
    if args.partner:
        if emulator is None:
            raise PerturbRobotError("a simulated partner presses its buttons on --port emulator")
        press = lambda fire: emulator.press("H", fire)  # noqa: E731
    tabletop = None
    if args.embodiment == "tabletop":
        from perturb_robot.tabletop.embodiment import TabletopIO
        from perturb_robot.team.session import SimulatedIO

        tabletop = TabletopIO(SimulatedIO(SpokenPartner(voice)), video=args.video)
    io = HardwareIO(
        link,
        SpokenPartner(voice, say=speaker.say),
        speaker=speaker,
        tabletop=tabletop,
        press_hook=press,
    )
    return io, emulator


def cmd_sweep_comm(args: argparse.Namespace) -> int:
    from perturb_robot.domains.fire import TEST_TASKS
    from perturb_robot.experiments.compare import default_sources
    from perturb_robot.experiments.sweep import (
        SweepConfig,
        control_tables,
        format_sweep,
        format_tables,
        plot_sweep,
        sweep_comm,
    )
    from perturb_robot.learning import QLibrary, train_library

    tasks = _tasks("fire", args.tasks) or list(TEST_TASKS)
    cfgs = [
        SweepConfig(partner=p, tasks=tasks, runs=args.runs, episodes=args.episodes, seed=args.seed)
        for p in args.partner
    ]
    if args.library:
        lib = QLibrary.load(args.library, domain="fire")
    else:
        print("training the fire source library (400,000 episodes each)…", file=sys.stderr)
        lib = train_library(default_sources("fire"), 400_000, seed=args.seed)
    docs = []
    for c in cfgs:
        bar = _bar(f"sweep {c.partner}", len(c.tasks) * c.runs)
        docs.append(sweep_comm(c, lib, progress=bar.update))
        bar.close()
        print(format_sweep(docs[-1]))
    print(format_tables(docs))
    out = docs[0] if len(docs) == 1 else {"partners": docs, "tables": control_tables(docs)}
    _write_json(args.json, out)
    if args.plot:
        print(f"wrote {plot_sweep(docs, args.plot)}")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.analysis import analyze, format_analysis, plot_analysis
    from perturb_robot.experiments.study import run_study

    kw = _colearning_kw(args)
    n = args.participants * 3
    bar = _bar("synthetic participants", n)
    paths = run_study(
        args.out,
        participants=args.participants,
        partner=args.partner,
        cfg_kw=kw,
        seed=args.seed,
        jobs=args.jobs,
        progress=bar.update,
    )
    bar.close()
    result = analyze(paths)
    print(format_analysis(result))
    print(f"logs in {args.out}")
    return _finish(args, result, plot_analysis)


def cmd_analyze(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.analysis import analyze, format_analysis, plot_analysis

    paths = []
    for p in args.logs:
        q = Path(p)
        paths += sorted(q.glob("*.jsonl")) if q.is_dir() else [q]
    result = analyze(paths)
    print(format_analysis(result))
    return _finish(args, result, plot_analysis)


def cmd_demo(args: argparse.Namespace) -> int:
    from perturb_robot.domains import parse_task

    task = parse_task("fire", args.task)
    from perturb_robot.tabletop.demo import run_demo  # MuJoCo loads only for this command

    summary = run_demo(
        args.out,
        task=task,
        partner=args.partner,
        seed=args.seed,
        progress=lambda msg: print(f"demo: {msg}", file=sys.stderr),
    )
    for st in summary["steps"]:
        print(
            f"{st['state']} robot {st['robot_action']:>4} (pressed: "
            f"{st['robot_press_registered']}), partner {st['human_action']:>4} (pressed: "
            f"{st['human_press_registered']}) -> {st['next_state']} r={st['reward']:g}"
        )
    print(
        f"team reward {summary['team_reward']:g}; {summary['video_frames']} frames; lights "
        f"matched the MDP after every step: {summary['lights_match_state']}; "
        f"{summary['seconds']['total']:.1f} s"
    )
    print(f"wrote {args.out}/demo.mp4, still.png, summary.json")
    _write_json(args.json, summary)
    return 0


def cmd_hear(args: argparse.Namespace) -> int:
    from perturb_robot.hardware.speech.hear import (
        main as hear_main,  # speech loads only for this command
    )

    argv = [*args.files, *(["--engine", args.engine] if args.engine else [])]
    argv += ["--vosk-model", args.vosk_model] if args.vosk_model else []
    argv += ["--json", args.json] if args.json else []
    return hear_main(argv)


def cmd_hardware(args: argparse.Namespace) -> int:
    from perturb_robot.hardware.selftest import selftest

    report = selftest(
        args.port,
        buttons=not args.no_buttons,
        button_timeout=args.button_timeout,
        prompt=lambda msg: print(msg, flush=True),
    )
    hs = report["handshake"]
    print(
        f"board at {args.port}: protocol {hs['proto']}, firmware {hs['fw_version']}, "
        f"{hs['nfires']} fires"
    )
    print(
        f"lights: {report['lights']['patterns']} patterns, "
        f"{len(report['lights']['mismatched'])} mismatched"
    )
    print(f"ping: p50 {report['ping_ms']['p50']:.1f} ms, max {report['ping_ms']['max']:.1f} ms")
    if report["buttons"]:
        missing = [k for k, v in report["buttons"].items() if not v]
        print("buttons: all ten registered" if not missing else f"buttons missing: {missing}")
    print("self-test passed" if report["ok"] else "self-test FAILED")
    _write_json(args.json, report)
    return 0 if report["ok"] else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="perturb-robot",
        description="Perturbation training for human-robot teams (AdaPT, PRQL, PRQL-RBDist).",
    )
    p.add_argument("--version", action="version", version=f"perturb-robot {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def domain_arg(sp):
        sp.add_argument("--domain", choices=("fire", "grid"), default="fire")

    t = sub.add_parser("train", help="learn the source tasks' Q library and save it")
    domain_arg(t)
    t.add_argument(
        "--tasks",
        nargs="+",
        metavar="T",
        help="source tasks, fire W,D or grid goal ROW,COL (default: the paper's)",
    )
    t.add_argument("--episodes", type=int, help="episodes per source (paper: 400000 / 1000000)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="library file to write (.npz)")
    t.add_argument("--json", metavar="PATH")
    t.set_defaults(func=cmd_train)

    c = sub.add_parser("compare", help="Figs. 6/8: AdaPT vs PRQL vs PRQL-RBDist vs Q-learning")
    domain_arg(c)
    c.add_argument(
        "--tasks",
        nargs="+",
        metavar="T",
        help="test tasks, fire W,D or grid goal ROW,COL (default: the shipped set)",
    )
    c.add_argument("--runs", type=int, default=5, help="independent runs (paper: 50; default 5)")
    c.add_argument("--episodes", type=int, help="test episodes K (paper: 2000 fire, 5000 grid)")
    c.add_argument(
        "--train-episodes", type=int, help="episodes per source task (paper: 400000 / 1000000)"
    )
    c.add_argument(
        "--eval-episodes", type=int, default=100, help="greedy executions scoring each learned Q"
    )
    c.add_argument(
        "--start",
        choices=("random", "task"),
        default="random",
        help="where test-phase episodes start (docs/readings.md)",
    )
    c.add_argument(
        "--eval-mode",
        choices=("frozen", "online"),
        default="frozen",
        help="score while still learning (online) or with Q frozen",
    )
    c.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=list(DEFAULT_HIDDEN),
        help="PRQL-RBDist hidden-unit counts",
    )
    c.add_argument(
        "--algorithms",
        nargs="+",
        default=["adapt", "prql", "prql_rbdist", "q_learning"],
        choices=("adapt", "prql", "prql_rbdist", "q_learning"),
    )
    c.add_argument("--library", metavar="LIB", help="a library from `train` (default: train one)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel runs (results identical to --jobs 1)",
    )
    c.add_argument("--json", metavar="PATH")
    c.add_argument("--plot", metavar="PNG")
    c.set_defaults(func=cmd_compare)

    r = sub.add_parser("reproduce", help="§5 in one go: both domains, figures, report, JSON")
    r.add_argument("--out", default="out/reproduce", metavar="DIR")
    r.add_argument("--quick", action="store_true", help="a few minutes instead of the paper's runs")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    r.add_argument(
        "--no-alternatives",
        action="store_true",
        help="skip measuring the evaluation-semantics alternatives",
    )
    r.add_argument("--json", metavar="PATH", help="also write the JSON here")
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="speed beside the paper's figures")
    b.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--no-compile", action="store_true", help="skip the cold/warm compile measure")
    b.add_argument("--scaling", action="store_true", help="cost growth: AdaPT vs N, K; RBDist "
                   "vs samples, hidden units; fitted log-log exponents")  # fmt: skip
    b.add_argument("--plot", metavar="PNG", help="with --scaling: the log-log plot")
    b.add_argument("--json", metavar="PATH")
    b.set_defaults(func=cmd_bench)

    se = sub.add_parser(
        "session", help="§7.2: a participant session at the keyboard (or simulated)"
    )
    se.add_argument("--participant", required=True, metavar="ID")
    se.add_argument(
        "--condition",
        required=True,
        choices=("perturbation-adapt", "perturbation-q", "procedural-q"),
    )
    se.add_argument(
        "--partner",
        choices=PARTNER_CHOICES,
        help="replace the person with a simulated partner (a synthetic participant)",
    )
    se.add_argument("--log-dir", default="logs", metavar="DIR", help="where ID.jsonl is written")
    se.add_argument("--resume", action="store_true", help="continue an interrupted session")
    se.add_argument("--eps-sugg", type=float, default=5.0, help="suggestion threshold ε_sugg")
    se.add_argument("--eps-acc", type=float, default=5.0, help="acceptance threshold ε_acc")
    se.add_argument("--no-practice", action="store_true", help="skip the two practice rounds")
    se.add_argument(
        "--quick",
        action="store_true",
        help="fewer simulated episodes (100,000 offline, 50,000 per round)",
    )
    se.add_argument("--seed", type=int, default=0)
    se.add_argument("--echo", action="store_true", help="print a simulated session's steps")
    se.add_argument(
        "--io",
        choices=("console", "hardware"),
        default="console",
        help="hardware: the board's lights and buttons, speech in and out",
    )
    se.add_argument("--port", metavar="URL", help="the board (pyserial URL, or 'emulator')")
    se.add_argument("--vosk-model", metavar="DIR", help="use vosk with this model for speech")
    se.add_argument(
        "--embodiment",
        choices=("none", "tabletop"),
        default="none",
        help="tabletop: every step pressed on the MuJoCo table (lights mirror it)",
    )
    se.add_argument("--video", metavar="MP4", help="with --embodiment tabletop: record it")
    se.add_argument("--json", metavar="PATH")
    se.set_defaults(func=cmd_session)

    sw = sub.add_parser("sweep-comm", help="§6.2.1: thresholds {0,2,5,10}² × partner (Fig. 10)")
    sw.add_argument(
        "--partner",
        nargs="+",
        default=["random"],
        choices=PARTNER_CHOICES,
    )
    sw.add_argument("--tasks", nargs="+", metavar="W,D", help="test tasks (default: the ten)")
    sw.add_argument("--runs", type=int, default=10, help="runs per condition (paper: 50)")
    sw.add_argument("--episodes", type=int, default=2000, help="AdaPT episodes before each run")
    sw.add_argument("--library", metavar="LIB", help="a fire library from `train`")
    sw.add_argument("--seed", type=int, default=0)
    sw.add_argument("--json", metavar="PATH")
    sw.add_argument("--plot", metavar="PNG")
    sw.set_defaults(func=cmd_sweep_comm)

    st = sub.add_parser("study", help="§7–8 with synthetic participants, then the analysis")
    st.add_argument("--participants", type=int, default=12, help="per condition (paper: 12)")
    st.add_argument(
        "--partner",
        default="semi-rational",
        choices=PARTNER_CHOICES,
    )
    st.add_argument("--out", default="out/study", metavar="DIR", help="where the logs go")
    st.add_argument("--quick", action="store_true", help="fewer simulated episodes")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    st.add_argument("--json", metavar="PATH")
    st.add_argument("--plot", metavar="PNG")
    st.set_defaults(func=cmd_study)

    de = sub.add_parser("demo", help="the main job: train, then a test task on the MuJoCo table")
    de.add_argument("--out", default="out/demo", metavar="DIR")
    de.add_argument("--task", default="9,2", metavar="W,D", help="the test task (default 9,2)")
    de.add_argument(
        "--partner",
        default="rational",
        choices=PARTNER_CHOICES,
    )
    de.add_argument("--seed", type=int, default=0)
    de.add_argument("--json", metavar="PATH", help="also write the summary here")
    de.set_defaults(func=cmd_demo)

    he = sub.add_parser("hear", help="recognize spoken commands in WAV files (offline speech)")
    he.add_argument("files", nargs="+", metavar="FILE.wav")
    he.add_argument("--engine", choices=("pocketsphinx", "vosk"))
    he.add_argument("--vosk-model", metavar="DIR", help="vosk model (or $VOSK_MODEL_PATH)")
    he.add_argument("--json", metavar="PATH")
    he.set_defaults(func=cmd_hear)

    hw = sub.add_parser("hardware", help="the real table: selftest")
    hw_sub = hw.add_subparsers(dest="hardware_command", required=True, metavar="ACTION")
    st_ = hw_sub.add_parser("selftest", help="handshake, every light pattern, ping, each button")
    st_.add_argument("--port", required=True, metavar="URL", help="any pyserial URL")
    st_.add_argument("--no-buttons", action="store_true", help="skip the button prompts")
    st_.add_argument("--button-timeout", type=float, default=10.0, metavar="S")
    st_.add_argument("--json", metavar="PATH")
    st_.set_defaults(func=cmd_hardware)

    an = sub.add_parser("analyze", help="reward, Likert and suggestion statistics from logs")
    an.add_argument("logs", nargs="+", metavar="LOG", help="log files or directories of them")
    an.add_argument("--json", metavar="PATH")
    an.add_argument("--plot", metavar="PNG")
    an.set_defaults(func=cmd_analyze)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except PerturbRobotError as exc:
        print(f"perturb-robot {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
