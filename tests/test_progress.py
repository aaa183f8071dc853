"""Progress: a line every 10 s (and at the end) when stderr is not a terminal, read with a fake
clock; a tqdm bar on a terminal."""

from __future__ import annotations

import io

from perturb_robot.progress import LINE_EVERY, Progress, _duration


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lines_at_most_every_ten_seconds_and_at_the_end():
    clock, out = Clock(), io.StringIO()
    p = Progress("fire runs", 50, stream=out, clock=clock)
    assert LINE_EVERY == 10.0
    for t in (1, 5, 9.9):
        clock.t = 100 + t
        p.update(1)
    assert out.getvalue() == ""  # under 10 s: nothing yet
    clock.t = 110.0
    p.update(1)  # 4 done at 10 s
    clock.t = 115.0
    p.update(1)  # too soon for another line
    lines = out.getvalue().splitlines()
    assert lines == ["fire runs: 4/50 runs (8 %), 10 s elapsed, ETA 1 min 55 s"]
    clock.t = 125.0
    p.update(5)  # 10 done at 25 s: ETA 40 × 2.5 s
    assert out.getvalue().splitlines()[-1] == (
        "fire runs: 10/50 runs (20 %), 25 s elapsed, ETA 1 min 40 s"
    )
    clock.t = 100 + 3725
    p.update(40)  # reaching the total closes: the last line carries the job's own end
    clock.t = 100 + 9999
    p.close()
    p.close()  # closing again writes nothing
    p.update(1)  # nor does counting after the end
    lines = out.getvalue().splitlines()
    assert len(lines) == 3
    assert lines[-1] == "fire runs: 50/50 runs (100 %), 1 h 02 min elapsed, done"
    assert p.done == 50


def test_open_ended_count_and_note():
    clock, out = Clock(), io.StringIO()
    with Progress("bench", None, unit="case", stream=out, clock=clock) as p:
        p.set_postfix_str("adapt_fire_2000")
        clock.t += 12
        p.update(3)
    assert out.getvalue().splitlines() == [
        "bench: 3 cases, 12 s elapsed, adapt_fire_2000",
        "bench: 3 cases, 12 s elapsed, done, adapt_fire_2000",
    ]


def test_a_terminal_gets_a_bar_not_lines():
    out = io.StringIO()
    p = Progress("runs", 4, stream=out, tty=True, clock=Clock())
    assert p._bar is not None
    p.update(4)
    p.close()
    assert p.done == 4 and p._bar.n == 4
    text = out.getvalue()
    assert "runs:" in text and "/4 [" in text  # tqdm drew its bar on the stream
    assert "elapsed" not in text  # and no progress lines


def test_stream_without_isatty_is_not_a_terminal():
    class Sink:
        def __init__(self) -> None:
            self.text = ""

        def write(self, s: str) -> None:
            self.text += s

        def flush(self) -> None:
            pass

    sink = Sink()
    p = Progress("x", 1, stream=sink, clock=Clock())  # type: ignore[arg-type]
    assert p._bar is None
    p.update(1)
    p.close()
    assert sink.text == "x: 1/1 runs (100 %), 0 s elapsed, done\n"


def test_durations():
    assert [_duration(x) for x in (0, 59.4, 60, 3599, 3600, 7325)] == [
        "0 s", "59 s", "1 min 00 s", "59 min 59 s", "1 h 00 min", "2 h 02 min",
    ]  # fmt: skip


def test_the_cli_bar_writes_lines_when_stderr_is_not_a_terminal(monkeypatch):
    from perturb_robot import cli

    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    bar = cli._bar("grid runs", 2)
    bar.update(2)
    bar.close()
    assert err.getvalue().startswith("grid runs: 2/2 runs (100 %), ")
    assert err.getvalue().rstrip().endswith("elapsed, done")
