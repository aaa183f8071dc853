"""A person at the keyboard: the session's :class:`~perturb_robot.team.roles.Participant` on a
terminal, with short keys and a per-step countdown.

Keys (letters A–E name fires, W is wait):

- when you open a step: ``s B D`` suggests "I take B, you (the robot) take D"; ``u B`` updates
  "I will take B";
- after the robot's suggestion: ``y`` accepts, ``n C`` rejects and says you take C instead;
- after the robot's update: the letter of your action, e.g. ``C``.

No valid answer before the countdown ends → the robot decides (the log says ``robot-timeout``).
The input closing (end of file) stops the session: :class:`~perturb_robot.team.session.
SessionAborted`, logged as a ``"session aborted"`` event, never steps decided for an absent person.
Input is read with ``select`` so the countdown is real; any text stream works (tests drive the
console through a pipe).
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

from perturb_robot.domains.fire import BURNED, HOUSES, FireTask, decode_fire
from perturb_robot.team.partners import Partner, Turn
from perturb_robot.team.protocol import Message
from perturb_robot.team.roles import Participant, run_in_thread
from perturb_robot.team.session import POST_BLOCK, SessionAborted

INPUT_CLOSED = "input closed (end of file on the console)"

LEVEL_NAMES = {0: "out", 1: "low", 2: "medium", 3: "high", BURNED: "BURNED"}


def parse_action(token: str, action_names) -> int | None:
    t = token.strip().upper()
    if t in ("W", "WAIT"):
        t = "WAIT"
    return list(action_names).index(t) if t in action_names else None


def render_fires(state: int) -> str:
    levels = decode_fire(state)
    cells = []
    for h, v in zip(HOUSES, levels, strict=True):
        bar = "###" if v == BURNED else "*" * v
        cells.append(f"{h}:{v} {bar:<3} ({LEVEL_NAMES[v]})")
    return "   ".join(cells)


class KeyboardPartner(Partner):
    """The human side of the protocol read from a text stream with a deadline."""

    kind = "human-keyboard"

    def __init__(self, stdin: TextIO | None = None, stdout: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        self.clock = clock
        self._buf = b""
        self._eof = False

    def _say(self, text: str) -> None:
        self.stdout.write(text + "\n")
        self.stdout.flush()

    def readline(self, timeout: float | None = None) -> str | None:
        """One line, or None when ``timeout`` passes first; "" at end of input.

        A stream with a file descriptor is read with ``os.read`` into our own buffer, so lines
        that arrive together are never hidden from ``select`` in a Python buffer.
        """
        try:
            fd = self.stdin.fileno()
        except (AttributeError, OSError, ValueError):
            fd = None
        if fd is None:
            return self.stdin.readline()
        deadline = None if timeout is None else self.clock() + timeout
        while b"\n" not in self._buf:
            if self._eof:
                break
            remaining = None if deadline is None else max(0.0, deadline - self.clock())
            r, _, _ = select.select([fd], [], [], remaining)
            if not r:
                return None
            chunk = os.read(fd, 4096)
            if not chunk:
                self._eof = True
                break
            self._buf += chunk
        if b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            return line.decode(errors="replace") + "\n"
        line, self._buf = self._buf, b""
        return line.decode(errors="replace")

    def _ask(self, prompt: str, limit: float | None, parse: Callable[[str], object | None]):
        deadline = None if limit is None else self.clock() + limit
        self._say(prompt)
        while True:
            remaining = None if deadline is None else deadline - self.clock()
            if remaining is not None and remaining <= 0:
                self._say("  (time is up: the robot decides)")
                return None
            if remaining is not None:
                self.stdout.write(f"  {remaining:4.1f} s > ")
                self.stdout.flush()
            line = self.readline(remaining)
            if line is None:
                continue
            if line == "":
                self._say("  (input closed: the session stops)")
                raise SessionAborted(f"{INPUT_CLOSED} while waiting for the participant's turn")
            value = parse(line)
            if value is not None:
                return value
            self._say("  not understood, try again (e.g. 's B D', 'u B', 'y', 'n C', 'C')")

    def initiate(self, turn: Turn) -> Message | None:
        names = turn.action_names

        def parse(line: str):
            parts = line.split()
            if len(parts) == 3 and parts[0].lower() == "s":
                h, r = parse_action(parts[1], names), parse_action(parts[2], names)
                if h is not None and r is not None:
                    return Message("human", "suggest", h, r)
            if len(parts) == 2 and parts[0].lower() == "u":
                h = parse_action(parts[1], names)
                if h is not None:
                    return Message("human", "update", h, None)
            return None

        return self._ask("Your turn to open: 's <you> <robot>' to suggest, 'u <you>' to update.",
                         turn.time_limit, parse)  # fmt: skip

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        names = turn.action_names
        self._say("Robot: " + suggestion.text(names))

        def parse(line: str):
            parts = line.split()
            if parts and parts[0].lower() in ("y", "yes"):
                return Message("human", "accept", suggestion.human_action,
                               suggestion.robot_action)  # fmt: skip
            if len(parts) == 2 and parts[0].lower() in ("n", "no"):
                h = parse_action(parts[1], names)
                if h is not None:
                    return Message("human", "reject", h, None)
            return None

        return self._ask("'y' to accept, 'n <your action>' to reject.", turn.time_limit, parse)

    def choose(self, turn: Turn, robot_action: int) -> int | None:
        names = turn.action_names
        self._say("Robot: " + Message("robot", "update", None, robot_action).text(names))

        def parse(line: str):
            parts = line.split()
            return parse_action(parts[0], names) if len(parts) == 1 else None

        return self._ask("Your action (A-E, or W to wait):", turn.time_limit, parse)


class ConsoleIO(Participant):
    """The participant on a terminal (see module docstring)."""

    def __init__(self, stdin: TextIO | None = None, stdout: TextIO | None = None):
        self.out = stdout or sys.stdout
        self.partner = KeyboardPartner(stdin, self.out)
        self.readline = self.partner.readline

    def _say(self, text: str = "") -> None:
        self.out.write(text + "\n")
        self.out.flush()

    def introduce(self, text: str) -> None:
        self._say(text)
        self._say("Press Enter to begin.")
        if self.readline() == "":
            raise SessionAborted(f"{INPUT_CLOSED} before the session began")

    def round_started(self, rnd, task: FireTask, state: int) -> None:
        self._say()
        self._say(f"=== {rnd.session}, round {rnd.round}: wind {task.wind:g}, dryness "
                  f"{task.dryness:g} ===")  # fmt: skip
        self._say(render_fires(state))

    def step_done(self, task, result, texts) -> None:
        for m in result.exchange.messages:
            who = "Robot" if m.sender == "robot" else "You"
            self._say(f"  {who}: {m.text(task.action_names)}")
        a_h, a_r = result.exchange.human_action, result.exchange.robot_action
        note = "  (robot decided: time was up)" if result.exchange.timed_out else ""
        self._say(f"  -> you: {task.action_names[a_h]}, robot: {task.action_names[a_r]}{note}")
        self._say(render_fires(result.next_state) + f"   reward {result.reward:g}")

    def round_finished(self, rnd, team_reward: float, steps: int) -> None:
        self._say(f"Round over: team reward {team_reward:g} in {steps} steps.")

    def ask(self, statements, context) -> dict[str, int]:
        if context.get("block") == POST_BLOCK:
            self._say("\nThe tests are over. About the test tasks, rate each statement "
                      "(1 strongly disagree … 5 strongly agree).")  # fmt: skip
        else:
            self._say(
                "While the robot practises, rate each statement "
                "(1 strongly disagree … 5 strongly agree)."
            )
        out: dict[str, int] = {}
        for key, text in statements.items():
            while True:
                self._say(f"  {text} [1-5]")
                line = self.readline()
                assert line is not None  # no timeout: a line, or "" at the end of input
                if line == "":
                    raise SessionAborted(f"{INPUT_CLOSED} during the questionnaire", out)
                if line.strip() in {"1", "2", "3", "4", "5"}:
                    out[key] = int(line.strip())
                    break
        return out

    def wait_for(self, worker: threading.Thread, label: str) -> None:
        t0 = time.monotonic()
        while worker.is_alive():
            worker.join(0.5)
            if worker.is_alive():
                self.out.write(f"\r  {label}: {time.monotonic() - t0:4.0f} s")
                self.out.flush()
        self._say(f"\r  {label}: finished in {time.monotonic() - t0:.1f} s")

    def while_robot_learns(self, work: Callable[[], None], label: str) -> None:
        """The robot simulates in a thread (numba releases the GIL); progress is shown."""
        run_in_thread(work, lambda t: self.wait_for(t, label))
