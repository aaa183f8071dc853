"""``perturb-robot``: the command line.

Subcommands import what they need when they run, so ``--help`` and the light commands stay fast
and the heavy layers (MuJoCo tabletop, hardware) load only for the commands that use them. Every
command that produces results prints them and, with ``--json PATH``, writes them as JSON.
Every output path (``--json``, ``--plot``, ``--out``, ...) is checked before the work starts and
written atomically (:mod:`perturb_robot.outputs`): no output replaces an input of the command, a
participant's log or a robot checkpoint. Every error, in the arguments or later, ends in one
line on stderr and exit status 2 (130 when interrupted): :func:`main` is the one place that
maps them.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from perturb_robot import __version__
from perturb_robot.errors import PerturbRobotError, check_positive_int
from perturb_robot.experiments.config import CompareConfig, FitConfig, SweepConfig
from perturb_robot.options import add_options, from_args
from perturb_robot.options import parse_seed as _seed
from perturb_robot.parsing import EXIT_USAGE, OneLineParser
from perturb_robot.team.config import CoLearningConfig
from perturb_robot.vocabulary import DOMAINS, FITTED_PREFIX, INITIAL_MODES
from perturb_robot.vocabulary import PARTNER_TYPES as PARTNER_CHOICES

EXIT_ABORTED = 3  # session: the participant's input closed (or Ctrl-C); the log is resumable
EXIT_INTERRUPTED = 130

#: --quick for session and study: fewer simulated episodes (a rehearsal, not a study).
QUICK = {"offline_episodes": 100_000, "round_episodes": 50_000}
#: serve --quick: a rehearsal of the station in minutes.
SERVE_QUICK = {"offline_episodes": 20_000, "round_episodes": 5_000, "decision_episodes": 200}


PARTNER_METAVAR = "TYPE|fitted:P.json"
ACOUSTIC_MODEL_HELP = (
    "pocketsphinx's acoustic model: its parameter files from DIR (as the speech adapt command "
    "writes), or none for pocketsphinx's own, trained on recorded speech (default: adapted to "
    "the benchmark's tuning voices; hardware/speech/README.md)"
)
SECOND_OPINION_HELP = (
    "moonshine (default): a command that Moonshine tiny-en, listening to the same audio, also "
    "heard is believed at any confidence, others from 0.7; moonshine+net: the command network's "
    "too, others from 0.95, and one the two agree on where pocketsphinx is not believed (the "
    "rule chosen for the first network); none: pocketsphinx alone, from 0.6"
)


def _partner(text: str) -> str:
    """``--partner``: a simulated partner type, or ``fitted:P.json`` (the model checked now)."""
    if text in PARTNER_CHOICES:
        return text
    if text.startswith(FITTED_PREFIX):
        from perturb_robot.team.fitted import load_model

        try:
            load_model(text[len(FITTED_PREFIX) :])
        except PerturbRobotError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text
    raise argparse.ArgumentTypeError(
        f"{text!r} is not a partner: expected one of {', '.join(PARTNER_CHOICES)}, or "
        f"{FITTED_PREFIX}P.json (a model from perturb-robot fit-partner)"
    )


def _log_paths(logs: Sequence[str]) -> list[Path]:
    """Log files, and the ``*.jsonl`` in each folder given."""
    paths: list[Path] = []
    for p in logs:
        q = Path(p)
        paths += sorted(q.glob("*.jsonl")) if q.is_dir() else [q]
    return paths


def _bar(desc: str, total: int, unit: str = "run"):
    """Progress on stderr: a bar on a terminal, else a line every 10 s and at the end."""
    from perturb_robot.progress import progress

    return progress(desc, total, unit=unit)


class _Help(argparse.HelpFormatter):
    """Every option's help ends with its default, unless it says it or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS):
            return text
        if not action.option_strings:
            return text
        return text + " (default: %(default)s)"


class _Parser(OneLineParser):
    """argparse, with a usage error as one line (and exit status 2), defaults in --help."""

    def __init__(self, *a, **kw) -> None:
        kw.setdefault("formatter_class", _Help)
        super().__init__(*a, **kw)


def _write_json(path: str | None, doc: dict) -> None:
    if path:
        from perturb_robot.outputs import write_json

        print(f"wrote {write_json(path, doc)}")


def _check_outputs(
    args: argparse.Namespace,
    *,
    inputs: Iterable[str | os.PathLike] = (),
    extra: Iterable[tuple[str, str | os.PathLike | None, str | None]] = (),
    hint: str = "",
) -> None:
    """Refuse, before any work, a bad ``--json``/``--plot`` (and ``extra`` ``(option, path,
    kind)`` outputs): see :func:`perturb_robot.outputs.check_output`."""
    from perturb_robot.outputs import check_outputs

    plot = getattr(args, "plot", None)
    outs = [("--json", getattr(args, "json", None), "json"), ("--plot", plot, "figure"), *extra]
    check_outputs(outs, inputs=inputs, hint=hint)
    if plot is not None:
        from perturb_robot.experiments.plots import figure_format

        figure_format(plot)


