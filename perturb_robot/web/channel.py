"""One participant's page and the session engine: the bridge between the session's thread and the
browser.

The session engine runs in its own thread and calls the participant's methods (open a step,
answer a suggestion, rate statements); each call becomes a **prompt** on the :class:`Channel` and
blocks until the page answers or the countdown ends. The page is only a view: it renders the
channel's :meth:`~Channel.snapshot` (the screen the engine last described, plus the open prompt
with its remaining time) and reports answers that name the prompt they answer. So

- a reload, a second tab or a reconnect shows exactly the current step again (nothing is
  replayed, nothing is asked twice); an answer to a prompt that is no longer open is refused;
- the countdown runs only while a page is connected: a participant whose tab closed finds the
  same step with the time that was left (at least :data:`MIN_RESUME_S`), not a run of robot
  decisions they never saw;
- when the countdown ends the robot decides, exactly as at the console (the prompt returns None).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

from perturb_robot.team.session import SessionAborted

#: Seconds a participant gets back on a prompt whose time ran low while their page was closed.
MIN_RESUME_S = 3.0


class Listeners:
    """Callbacks told of a change, from any thread (a page's socket waking up)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[Callable[[], None]] = []

    def add(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Register ``listener``; returns the function that removes it."""
        with self._lock:
            self._items.append(listener)

        def remove() -> None:
            with self._lock:
                if listener in self._items:
                    self._items.remove(listener)

        return remove

    def notify(self) -> None:
        with self._lock:
            items = list(self._items)
        for listener in items:
            listener()


class SessionStopped(SessionAborted):
    """The experimenter stopped the session (or the station shut down) while it waited: the
    log ends with a "session aborted" event and the session resumes from it."""


class Channel:
    """What one participant's page shows, and the prompt the session waits on."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._cond = threading.Condition()
        self._ids = itertools.count(1)
        self._screen: dict[str, Any] = {"phase": "waiting"}
        self._prompt: dict[str, Any] | None = None
        self._parse: Callable[[Any], Any] | None = None
        self._answer: Any = None
        self._answered = False
        self._remaining: float | None = None  # seconds left on the open prompt's countdown
        self._since: float | None = None  # when the countdown last resumed
        self._pages = 0
        self._stopped: str | None = None
        self.version = 0
        self._listeners = Listeners()

    # -- the engine's side ------------------------------------------------------------------
    def show(self, **screen: Any) -> None:
        """Update what the page shows (merged into the screen)."""
        with self._cond:
            self._screen.update(screen)
            self._changed()

    def ask(
        self,
        kind: str,
        payload: dict[str, Any],
        time_limit: float | None,
        parse: Callable[[Any], Any],
    ) -> Any:
        """Open a prompt and wait: the parsed answer, or None when ``time_limit`` runs out.

        ``parse(value)`` turns the page's answer into the engine's value, or returns None for an
        answer that is not valid here (the page is told and the prompt stays open).
        """
        with self._cond:
            self._check_stopped()
            pid = next(self._ids)
            self._prompt = {"id": pid, "kind": kind, "time_limit": time_limit, **payload}
            self._parse, self._answer, self._answered = parse, None, False
            self._remaining = time_limit
            self._since = self._clock() if self._pages else None
            self._changed()
            try:
                while not self._answered:
                    self._check_stopped()
                    left = self._left()
                    if left is not None and left <= 0:
                        return None
                    # Wake at the deadline, or at least every 0.5 s to see a stop request.
                    self._cond.wait(0.5 if left is None else min(left, 0.5))
                return self._answer
            finally:
                self._prompt = self._parse = None
                self._remaining = self._since = None
                self._changed()

    def restart(self) -> None:
        """Clear a stop and the screen for a new run of the session (pages stay connected)."""
        with self._cond:
            self._stopped = None
            self._screen = {"phase": "waiting"}
            self._changed()

    def stop(self, reason: str) -> None:
        """Make the waiting (and every later) prompt raise :class:`SessionStopped`."""
        with self._cond:
            self._stopped = reason
            self._changed()

    # -- the page's side ----------------------------------------------------------------------
    def answer(self, prompt_id: Any, value: Any) -> str | None:
        """Answer the open prompt; None when taken, else why it was refused (one line)."""
        with self._cond:
            if self._prompt is None or prompt_id != self._prompt["id"]:
                return "that question is no longer open"
            left = self._left()
            if left is not None and left <= 0:
                return "time is up: the robot decides"
            assert self._parse is not None
            try:
                parsed = self._parse(value) if isinstance(value, dict) else None
            except (TypeError, ValueError, KeyError, IndexError, AttributeError):
                parsed = None
            if parsed is None:
                return f"not a valid answer here: {value!r}"
            self._answer, self._answered = parsed, True
            self._cond.notify_all()
            return None

    def hear(self, text: str, propose: Callable[[str], Any]) -> bool:
        """Show what speech recognition heard on the open prompt, with the answer it would give
        (``propose(kind)``, None when it is no answer here). It counts only when the page sends
        it back; returns whether a prompt was open."""
        with self._cond:
            if self._prompt is None:
                return False
            self._prompt["heard"] = {"text": text, "answer": propose(self._prompt["kind"])}
            self._changed()
            return True

    def connect(self) -> None:
        with self._cond:
            self._pages += 1
            if self._pages == 1 and self._remaining is not None:
                self._remaining = max(self._remaining, MIN_RESUME_S)
                self._since = self._clock()
            self._changed()

    def disconnect(self) -> None:
        with self._cond:
            self._pages = max(0, self._pages - 1)
            if self._pages == 0 and self._since is not None and self._remaining is not None:
                self._remaining -= self._clock() - self._since
                self._since = None
            self._changed()

    def snapshot(self) -> dict[str, Any]:
        """The screen and the open prompt with its remaining seconds (JSON-able)."""
        with self._cond:
            prompt = None
            if self._prompt is not None:
                left = self._left()
                prompt = {**self._prompt, "remaining": None if left is None else max(0.0, left)}
            return {
                "version": self.version,
                "screen": dict(self._screen),
                "prompt": prompt,
                "stopped": self._stopped,
                "pages": self._pages,
            }

    def subscribe(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Call ``listener()`` (from any thread) after every change; returns the unsubscriber."""
        return self._listeners.add(listener)

    @property
    def connected(self) -> bool:
        return self._pages > 0

    # -- internals ----------------------------------------------------------------------------
    def _left(self) -> float | None:
        if self._remaining is None:
            return None
        if self._since is None:
            return self._remaining if self._remaining > 0 else 0.0
        return self._remaining - (self._clock() - self._since)

    def _check_stopped(self) -> None:
        if self._stopped is not None:
            raise SessionStopped(self._stopped)

    def _changed(self) -> None:
        self.version += 1
        self._cond.notify_all()
        self._listeners.notify()
