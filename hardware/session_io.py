"""The hardware-in-loop session: the team protocol with the lights and buttons on the board, speech
in and out, and (optionally) the robot's presses on the MuJoCo table — the same session engine and
logs as every other embodiment.

- :class:`SpokenPartner` is the human side of the protocol heard through speech: each turn one
  utterance is recognized and parsed into a typed command; anything else is "say again" (a few
  times), then no answer (the robot decides).
- :class:`BoardEmbodiment` shows the MDP state on the board after every step and requires the
  person's button press for their action before the MDP steps; :class:`VoiceEmbodiment` speaks
  the robot's messages; the robot's own press can be a
  :class:`~perturb_robot.tabletop.embodiment.TabletopEmbodiment` beside them.
- :class:`SpokenParticipant` is the person beside the board, as the session's participant.

For a rehearsal without a person, :func:`scripted_voice` makes a simulated partner *say* its
choices (synthesized with espeak-ng, then recognized like a person) and press its buttons on an
emulated board.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from perturb_robot.domains.fire import HOUSES, WAIT, decode_fire
from perturb_robot.errors import HardwareError, InvalidParameterError
from perturb_robot.hardware.link import BoardLink
from perturb_robot.hardware.speech.commands import (
    NATO,
    Command,
    SayAgain,
    command_sentence,
    message_sentence,
)
from perturb_robot.team.partners import Partner, SimulatedPartner, Turn
from perturb_robot.team.protocol import Message
from perturb_robot.team.roles import Embodiment, Participant

#: What a voice returns for one turn: the parsed command, or SayAgain.
Voice = Callable[[str, Turn, "Message | None"], "Command | SayAgain | None"]


class PressTimeoutError(HardwareError):
    """The person did not press the button of their action in time."""


def _index(letter: str | None) -> int | None:
    if letter is None:
        return None
    return WAIT if letter == "WAIT" else HOUSES.index(letter)


CONFIRM_KINDS = ("suggest", "update", "accept", "reject")
MAX_CORRECTIONS = 3
YES, NO = Command("accept"), Command("reject")  # "yes"/"okay"/"accept", "no"/"reject"


def echo_sentence(cmd: Command) -> str:
    """What the robot says back to confirm ``cmd`` (it speaks: "I" is the robot), e.g.
    "You take fire bravo, I take fire delta — right?"."""

    def act(a: str | None) -> str:
        return "wait" if a in ("WAIT", None) else f"take fire {NATO[str(a)]}"

    h, r = cmd.human, cmd.robot
    if cmd.kind == "accept":
        said = "You accept my suggestion"
    elif cmd.kind == "reject":
        said = "You reject my suggestion" + ("" if h is None else f" and {act(h)}")
    elif cmd.kind == "update":
        said = f"You {act(h)}"
    elif h is None:
        said = f"I {act(r)}"
    elif h == r:
        said = f"We both {act(h)}"
    else:
        said = f"You {act(h)}, I {act(r)}"
    return f"{said} — right?"


class SpokenPartner(Partner):
    """The person, heard: ``voice(kind, turn, message)`` returns their parsed command for a
    turn of ``kind`` "open", "respond", "choose" or "confirm".

    A command that is not a valid answer, or a say-again, is asked again (``tries`` times in
    all), then there is no answer (None: the robot decides, and the session logs it).

    Confirmation. A heard command whose kind is in ``confirm`` (default: every kind — each one
    sets a joint action) is echoed (:func:`echo_sentence`) and takes effect only after a "yes"
    (any accept); the confirm turn's ``message`` is the heard command as a human message. A
    "no" (a plain reject) asks the turn's question again in the same step; a command that would
    answer the turn instead (e.g. "no, I will take fire bravo instead") is the correction and is
    echoed in its turn. After :data:`MAX_CORRECTIONS` corrections, or no answer, the turn has no
    answer. ``confirm=()`` believes the first hearing (a study may choose so). Every hearing,
    echo and answer is appended to :attr:`log` (:meth:`take_log` hands it over per step)."""

    kind = "human-speech"

    def __init__(
        self,
        voice: Voice,
        tries: int = 3,
        say: Callable[[str], None] | None = None,
        *,
        confirm: Sequence[str] = CONFIRM_KINDS,
        max_corrections: int = MAX_CORRECTIONS,
        recognizer: dict | None = None,
    ):
        bad = [k for k in confirm if k not in CONFIRM_KINDS]
        if isinstance(confirm, str) or bad:
            raise InvalidParameterError(
                f"confirm={confirm!r}: expected a list of command kinds from {CONFIRM_KINDS}"
            )
        for name, value in (("tries", tries), ("max_corrections", max_corrections)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InvalidParameterError(f"{name}={value!r}: expected an integer >= 1")
        self.voice, self.tries, self.say = voice, tries, say or (lambda text: None)
        self.confirm = tuple(confirm)
        self.max_corrections = max_corrections
        self.recognizer = dict(recognizer or {})  # its describe(), for the session header
        self.say_again = 0
        self.corrections = 0
        self.log: list[dict] = []

    def describe(self) -> dict:
        out = {"type": self.kind, "confirm": list(self.confirm), "tries": self.tries}
        if self.recognizer:
            out["recognizer"] = self.recognizer
        return out

    def take_log(self) -> list[dict]:
        """The speech events since the last call (for the step's record)."""
        out, self.log = self.log, []
        return out

    def _listen(self, kind, turn, msg, ok: Callable[[Command], bool]) -> Command | None:
        """One valid answer of ``kind`` (asking again on say-again), or None."""
        for _ in range(self.tries):
            cmd = self.voice(kind, turn, msg)
            if cmd is None:
                self.log.append({"turn": kind, "heard": None})
                return None
            if isinstance(cmd, Command) and ok(cmd):
                self.log.append({"turn": kind, "heard": cmd.to_dict()})
                return cmd
            self.log.append({"turn": kind, "say_again": getattr(cmd, "reason", str(cmd))})
            self.say_again += 1
            self.say("Say again, please.")
        return None

    def _hear(self, kind: str, turn: Turn, msg: Message | None, ok: Callable[[Command], bool]):
        cmd = self._listen(kind, turn, msg, ok)
        corrections = 0
        while cmd is not None and cmd.kind in self.confirm:
            echo = echo_sentence(cmd)
            self.say(echo)
            heard = Message("human", cmd.kind, _index(cmd.human), _index(cmd.robot))
            answer = self._listen("confirm", turn, heard, lambda c: c in (YES, NO) or ok(c))
            if answer is None:
                return None
            if answer == YES:
                self.log.append({"turn": kind, "confirmed": cmd.to_dict(), "echo": echo})
                return cmd
            corrections += 1
            self.corrections += 1
            self.log.append({"turn": kind, "denied": cmd.to_dict(), "echo": echo})
            if corrections > self.max_corrections:
                return None
            if answer == NO:  # ask the turn's question again
                self.say("Sorry. Say it again, please.")
                cmd = self._listen(kind, turn, msg, ok)
            else:  # the correction itself
                cmd = answer
        return cmd

    def initiate(self, turn: Turn) -> Message | None:
        cmd = self._hear(
            "open", turn, None, lambda c: c.kind in ("suggest", "update") and c.human is not None
        )
        if cmd is None:
            return None
        if cmd.kind == "update" or cmd.robot is None:
            return Message("human", "update", _index(cmd.human), None)
        return Message("human", "suggest", _index(cmd.human), _index(cmd.robot))

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        cmd = self._hear("respond", turn, suggestion, lambda c: c.kind in ("accept", "reject"))
        if cmd is None:
            return None
        if cmd.kind == "accept":
            return Message("human", "accept", suggestion.human_action, suggestion.robot_action)
        own = _index(cmd.human)
        if own is None:
            assert suggestion.robot_action is not None  # a suggestion names both actions
            own = self.choose(turn, suggestion.robot_action)
            if own is None:
                return None
        return Message("human", "reject", own, None)

    def choose(self, turn: Turn, robot_action: int) -> int | None:
        msg = Message("robot", "update", None, robot_action)
        cmd = self._hear("choose", turn, msg, lambda c: c.human is not None)
        return None if cmd is None else _index(cmd.human)


def scripted_voice(
    partner: SimulatedPartner,
    recognizer,
    *,
    voice: str = "espeak-ng",
    variant: str | None = None,
    speed: float = 1.0,
    log: list | None = None,
) -> Voice:
    """A rehearsal voice: the simulated partner decides, says it (synthesized speech), and the
    recognizer hears it — speech recognition in the loop, no person needed. Asked to confirm,
    it says "yes" if what was heard is what it meant, else "no" and, asked again, says the same
    sentence again. ``log`` gets ``{"turn", "meant", "said", "heard"}`` per utterance. Each
    utterance is heard as a microphone and the endpointer deliver one: with
    :data:`~perturb_robot.hardware.speech.audio.UTTERANCE_PAD_S` of silence before and after
    (a synthesizer's output starts at the speech; the command network loses a word there)."""
    import numpy as np

    from perturb_robot.hardware.speech.audio import SAMPLE_RATE, UTTERANCE_PAD_S
    from perturb_robot.hardware.speech.tts import synthesize

    pad = np.zeros(int(UTTERANCE_PAD_S * SAMPLE_RATE), np.int16)

    state: dict = {"meant": None, "sentence": None, "repeat": False}

    def utter(kind: str, sentence: str, meant: Command | None):
        speech = synthesize(sentence, voice=voice, speed=speed, variant=variant)
        hyp = recognizer.recognize(np.concatenate([pad, speech, pad]))
        if log is not None:
            log.append(
                {
                    "turn": kind,
                    "meant": None if meant is None else meant.to_dict(),
                    "said": sentence,
                    "heard": hyp.text,
                }
            )
        return hyp.result

    def speak(kind: str, turn: Turn, msg: Message | None):
        names = turn.action_names
        if kind == "confirm":
            assert msg is not None  # a confirm turn carries what was heard
            right = Command.from_message(msg, names) == state["meant"]
            state["repeat"] = not right
            return utter(kind, "yes" if right else "no", None)
        if not state["repeat"]:
            if kind == "open":
                said = partner.initiate(turn)
            else:
                assert msg is not None  # the robot's suggestion or update being answered
                if kind == "respond":
                    said = partner.respond(turn, msg)
                else:
                    assert msg.robot_action is not None
                    a_h = partner.choose(turn, msg.robot_action)
                    said = Message("human", "update", a_h, None)
            if said is None:  # a simulated partner always answers; a rehearsal has no silence
                return None
            state["meant"] = Command.from_message(said, names)
            state["sentence"] = command_sentence(state["meant"])
        state["repeat"] = False
        return utter(kind, state["sentence"], state["meant"])

    return speak


def microphone_voice(recognizer, source=None) -> Voice:
    """A person's voice from the microphone: the next utterance (endpointed) per turn."""
    from perturb_robot.hardware.speech.audio import MicrophoneSource

    hyps = recognizer.listen(source or MicrophoneSource())

    def hear(kind: str, turn: Turn, msg: Message | None):
        try:
            return next(hyps).result
        except StopIteration:
            return None

    return hear


class BoardEmbodiment(Embodiment):
    """The board: its lights show every state, and the person's button press for their action is
    required before the MDP steps (a press that does not come raises :class:`PressTimeoutError`,
    so the MDP never steps without it)."""

    name = "board"

    def __init__(
        self,
        link: BoardLink,
        *,
        press_timeout: float = 10.0,
        press_hook: Callable[[int], None] | None = None,
    ) -> None:
        self.link = link
        self.press_timeout = press_timeout
        self.press_hook = press_hook  # rehearsal: presses the partner's button on the board
        self.reports: list[dict] = []

    def round_started(self, rnd, task, state: int) -> None:
        self.link.show(decode_fire(state))

    def perform(self, state: int, human_action: int, robot_action: int) -> dict:
        report: dict = {"human_press_registered": None}
        if human_action != WAIT:
            if self.press_hook:
                self.press_hook(human_action)
            deadline = time.monotonic() + self.press_timeout
            got = False
            while not got and time.monotonic() < deadline:
                ev = self.link.next_press(timeout=max(0.0, deadline - time.monotonic()))
                got = ev is not None and ev.who == "H" and ev.fire == human_action
            if not got:
                raise PressTimeoutError(
                    f"no press of the human button for fire {HOUSES[human_action]} within "
                    f"{self.press_timeout:g} s"
                )
            report["human_press_registered"] = True
        self.reports.append(report)
        return report

    def step_done(self, task, result, texts) -> None:
        self.link.show(decode_fire(result.next_state))

    def close(self) -> None:
        self.link.close()


class VoiceEmbodiment(Embodiment):
    """The robot's voice: it greets, says its messages every step and the round's reward."""

    name = "voice"

    def __init__(self, speaker) -> None:
        self.speaker = speaker

    def introduce(self, text: str) -> None:
        self.speaker.say("Hello. Let us put out the fires together.")

    def step_done(self, task, result, texts) -> None:
        for m in result.exchange.messages:
            if m.sender == "robot":
                self.speaker.say(message_sentence(m, task.action_names))

    def round_finished(self, rnd, team_reward: float, steps: int) -> None:
        self.speaker.say(f"Round over. Our reward was {team_reward:g}.")


class SpokenParticipant(Participant):
    """The person beside the board, heard through speech (:class:`SpokenPartner`). The board has
    no questionnaire device: the answers are logged as null with :attr:`missing_reason`, never
    invented (a tablet with the station's page answers them in a browser session)."""

    missing_reason = "not asked: hardware session has no questionnaire device"

    def __init__(self, partner: Partner) -> None:
        self.partner = partner

    def step_report(self) -> dict | None:
        """What speech heard this step, the robot's echoes and the person's confirmations."""
        take = getattr(self.partner, "take_log", None)
        log = take() if take is not None else []
        return {"speech": log} if log else None

    def introduce(self, text: str) -> None:
        pass

    def round_started(self, rnd, task, state: int) -> None:
        pass

    def step_done(self, task, result, texts) -> None:
        pass

    def round_finished(self, rnd, team_reward: float, steps: int) -> None:
        pass

    def ask(self, statements, context) -> dict[str, int | None]:
        return dict.fromkeys(statements)