def _check_out_dir(
    args: argparse.Namespace, files: dict[str, str] | None = None, what: str = "--out"
) -> list[tuple[str, Path, str]]:
    """Refuse a bad output folder; return its fixed files (name -> kind) as outputs for
    :func:`_check_outputs`."""
    from perturb_robot.outputs import check_output_dir

    out = check_output_dir(getattr(args, what.lstrip("-").replace("-", "_")), what=what)
    return [(what, out / name, kind) for name, kind in (files or {}).items()]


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
    from perturb_robot.learning.library import check_training, library_path
    from perturb_robot.learning.params import TRAIN_EPISODES
    from perturb_robot.learning.warmup import warm_up
    from perturb_robot.outputs import check_output

    if args.out == "" or Path(args.out).is_dir():  # refused as given, before .npz is appended
        check_output(args.out, what="--out")
    _check_outputs(args, extra=[("--out", library_path(args.out), "library")])
    keys = _tasks(args.domain, args.tasks)
    tasks = (
        default_sources(args.domain) if keys is None else [make_task(args.domain, k) for k in keys]
    )
    episodes = TRAIN_EPISODES[args.domain] if args.episodes is None else args.episodes
    episodes = check_training(tasks, episodes)  # before compiling or allocating anything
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
    from perturb_robot.experiments.compare import compare, format_table
    from perturb_robot.learning import QLibrary

    cfg = from_args(CompareConfig, args)
    check_positive_int("--jobs", args.jobs)  # before the library is trained
    _check_outputs(args, inputs=[args.library] if args.library else [])
    _connect_cluster(args)
    library = QLibrary.load(args.library, domain=cfg.domain) if args.library else None
    train_bar = None
    if library is None:
        from perturb_robot.experiments.compare import default_sources

        print(
            f"training the {cfg.domain} source library ({cfg.train_episodes:,} episodes each)…",
            file=sys.stderr,
        )
        train_bar = _bar(f"{cfg.domain} sources", len(default_sources(cfg.domain)), "source")
    bar = None

    def progress(n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = _bar(f"{cfg.domain} runs", cfg.runs)
        bar.update(n)

    result = compare(
        cfg, library, jobs=args.jobs, cluster=args.cluster, progress=progress,
        train_progress=(lambda _i: train_bar.update(1)) if train_bar else None,
    )  # fmt: skip
    for b in (train_bar, bar):
        if b is not None:
            b.close()
    print(format_table(result))
    from perturb_robot.experiments.plots import plot_compare

    return _finish(args, result, plot_compare)


# -- reproduce -------------------------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.reproduce import FILES as REPRODUCE_FILES
    from perturb_robot.experiments.reproduce import reproduce

    _check_outputs(args, extra=_check_out_dir(args, REPRODUCE_FILES))
    _connect_cluster(args)
    bars = []

    def factory(label: str, total: int, unit: str = "run"):
        bar = _bar(label, total, unit)
        bars.append(bar)
        return lambda n: bar.update(n)

    profile = "quick" if args.quick else "paper"
    doc = reproduce(
        args.out,
        profile=profile,
        seed=args.seed,
        jobs=args.jobs,
        cluster=args.cluster,
        alternatives=not args.no_alternatives,
        initial=args.initial,
        progress_factory=factory,
    )
    for bar in bars:
        bar.close()
    print((Path(args.out) / "report.md").read_text())
    print(f"wrote {args.out}/{', '.join(REPRODUCE_FILES)}")
    _write_json(args.json, doc)
    return 0


# -- bench -----------------------------------------------------------------------------------
def cmd_bench(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.bench import CASES, format_bench, run_bench

    def counting(bar):
        # told as each item starts: count the one before as finished, name the one running
        started: list[str] = []

        def progress(name: str) -> None:
            if started:
                bar.update(1)
            started.append(name)
            bar.set_postfix_str(name)

        def close() -> None:
            bar.update(1 if started else 0)
            bar.close()

        return progress, close

    if args.plot and not args.scaling:
        print("perturb-robot bench: error: --plot needs --scaling", file=sys.stderr)
        return EXIT_USAGE
    if args.only and args.scaling:
        print(
            f"perturb-robot bench: error: --only {' '.join(args.only)} picks bench measures; "
            "--scaling always runs its whole set (AdaPT vs N and K, RBDist vs samples and "
            "hidden units): give one or the other",
            file=sys.stderr,
        )
        return EXIT_USAGE
    _check_outputs(args)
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

    try:  # the MuJoCo layer and the station add their measures when they are installed
        from perturb_robot.tabletop.bench import register_all
        from perturb_robot.web.bench import register_all as register_web

        register_all()
        register_web()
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
def _colearning(args: argparse.Namespace, condition: str = "perturbation-adapt"):
    """The session's or study's :class:`CoLearningConfig`: its options, over ``--quick``."""
    return from_args(
        CoLearningConfig, args, base=QUICK if args.quick else None, condition=condition
    )


def _check_session_outputs(args: argparse.Namespace) -> None:
    """``--log-dir`` a folder (or creatable); ``--json``/``--video`` never the log or checkpoint."""
    from perturb_robot.outputs import CHECKPOINT_SUFFIX

    _check_out_dir(args, what="--log-dir")
    log = Path(args.log_dir) / f"{args.participant}.jsonl"
    _check_outputs(
        args,
        inputs=[log, log.with_name(log.name + CHECKPOINT_SUFFIX)],
        extra=[("--video", getattr(args, "video", None), "video")],
    )


def cmd_session(args: argparse.Namespace) -> int:
    """A participant session. Exit 0 when it ran to its end, 2 on bad input (nothing written),
    3 (``EXIT_ABORTED``) when it stopped early (input closed): the log is valid, --resume."""
    from perturb_robot.team.colearning import CONDITIONS, check_condition
    from perturb_robot.team.log import (
        case_twin,
        case_twin_message,
        check_participant_id,
        set_aside,
        unfinished_header,
    )
    from perturb_robot.team.session import (
        SessionAborted,
        SimulatedIO,
        participant_log_path,
        run_session,
        test_rewards,
    )

    check_participant_id(args.participant)
    _check_session_outputs(args)
    path = participant_log_path(args.log_dir, args.participant)
    if not args.repair:
        if args.condition is None:
            raise PerturbRobotError(
                f"--condition is missing: expected one of {', '.join(CONDITIONS)}"
            )
        check_condition(args.condition)  # one line naming the valid ones
    if args.repair:
        if args.resume:
            raise PerturbRobotError("--repair and --resume exclude each other: repair first")
        moved = set_aside(path)
        print(
            f"moved the unusable log {path} (no complete header line) aside to {moved}, byte "
            "for byte; now start the session again (the same command without --repair)"
        )
        return 0
    twin = None if path.exists() else case_twin(path)
    if twin is not None:  # 'p01' beside 'P01': one participant (and one file on macOS/Windows)
        raise PerturbRobotError(case_twin_message(path, twin))
    if path.exists() and not args.resume:
        advice = unfinished_header(path)
        print(
            f"perturb-robot session: error: {advice}"
            if advice
            else f"perturb-robot session: error: {path} exists: add --resume to continue it, or "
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
    cfg = _colearning(args, args.condition)
    emulator = None
    embodiments: list = []
    if getattr(args, "video", None) and args.embodiment != "tabletop":
        raise PerturbRobotError("--video records the MuJoCo table: add --embodiment tabletop")
    speech = [f for f in ("--speech-engine", "--vosk-model", "--acoustic-model", "--second-opinion",
                          "--port")
              if getattr(args, f[2:].replace("-", "_"), None) is not None]  # fmt: skip
    if args.io != "hardware" and speech:
        raise PerturbRobotError(
            f"{', '.join(speech)}: only with --io hardware (speech and the board)"
        )
    if args.embodiment == "tabletop":
        from perturb_robot.tabletop.embodiment import TabletopEmbodiment  # MuJoCo only if asked

        embodiments.append(TabletopEmbodiment(video=args.video))
    if args.io == "hardware":
        who, board, emulator = _hardware_io(args)
        embodiments += board
    elif args.partner:
        from perturb_robot.team.partners import make_partner

        who = SimulatedIO(
            make_partner(args.partner), seed=args.seed, echo=print if args.echo else None
        )
    else:
        from perturb_robot.team.console import ConsoleIO

        who = ConsoleIO()
    try:
        res = run_session(
            args.participant,
            args.condition,
            who,
            path,
            embodiments=embodiments,
            cfg=cfg,
            seed=args.seed,
            thresholds={"eps_sugg": args.eps_sugg, "eps_acc": args.eps_acc},
            practice=not args.no_practice,
            resume=args.resume,
            progress=lambda msg: print(f"robot: {msg}…", file=sys.stderr),
        )
    except SessionAborted as exc:
        print(
            f"perturb-robot session: aborted: {exc}; the log {path} is valid and ends with a "
            "'session aborted' event: continue it with --resume",
            file=sys.stderr,
        )
        return EXIT_ABORTED
    finally:
        for e in embodiments:
            e.close()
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


def _confirm_kinds(args: argparse.Namespace) -> tuple[str, ...]:
    """``--confirm``: all (default), none, or a comma list of command kinds to echo and confirm."""
    from perturb_robot.hardware.session_io import CONFIRM_KINDS

    text = getattr(args, "confirm", None) or "all"
    if text == "all":
        return tuple(CONFIRM_KINDS)
    if text == "none":
        return ()
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in CONFIRM_KINDS]
    if bad or not kinds:
        raise PerturbRobotError(
            f"--confirm {text!r}: expected all, none or a comma list of {', '.join(CONFIRM_KINDS)}"
        )
    return kinds


def _hardware_io(args: argparse.Namespace):
    """The person beside the board, heard (the participant), and the board and the robot's
    voice (embodiments): ``--port URL``, or ``emulator`` for a board in this process."""
    from perturb_robot.hardware.link import BoardLink
    from perturb_robot.hardware.session_io import (
        BoardEmbodiment,
        SpokenParticipant,
        SpokenPartner,
        VoiceEmbodiment,
        microphone_voice,
        scripted_voice,
    )
    from perturb_robot.hardware.speech.recognizer import (
        ADAPTED_MODEL,
        acoustic_model_arg,
        make_recognizer,
        second_opinion_arg,
    )
    from perturb_robot.hardware.speech.tts import Speaker

    if not args.port:
        raise PerturbRobotError("--io hardware needs --port URL (or --port emulator)")
    acoustic = (ADAPTED_MODEL if args.acoustic_model is None
                else acoustic_model_arg(args.acoustic_model))  # fmt: skip
    engine = args.speech_engine or "auto"
    second, net = second_opinion_arg(args.second_opinion, engine, "--speech-engine")
    emulator = None
    url = args.port
    if url == "emulator":
        from perturb_robot.hardware.emulator import Emulator

        emulator = Emulator().start()
        url = emulator.url
    link = BoardLink(url)
    link.open()
    recognizer = make_recognizer(
        engine, args.vosk_model, acoustic_model=acoustic, second_opinion=second, net_opinion=net
    )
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
    # TEMP (hardware/session_io.py is being changed on another branch): its callbacks are typed
    # to return None; their results are ignored, so Callable[..., object] is their true type.
    spoken = SpokenPartner(voice, say=speaker.say, confirm=_confirm_kinds(args),  # type: ignore[arg-type]
                           recognizer=recognizer.describe())  # fmt: skip
    board = BoardEmbodiment(link, press_hook=press)  # type: ignore[arg-type]
    return SpokenParticipant(spoken), [board, VoiceEmbodiment(speaker)], emulator


def cmd_sweep_comm(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.compare import default_sources
    from perturb_robot.experiments.sweep import (
        control_tables,
        format_sweep,
        format_tables,
        plot_sweep,
        sweep_comm,
    )
    from perturb_robot.learning import QLibrary, train_library

    _check_outputs(args, inputs=[args.library] if args.library else [])
    check_positive_int("--jobs", args.jobs)  # before the library is trained
    _connect_cluster(args)
    cfgs = [from_args(SweepConfig, args, partner=p) for p in args.partner]
    if args.library:
        lib = QLibrary.load(args.library, domain="fire")
    else:
        print("training the fire source library (400,000 episodes each)…", file=sys.stderr)
        sources = default_sources("fire")
        tbar = _bar("training sources", len(sources))
        lib = train_library(sources, 400_000, seed=cfgs[0].seed, progress=lambda _i: tbar.update(1))
        tbar.close()
    docs = []
    for c in cfgs:
        bar = _bar(f"sweep {c.partner}", len(c.tasks) * c.runs)
        docs.append(sweep_comm(c, lib, jobs=args.jobs, cluster=args.cluster, progress=bar.update))
        bar.close()
        print(format_sweep(docs[-1]))
    print(format_tables(docs))
    out = docs[0] if len(docs) == 1 else {"partners": docs, "tables": control_tables(docs)}
    return _finish(args, out, lambda _doc, path: plot_sweep(docs, path))


def cmd_study(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.analysis import analyze, format_analysis, plot_analysis
    from perturb_robot.experiments.study import run_study

    _check_outputs(args, extra=_check_out_dir(args))
    out = Path(args.out).resolve()
    for opt, value in (("--json", args.json), ("--plot", args.plot)):
        p = Path(value).resolve() if value else None
        if p is not None and (p == out or (p.parent == out and p.suffix in (".jsonl", ".npz"))):
            raise PerturbRobotError(
                f"{opt} {value!r} is where study writes its participants' logs ({out}): "
                "write it outside --out, or under another name"
            )
    _connect_cluster(args)
    cfg = _colearning(args)
    kw = {k: v for k, v in vars(cfg).items() if k != "condition"}
    n = args.participants * 3
    bar = _bar("synthetic participants", n)
    paths = run_study(
        args.out,
        participants=args.participants,
        partner=args.partner,
        cfg_kw=kw,
        seed=args.seed,
        jobs=args.jobs,
        cluster=args.cluster,
        progress=bar.update,
    )
    bar.close()
    result = analyze(paths)
    print(format_analysis(result))
    print(f"logs in {args.out}")
    return _finish(args, result, plot_analysis)


def cmd_analyze(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.analysis import analyze, format_analysis, plot_analysis

    paths = _log_paths(args.logs)
    _check_outputs(
        args,
        inputs=[*args.logs, *paths],
        hint=" (an option takes the word after it: put --json/--plot PATH after the logs)",
    )
    result = analyze(paths)
    print(format_analysis(result))
    return _finish(args, result, plot_analysis)


def cmd_fit_partner(args: argparse.Namespace) -> int:
    from perturb_robot.experiments.partner_fit import fit_partner, fit_summary, format_fit

    paths = _log_paths(args.logs)
    _check_outputs(
        args,
        inputs=[*args.logs, *paths],
        extra=[("--out", args.out, "json")],
        hint=" (an option takes the word after it: put --out/--json PATH after the logs)",
    )
    cfg = from_args(FitConfig, args)
    doc = fit_partner(paths, prior=cfg.prior)
    print(format_fit(doc))
    _write_json(args.out, doc)
    print(f"use it as --partner {FITTED_PREFIX}{args.out}")
    _write_json(args.json, fit_summary(doc, args.out))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from perturb_robot.domains import parse_task

    task = parse_task("fire", args.task)
    from perturb_robot.tabletop.demo import FILES as DEMO_FILES

    _check_outputs(args, extra=_check_out_dir(args, DEMO_FILES))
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
    print(f"wrote {args.out}/{', '.join(DEMO_FILES)}")
    _write_json(args.json, summary)
    return 0


def cmd_hear(args: argparse.Namespace) -> int:
    from perturb_robot.hardware.speech.hear import (
        main as hear_main,  # speech loads only for this command
    )

    if args.json != "-":
        _check_outputs(args, inputs=args.files)
    # each option as --name=VALUE and the files after "--": a value or a file name starting with
    # "-" is passed on as it is
    argv = [f"--engine={args.engine}"] if args.engine else []
    argv += [f"--vosk-model={args.vosk_model}"] if args.vosk_model else []
    argv += [f"--pad={args.pad}"] if args.pad is not None else []
    if args.acoustic_model is not None:  # checked here: one line, before any decoding
        from perturb_robot.hardware.speech.recognizer import acoustic_model_arg

        acoustic_model_arg(args.acoustic_model)
        argv += [f"--acoustic-model={args.acoustic_model}"]
    if args.second_opinion is not None:
        from perturb_robot.hardware.speech.recognizer import second_opinion_arg

        second_opinion_arg(args.second_opinion, args.engine or "auto")
        argv += [f"--second-opinion={args.second_opinion}"]
    argv += [f"--json={args.json}"] if args.json else []
    return hear_main([*argv, "--", *args.files])


def cmd_hardware(args: argparse.Namespace) -> int:
    import logging

    from perturb_robot.hardware.selftest import SelftestError, check_button_timeout, selftest

    check_button_timeout(args.button_timeout)
    _check_outputs(args)
    # the link's log (the protocol negotiated, a link going down) goes with the test's output on
    # stdout: stderr carries the one line of a failure
    logger = logging.getLogger("perturb_robot.hardware")
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("link: %(message)s"))
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        report = selftest(
            args.port,
            buttons=not args.no_buttons,
            button_timeout=args.button_timeout,
            prompt=lambda msg: print(msg, flush=True),
        )
    except SelftestError as err:  # the report says which stage failed and why; so does stderr
        _write_json(args.json, err.report)
        raise
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    hs = report["handshake"]
    boot = f", boot id {hs['boot_id']}" if hs["boot_id"] else ""
    print(
        f"board at {args.port}: protocol {hs['protocol']} negotiated (host speaks up to "
        f"{hs['host_protocol']}), firmware {hs['fw_version']}, {hs['nfires']} fires{boot}"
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


def cmd_serve(args: argparse.Namespace) -> int:
    from perturb_robot.web.app import serve

    cfg = from_args(CoLearningConfig, args, base=SERVE_QUICK if args.quick else None)
    serve(
        host=args.host,
        port=args.port,
        log_dir=args.log_dir,
        token=args.token,
        cfg={k: v for k, v in vars(cfg).items() if k != "condition"},
        embodiment=args.embodiment,
        board=args.board,
        voice=args.voice,
        announce=lambda m: print(m, flush=True),
    )
    return 0


def _connect_cluster(args: argparse.Namespace) -> None:
    """Reach ``--cluster`` before any work, so an unreachable one costs nothing."""
    if getattr(args, "cluster", None):
        from perturb_robot.executor import check_cluster, connect_ray

        cluster = check_cluster(args.cluster)
        if cluster is not None:
            connect_ray(cluster)


def _port(text: str) -> int:
    """``--port``: 1..65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number 1..65535") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value} is not a port number 1..65535")
    return value


def _jobs_arg(sp: argparse.ArgumentParser, what: str) -> None:
    sp.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help=f"parallel {what} (results identical to --jobs 1)")  # fmt: skip


def _result_args(sp: argparse.ArgumentParser, plot: bool = True) -> None:
    """``--json`` (every command that produces results) and ``--plot`` (those with a figure)."""
    sp.add_argument("--json", metavar="PATH", help="also write the results here, as JSON")
    if plot:
        sp.add_argument("--plot", metavar="PNG", help="draw the figure here (.png, .svg, ...)")


def _cluster_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--cluster",
        metavar="ray|ray://HOST:PORT",
        help="run the independent runs on a Ray cluster (pip install 'perturb-robot[cluster]'); "
        "results identical to a serial run",
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="perturb-robot",
        description="Perturbation training for human-robot teams (AdaPT, PRQL, PRQL-RBDist).",
    )
    p.add_argument("--version", action="version", version=f"perturb-robot {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def domain_arg(sp):
        sp.add_argument("--domain", choices=DOMAINS, default="fire", help="the task's domain")

    t = sub.add_parser("train", help="learn the source tasks' Q library and save it")
    domain_arg(t)
    t.add_argument(
        "--tasks",
        nargs="+",
        metavar="T",
        help="source tasks, fire W,D or grid goal ROW,COL (default: the paper's)",
    )
    t.add_argument("--episodes", type=int, help="episodes per source (paper: 400000 / 1000000)")
    t.add_argument("--seed", type=_seed, default=0, help="random seed >= 0 (default 0)")
    t.add_argument("--out", required=True, help="library file to write (.npz)")
    _result_args(t, plot=False)
    t.set_defaults(func=cmd_train)

    c = sub.add_parser("compare", help="Figs. 6/8: AdaPT vs PRQL vs PRQL-RBDist vs Q-learning")
    add_options(c, CompareConfig, defaults={"runs": 5})
    c.add_argument("--library", metavar="LIB", help="a library from `train` (default: train one)")
    _jobs_arg(c, "runs")
    _result_args(c)
    _cluster_arg(c)
    c.set_defaults(func=cmd_compare)

    r = sub.add_parser("reproduce", help="§5 in one go: both domains, figures, report, JSON")
    r.add_argument("--out", default="out/reproduce", metavar="DIR", help="where the report goes")
    r.add_argument("--quick", action="store_true", help="a few minutes instead of the paper's runs")
    r.add_argument("--seed", type=_seed, default=0, help="random seed >= 0 (default 0)")
    _jobs_arg(r, "runs")
    r.add_argument(
        "--no-alternatives",
        action="store_true",
        help="skip measuring the evaluation-semantics alternatives",
    )
    r.add_argument(
        "--initial",
        choices=INITIAL_MODES,
        help="fire: each test task's own initial state (default) or one for all (docs/readings.md)",
    )
    r.add_argument("--json", metavar="PATH", help="also write the JSON here")
    _cluster_arg(r)
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="speed beside the paper's figures")
    b.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    b.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="timings per measure that has no count of its own (the median is reported)",
    )
    b.add_argument("--no-compile", action="store_true", help="skip the cold/warm compile measure")
    b.add_argument("--scaling", action="store_true", help="cost growth: AdaPT vs N, K; RBDist "
                   "vs samples, hidden units; fitted log-log exponents")  # fmt: skip
    b.add_argument("--plot", metavar="PNG", help="with --scaling: the log-log plot")
    _result_args(b, plot=False)
    b.set_defaults(func=cmd_bench)

    se = sub.add_parser(
        "session", help="§7.2: a participant session at the keyboard (or simulated)"
    )
    se.add_argument(
        "--participant",
        required=True,
        metavar="ID",
        help="1-64 letters, digits, '-' or '_' (a name, not a path); exit 3 = aborted session",
    )
    se.add_argument(
        "--condition",
        help="perturbation-adapt, perturbation-q or procedural-q (required except with --repair)",
    )
    se.add_argument(
        "--partner",
        type=_partner,
        metavar=PARTNER_METAVAR,
        help="replace the person with a simulated partner (a synthetic participant): "
        f"{', '.join(PARTNER_CHOICES)}, or fitted:P.json from fit-partner",
    )
    se.add_argument("--log-dir", default="logs", metavar="DIR", help="where ID.jsonl is written")
    se.add_argument("--resume", action="store_true", help="continue an interrupted session")
    se.add_argument(
        "--repair",
        action="store_true",
        help="move a log whose header was never completely written aside (no byte deleted)",
    )
    se.add_argument("--eps-sugg", type=float, default=5.0, help="suggestion threshold ε_sugg")
    se.add_argument("--eps-acc", type=float, default=5.0, help="acceptance threshold ε_acc")
    se.add_argument("--no-practice", action="store_true", help="skip the two practice rounds")
    se.add_argument(
        "--quick",
        action="store_true",
        help="fewer simulated episodes (100,000 offline, 50,000 per round)",
    )
    se.add_argument(
        "--seed", type=_seed, default=0, help="random seed, an integer >= 0 (default 0)"
    )
    se.add_argument("--echo", action="store_true", help="print a simulated session's steps")
    se.add_argument(
        "--io",
        choices=("console", "hardware"),
        default="console",
        help="hardware: the board's lights and buttons, speech in and out",
    )
    se.add_argument("--port", metavar="URL", help="the board (pyserial URL, or 'emulator')")
    se.add_argument("--speech-engine", choices=("pocketsphinx", "commandnet", "vosk", "auto"),
                    help="the recognizer (default auto: vosk when a model is configured, else "
                    "pocketsphinx; commandnet: the command network)")  # fmt: skip
    se.add_argument("--vosk-model", metavar="DIR", help="use vosk with this model for speech")
    se.add_argument("--acoustic-model", metavar="DIR|none", help=ACOUSTIC_MODEL_HELP)
    se.add_argument(
        "--second-opinion", metavar="moonshine|moonshine+net|none", help=SECOND_OPINION_HELP
    )
    se.add_argument(
        "--confirm",
        default="all",
        metavar="all|none|KINDS",
        help="speech: echo what was heard and use it only after a yes — all commands (default), "
        "none, or a comma list of suggest, update, accept, reject",
    )
    se.add_argument(
        "--embodiment",
        choices=("none", "tabletop"),
        default="none",
        help="tabletop: every step pressed on the MuJoCo table (lights mirror it)",
    )
    se.add_argument("--video", metavar="MP4", help="with --embodiment tabletop: record it")
    _result_args(se, plot=False)
    add_options(se, CoLearningConfig)
    se.set_defaults(func=cmd_session)

    sw = sub.add_parser("sweep-comm", help="§6.2.1: thresholds {0,2,5,10}² × partner (Fig. 10)")
    sw.add_argument(
        "--partner",
        nargs="+",
        default=["random"],
        type=_partner,
        metavar=PARTNER_METAVAR,
        help="simulated partners, one sweep each: "
        f"{', '.join(PARTNER_CHOICES)}, or fitted:P.json from fit-partner (default: random)",
    )
    add_options(sw, SweepConfig, skip={"partner"})
    sw.add_argument("--library", metavar="LIB", help="a fire library from `train`")
    _jobs_arg(sw, "runs")
    _result_args(sw)
    _cluster_arg(sw)
    sw.set_defaults(func=cmd_sweep_comm)

    st = sub.add_parser("study", help="§7–8 with synthetic participants, then the analysis")
    st.add_argument("--participants", type=int, default=12, help="per condition (paper: 12)")
    st.add_argument("--partner", default="semi-rational", type=_partner, metavar=PARTNER_METAVAR,
                    help="the synthetic participants' decision rule: "
                    f"{', '.join(PARTNER_CHOICES)}, or fitted:P.json from fit-partner")  # fmt: skip
    st.add_argument("--out", default="out/study", metavar="DIR", help="where the logs go")
    st.add_argument("--quick", action="store_true", help="fewer simulated episodes")
    st.add_argument(
        "--seed", type=_seed, default=0, help="random seed, an integer >= 0 (default 0)"
    )
    _jobs_arg(st, "participants")
    _result_args(st)
    add_options(st, CoLearningConfig)
    _cluster_arg(st)
    st.set_defaults(func=cmd_study)

    de = sub.add_parser("demo", help="the main job: train, then a test task on the MuJoCo table")
    de.add_argument("--out", default="out/demo", metavar="DIR", help="where the video goes")
    de.add_argument("--task", default="9,2", metavar="W,D", help="the test task (default 9,2)")
    de.add_argument("--partner", default="rational", type=_partner, metavar=PARTNER_METAVAR,
                    help="the simulated partner at the table: "
                    f"{', '.join(PARTNER_CHOICES)}, or fitted:P.json")  # fmt: skip
    de.add_argument(
        "--seed", type=_seed, default=0, help="random seed, an integer >= 0 (default 0)"
    )
    de.add_argument("--json", metavar="PATH", help="also write the summary here")
    de.set_defaults(func=cmd_demo)

    sv = sub.add_parser("serve", help="the study station in the browser: dashboard and pages")
    sv.add_argument("--host", default="127.0.0.1", help="bind address (default: this machine only)")
    sv.add_argument("--port", type=_port, default=8000, help="TCP port (default 8000)")
    sv.add_argument("--log-dir", default="logs", metavar="DIR", help="the participants' logs")
    sv.add_argument(
        "--embodiment",
        choices=("none", "tabletop", "hardware"),
        default="none",
        help="the MuJoCo table rendered live in the page, or the hardware board (the page is the "
        "tablet beside it: decisions and the questionnaire)",
    )
    sv.add_argument("--board", metavar="URL", help="the board for --embodiment hardware")
    sv.add_argument("--voice", action="store_true", help="the robot speaks (espeak-ng) on the "
                    "station's loudspeaker")  # fmt: skip
    sv.add_argument("--token", help="the dashboard token (default: a new random one, printed)")
    sv.add_argument(
        "--quick", action="store_true", help="fewer simulated episodes (rehearsals, not studies)"
    )
    add_options(sv, CoLearningConfig)
    sv.set_defaults(func=cmd_serve)

    he = sub.add_parser("hear", help="recognize spoken commands in WAV files (offline speech)")
    he.add_argument("files", nargs="+", metavar="FILE.wav")
    he.add_argument("--engine", choices=("pocketsphinx", "commandnet", "vosk"),
                    help="the recognizer (default: vosk when a model is configured, else "
                    "pocketsphinx; commandnet: the command network)")  # fmt: skip
    he.add_argument("--vosk-model", metavar="DIR", help="vosk model (or $VOSK_MODEL_PATH)")
    he.add_argument("--pad", metavar="S", help="seconds of silence at each end of every file "
                    "(0 to 0.5; default 0): 0.25 for files cut at the speech, never for "
                    "recordings")  # fmt: skip
    he.add_argument("--acoustic-model", metavar="DIR|none", help=ACOUSTIC_MODEL_HELP)
    he.add_argument(
        "--second-opinion", metavar="moonshine|moonshine+net|none", help=SECOND_OPINION_HELP
    )
    _result_args(he, plot=False)
    he.set_defaults(func=cmd_hear)

    hw = sub.add_parser("hardware", help="the real table: selftest")
    hw_sub = hw.add_subparsers(dest="hardware_command", required=True, metavar="ACTION")
    st_ = hw_sub.add_parser("selftest", help="handshake, every light pattern, ping, each button")
    st_.add_argument("--port", required=True, metavar="URL", help="any pyserial URL")
    st_.add_argument("--no-buttons", action="store_true", help="skip the button prompts")
    st_.add_argument("--button-timeout", type=float, default=10.0, metavar="S",
                     help="seconds to wait for each button")  # fmt: skip
    _result_args(st_, plot=False)
    st_.set_defaults(func=cmd_hardware)

    an = sub.add_parser("analyze", help="reward, Likert and suggestion statistics from logs")
    an.add_argument("logs", nargs="+", metavar="LOG", help="log files or directories of them")
    _result_args(an)
    an.set_defaults(func=cmd_analyze)

    fp = sub.add_parser(
        "fit-partner", help="beyond the paper: a partner model fitted to session logs"
    )
    fp.add_argument("logs", nargs="+", metavar="LOG", help="log files or directories of them")
    fp.add_argument("--out", required=True, metavar="P.json",
                    help="the model; use it as --partner fitted:P.json")  # fmt: skip
    fp.add_argument("--json", metavar="PATH", help="also write the fit's summary here, as JSON")
    add_options(fp, FitConfig)
    fp.set_defaults(func=cmd_fit_partner)
    return p


def _one_line(exc: BaseException) -> str:
    """An error as one line: an OS error with its file name, never a chained traceback."""
    if isinstance(exc, OSError) and not isinstance(exc, PerturbRobotError):
        text = exc.strerror or str(exc) or type(exc).__name__
        names = [f for f in (exc.filename, exc.filename2) if f is not None]
        text += "".join(f": {os.fsdecode(f)!r}" for f in names)
    elif isinstance(exc, MemoryError):
        text = f"out of memory ({str(exc) or 'the request is larger than this machine'})"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; the one place that maps every error to one line and an exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, a usage error: already printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    name = " ".join(x for x in (args.command, getattr(args, "hardware_command", None)) if x)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print(f"perturb-robot {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (PerturbRobotError, OSError, MemoryError) as exc:
        print(f"perturb-robot {name}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
