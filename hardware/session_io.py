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
from collections.abc import Callable

from perturb_robot.domains.fire import HOUSES, WAIT, decode_fire
from perturb_robot.errors import HardwareError
from perturb_robot.hardware.link import BoardLink
from perturb_robot.hardware.speech.commands import (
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


class SpokenPartner(Partner):
    """The person, heard: ``voice(kind, turn, robot_message)`` returns their parsed command."""

    kind = "human-speech"

    def __init__(self, voice: Voice, tries: int = 3, say: Callable[[str], None] | None = None):
        self.voice, self.tries, self.say = voice, tries, say or (lambda text: None)
        self.say_again = 0

    def _hear(self, kind: str, turn: Turn, msg: Message | None, ok: Callable[[Command], bool]):
        for _ in range(self.tries):
            cmd = self.voice(kind, turn, msg)
            if cmd is None:
                return None
            if isinstance(cmd, Command) and ok(cmd):
                return cmd
            self.say_again += 1
            self.say("Say again, please.")
        return None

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
            own = self.choose(turn, suggestion.robot_action)
            if own is None:
                return None
        return Message("human", "reject", own, None)

    def choose(self, turn: Turn, robot_action: int) -> int | None:
        msg = Message("robot", "update", None, robot_action)
        cmd = self._hear("choose", turn, msg, lambda c: c.human is not None)
        return None if cmd is None else _index(cmd.human)


def scripted_voice(
    partner: SimulatedPartner, recognizer, *, voice: str = "espeak-ng", log: list | None = None
) -> Voice:
    """A rehearsal voice: the simulated partner decides, says it (synthesized speech), and the
    recognizer hears it — speech recognition in the loop, no person needed."""
    from perturb_robot.hardware.speech.tts import synthesize

    def speak(kind: str, turn: Turn, msg: Message | None):
        names = turn.action_names
        if kind == "open":
            said = partner.initiate(turn)
        elif kind == "respond":
            said = partner.respond(turn, msg)
        else:
            a_h = partner.choose(turn, msg.robot_action)
            said = Message("human", "update", a_h, None)
        sentence = command_sentence(Command.from_message(said, names))
        hyp = recognizer.recognize(synthesize(sentence, voice=voice))
        if log is not None:
            log.append({"said": sentence, "heard": hyp.text})
        return hyp.result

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
