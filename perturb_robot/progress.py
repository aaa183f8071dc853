"""Progress of long commands, one home: a tqdm bar on a terminal; elsewhere (a log file, a pipe,
CI) a plain line — what, done/total, elapsed, ETA — at most every ``every`` seconds and at the end,
so a long run written to a log is never silent.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

#: Seconds between two progress lines when the stream is not a terminal.
LINE_EVERY = 10.0


def _duration(seconds: float) -> str:
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _is_tty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class Progress:
    """Counts finished units of one job (``update(n)``) and shows them on ``stream`` (stderr by
    default): as a tqdm bar when the stream is a terminal (``tty=None`` asks the stream), otherwise
    as a line every ``every`` seconds of ``clock`` and one on ``close()`` (or on reaching
    ``total``). ``total=None``: an open-ended count (no percentage, no ETA)."""

    def __init__(
        self,
        what: str,
        total: int | None,
        *,
        unit: str = "run",
        stream: TextIO | None = None,
        every: float = LINE_EVERY,
        clock: Callable[[], float] = time.monotonic,
        tty: bool | None = None,
    ):
        self.what, self.total, self.unit = what, total, unit
        self.stream = sys.stderr if stream is None else stream
        self.every, self.clock = every, clock
        self.done, self.note = 0, ""
        self.start = self._last = clock()
        self._closed = False
        self._bar = None
        if _is_tty(self.stream) if tty is None else tty:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=what, unit=unit, leave=False, file=self.stream)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more finished units; reaching ``total`` closes (the last line is then
        written when the job ended, not when its caller gets round to ``close()``)."""
        if self._closed:
            return
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        if self.total is not None and self.done >= self.total:
            self.close()
        elif self._bar is None:
            now = self.clock()
            if now - self._last >= self.every:
                self._last = now
                self._write(now)

    def set_postfix_str(self, note: str) -> None:
        """A short note on what is running now (shown on the bar and in the next line)."""
        self.note = note
        if self._bar is not None:
            self._bar.set_postfix_str(note)

    def line(self, now: float | None = None) -> str:
        """The progress line: ``what: done/total unit (pct), elapsed, ETA``."""
        now = self.clock() if now is None else now
        elapsed = now - self.start
        head = f"{self.what}: {self.done:,}"
        parts = [head if self.total is None else f"{head}/{self.total:,}"]
        parts[0] += f" {self.unit}s"
        if self.total:
            parts[0] += f" ({100 * self.done / self.total:.0f} %)"
        parts.append(f"{_duration(elapsed)} elapsed")
        if self._closed:
            parts.append("done")
        elif self.total and self.done:
            eta = elapsed / self.done * max(self.total - self.done, 0)
            parts.append(f"ETA {_duration(eta)}")
        if self.note:
            parts.append(self.note)
        return ", ".join(parts)

    def _write(self, now: float) -> None:
        print(self.line(now), file=self.stream, flush=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        else:
            self._write(self.clock())

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress(what: str, total: int | None, **kw) -> Progress:
    """A :class:`Progress` on stderr (see there for the keywords)."""
    return Progress(what, total, **kw)
