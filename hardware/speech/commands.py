"""The spoken command language: one definition, a parser into typed commands, spoken sentences.

The language is a small tree of words, sequences, alternatives and optional parts
(:data:`RULES`, :data:`FORMS`). The same tree compiles to the parser's regular expressions here
and to the JSGF grammar of :mod:`perturb_robot.hardware.speech.grammar`, so what the recognizer may
hear and
what the parser accepts cannot drift apart.

Who means what. The speaker is the human partner; "you" and "robot" address the robot:

=================================== ========= ======== ========
phrase                              kind      human    robot
=================================== ========= ======== ========
"robot, extinguish fire C"          suggest   None     C
"you take fire B" / "take fire B"   suggest   None     B
"robot, wait" / "you wait"          suggest   None     WAIT
"you take B and I take D"           suggest   D        B
"I take D and you take B"           suggest   D        B
"both take fire E" / "we both wait" suggest   E / WAIT E / WAIT
"I will take fire A" / "I take A"   update    A        None
"I will wait"                       update    WAIT     None
"accept" / "I accept" / "yes"       accept    None     None
"reject" / "no"                     reject    None     None
"no, I will take fire B instead"    reject    B        None
=================================== ========= ======== ========

A suggestion that names only the robot's part leaves the human's part open (``human=None``):
the team protocol then asks the partner for it. Every fire letter may be said as the letter
(A–E) or as its NATO word (alpha, bravo, charlie, delta, echo); "fire" before it is optional;
"take" and "extinguish" are the same verb; "I'll" is "I will"; "and" between the two halves of a
joint suggestion and a leading "I suggest" are optional.

:func:`parse` never raises on text: anything that is not a command — empty text, noise words,
garbage — is a :class:`SayAgain`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.protocol import Message
from perturb_robot.vocabulary import FIRES

WAIT = "WAIT"
ACTIONS = (*FIRES, WAIT)
NATO = {"A": "alpha", "B": "bravo", "C": "charlie", "D": "delta", "E": "echo"}
KINDS = ("suggest", "update", "accept", "reject")
LETTER_STYLES = ("nato", "plain")
GRAMMAR_LETTERS = ("both", "nato", "plain")
MAX_WORDS = 40  # longer text is never a command; the parser stops there

# -- the command ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """A typed spoken command. ``human``/``robot`` are a fire letter A–E, ``"WAIT"`` or None."""

    kind: str
    human: str | None = None
    robot: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidParameterError(f"command kind {self.kind!r}: expected one of {KINDS}")
        for who in ("human", "robot"):
            value = getattr(self, who)
            if value is not None and value not in ACTIONS:
                raise InvalidParameterError(f"{who}={value!r}: expected one of {ACTIONS} or None")
        rules = {
            "suggest": (self.robot is not None, "a suggestion names the robot's action"),
            "update": (
                self.human is not None and self.robot is None,
                "an update names the human's action only",
            ),
            "accept": (self.human is None and self.robot is None, "accept names no action"),
            "reject": (self.robot is None, "a reject names at most the human's own action"),
        }
        ok, why = rules[self.kind]
        if not ok:
            raise InvalidParameterError(
                f"command {self.kind} human={self.human!r} robot={self.robot!r}: {why}"
            )

    def to_dict(self) -> dict:
        return {"kind": self.kind, "human": self.human, "robot": self.robot}

    def to_message(self, action_names: Sequence[str]) -> Message:
        """The team protocol's message from the human partner (actions as indices)."""

        def index(name: str | None) -> int | None:
            if name is None:
                return None
            if name not in action_names:
                raise InvalidParameterError(
                    f"action {name!r} is not one of this task's actions {tuple(action_names)}"
                )
            return list(action_names).index(name)

        return Message("human", self.kind, index(self.human), index(self.robot))

    @classmethod
    def from_message(cls, message: Message, action_names: Sequence[str]) -> Command:
        """The command a human would say for ``message`` (sender "human")."""
        if message.sender != "human":
            raise InvalidParameterError(
                f"message sender {message.sender!r}: only the human's messages are commands"
            )

        def name(i: int | None) -> str | None:
            if i is None:
                return None
            if not 0 <= i < len(action_names):
                raise InvalidParameterError(
                    f"action index {i!r}: expected 0..{len(action_names) - 1}"
                )
            return action_names[i]

        human, robot = name(message.human_action), name(message.robot_action)
        if message.type in ("update", "accept", "reject"):
            robot = None
        if message.type == "accept":
            human = None
        return cls(message.type, human, robot)


@dataclass(frozen=True)
class SayAgain:
    """Not a command: the robot asks the partner to repeat. ``reason`` says why."""

    text: str
    reason: str

    kind = "say_again"

    def to_dict(self) -> None:
        """A say-again is ``null`` in JSON (the ``command`` field of ``hear``)."""
        return None


# -- the language as a tree -------------------------------------------------------------------


@dataclass(frozen=True)
class Word:
    """One word: ``text`` as the parser sees it, ``spoken`` as the recognizer's dictionary
    spells it (the letter A is ``a.`` there: pronounced EY, never the article)."""

    text: str
    spoken: str | None = None

    @property
    def token(self) -> str:
        return self.spoken or self.text


@dataclass(frozen=True)
class Seq:
    items: tuple


@dataclass(frozen=True)
class Alt:
    options: tuple


@dataclass(frozen=True)
class Opt:
    item: object


@dataclass(frozen=True)
class Ref:
    """A reference to a named rule of :data:`RULES`."""

    rule: str


@dataclass(frozen=True)
class Slot:
    """Captures the action said inside ``item`` for ``who``: "human", "robot" or "both"."""

    who: str
    item: object


@dataclass(frozen=True)
class Form:
    """One way to say a command of ``kind``."""

    name: str
    kind: str
    element: object


def _el(x) -> object:
    """Strings become words (several words, a sequence)."""
    if isinstance(x, str):
        words = tuple(Word(w) for w in x.split())
        return words[0] if len(words) == 1 else Seq(words)
    return x


def seq(*items) -> Seq:
    return Seq(tuple(_el(i) for i in items))


def alt(*options) -> Alt:
    return Alt(tuple(_el(o) for o in options))


def opt(item) -> Opt:
    return Opt(_el(item))


PLAIN_LETTERS = Alt(tuple(Word(f.lower(), spoken=f"{f.lower()}.") for f in FIRES))
NATO_LETTERS = Alt(tuple(Word(NATO[f]) for f in FIRES))
ACT = Ref("act")
RULES: dict[str, object] = {
    "letter": Alt(PLAIN_LETTERS.options + NATO_LETTERS.options),
    "fire": seq(opt("fire"), Ref("letter")),
    "act": alt(seq(alt("take", "extinguish"), Ref("fire")), "wait"),
    "you": alt(seq("robot", opt("you")), "you"),
    "me": seq("i", opt("will")),
}
FORMS: tuple[Form, ...] = (
    Form("robot_only", "suggest", seq(opt(Ref("you")), Slot("robot", ACT))),
    Form("human_only", "update", seq(Ref("me"), Slot("human", ACT))),
    Form(
        "joint_you_first",
        "suggest",
        seq(
            opt("i suggest"),
            Ref("you"),
            Slot("robot", ACT),
            opt("and"),
            Ref("me"),
            Slot("human", ACT),
        ),
    ),
    Form(
        "joint_me_first",
        "suggest",
        seq(
            opt("i suggest"),
            Ref("me"),
            Slot("human", ACT),
            opt("and"),
            Ref("you"),
            Slot("robot", ACT),
        ),
    ),
    Form("both", "suggest", seq(opt("we"), "both", Slot("both", ACT))),
    Form("accept", "accept", alt(seq(opt(alt("yes", "okay")), opt("i"), "accept"), "yes", "okay")),
    Form(
        "reject",
        "reject",
        seq(
            alt("no", seq(opt("no"), opt("i"), "reject")),
            opt(seq(Ref("me"), Slot("human", ACT), opt("instead"))),
        ),
    ),
)


def letter_rule(letters: str = "both") -> Alt:
    """The ``letter`` rule for a grammar that hears ``letters``: "both", "nato" or "plain"."""
    if letters not in GRAMMAR_LETTERS:
        raise InvalidParameterError(f"letters={letters!r}: expected one of {GRAMMAR_LETTERS}")
    both = RULES["letter"]
    assert isinstance(both, Alt)
    return {"both": both, "nato": NATO_LETTERS, "plain": PLAIN_LETTERS}[letters]


END = "$"  # a trie key: a sentence may end here


def sentences(element) -> list[list[str]]:
    """Every sentence of a language element, as lists of words."""
    if isinstance(element, Word):
        return [[element.text]]
    if isinstance(element, Seq):
        out: list[list[str]] = [[]]
        for item in element.items:
            out = [a + b for a in out for b in sentences(item)]
        return out
    if isinstance(element, Alt):
        return [s for o in element.options for s in sentences(o)]
    if isinstance(element, Opt):
        return [[], *sentences(element.item)]
    if isinstance(element, Ref):
        return sentences(RULES[element.rule])
    if isinstance(element, Slot):
        return sentences(element.item)
    raise TypeError(f"not a language element: {element!r}")


@cache
def sentence_trie() -> dict:
    """Every sentence of the language as a trie of words (:data:`END` where one may end)."""
    root: dict = {}
    for form in FORMS:
        for words in sentences(form.element):
            node = root
            for w in words:
                node = node.setdefault(w, {})
            node[END] = True
    return root


# -- the parser -------------------------------------------------------------------------------

FILLERS = frozenset("um umm uh uhh er erm ah hmm mm oh hey please the so well now then".split())
CONTRACTIONS = {"i'll": "i will", "we'll": "we will", "i'd": "i would"}
ALIASES = {
    # sound-alikes a free-form recognizer (vosk) may write for the letters and NATO words
    "ay": "a",
    "bee": "b",
    "be": "b",
    "see": "c",
    "sea": "c",
    "dee": "d",
    "alfa": "alpha",
    "charley": "charlie",
    "charly": "charlie",
    "ok": "okay",
    "yeah": "yes",
}
_LETTER_WORDS = {f.lower(): f for f in FIRES} | {v: k for k, v in NATO.items()}
_NON_SPEECH = re.compile(r"<[^>]*>|\[[^\]]*\]|\+\+[^+]*\+\+|\(null\)")


def normalize(text: str) -> list[str]:
    """Lower-case words without punctuation, recognizer markers (``<sil>``, ``[noise]``),
    fillers ("um", "please", "the"), contractions expanded and sound-alikes mapped."""
    text = _NON_SPEECH.sub(" ", text.lower())
    text = text.replace("\u2019", "'")
    words: list[str] = []
    for raw in re.sub(r"[^a-z' ]+", " ", text).split():
        for w in CONTRACTIONS.get(raw, raw).split():
            w = ALIASES.get(w.strip("'"), w.strip("'"))
            if w and w not in FILLERS:
                words.append(w)
    return words


def _regex(element, slots: list[str]) -> str:
    """The regular expression of ``element`` over words each followed by one space."""
    if isinstance(element, Word):
        return re.escape(element.text + " ")
    if isinstance(element, Seq):
        return "".join(_regex(i, slots) for i in element.items)
    if isinstance(element, Alt):
        return "(?:" + "|".join(_regex(o, slots) for o in element.options) + ")"
    if isinstance(element, Opt):
        return "(?:" + _regex(element.item, slots) + ")?"
    if isinstance(element, Ref):
        return _regex(RULES[element.rule], slots)
    if isinstance(element, Slot):
        slots.append(element.who)
        return f"(?P<{element.who}>" + _regex(element.item, slots) + ")"
    raise TypeError(f"not a language element: {element!r}")


@cache
def _compiled() -> tuple[tuple[Form, re.Pattern], ...]:
    out = []
    for form in FORMS:
        slots: list[str] = []
        out.append((form, re.compile(_regex(form.element, slots))))
    return tuple(out)


def _action(words: str) -> str:
    """The action inside a matched ``act``: a fire letter or WAIT."""
    for w in words.split():
        if w == "wait":
            return WAIT
        if w in _LETTER_WORDS:
            return _LETTER_WORDS[w]
    raise AssertionError(f"no action in {words!r}")  # unreachable: the rule always names one


def parse(text: str) -> Command | SayAgain:
    """The command said in ``text``, or :class:`SayAgain`. Never raises on a string."""
    if not isinstance(text, str):
        raise InvalidParameterError(f"text={text!r}: expected a string")
    words = normalize(text)
    if not words:
        return SayAgain(text, "nothing heard")
    if len(words) > MAX_WORDS:
        return SayAgain(text, f"too long for a command ({len(words)} words > {MAX_WORDS})")
    joined = " ".join(words) + " "
    for form, pattern in _compiled():
        m = pattern.fullmatch(joined)
        if m is None:
            continue
        found = {k: _action(v) for k, v in m.groupdict().items() if v is not None}
        both = found.pop("both", None)
        human = found.get("human", both)
        robot = found.get("robot", both)
        return Command(form.kind, human, robot)
    return SayAgain(text, f"not a command: {' '.join(words)!r}")


# -- spoken sentences -------------------------------------------------------------------------


def say_letter(fire: str, letters: str = "nato") -> str:
    """A fire letter as spoken: its NATO word, or the letter itself."""
    if fire not in FIRES:
        raise InvalidParameterError(f"fire {fire!r}: expected one of {FIRES}")
    if letters not in LETTER_STYLES:
        raise InvalidParameterError(f"letters={letters!r}: expected one of {LETTER_STYLES}")
    return NATO[fire] if letters == "nato" else fire


def say_act(action: str, letters: str = "nato", *, verb: str = "take", fire: bool = True) -> str:
    """'take fire bravo', 'extinguish fire C', 'take B' or 'wait'."""
    if action == WAIT:
        return "wait"
    name = say_letter(action, letters)
    return f"{verb} fire {name}" if fire else f"{verb} {name}"


def command_sentence(command: Command, letters: str = "nato") -> str:
    """The canonical sentence for ``command`` (what a scripted partner says); parses back to
    ``command``."""
    h, r = command.human, command.robot
    if command.kind == "accept":
        return "accept"
    if command.kind == "reject":
        return "reject" if h is None else f"no, I will {say_act(h, letters)} instead"
    if command.kind == "update":
        assert h is not None  # an update names the speaker's action (Command checks it)
        return f"I will {say_act(h, letters)}"
    assert r is not None  # a suggestion names the robot's action (Command checks it)
    if h is None:
        return f"robot, {say_act(r, letters, verb='extinguish')}"
    if h == r:
        return f"both {say_act(h, letters)}"
    return f"you {say_act(r, letters, fire=False)} and I {say_act(h, letters, fire=False)}"


def utterances(letters: str = "nato") -> list[tuple[str, Command]]:
    """Every command of the language, each in its canonical sentence, plus the second phrasing
    of the robot-only suggestion ("you take fire X") — the accuracy benchmark's set."""
    out: list[tuple[str, Command]] = []
    for r in ACTIONS:
        out.append(
            (command_sentence(Command("suggest", None, r), letters), Command("suggest", None, r))
        )
        out.append((f"you {say_act(r, letters)}", Command("suggest", None, r)))
    for h in ACTIONS:
        out.append((command_sentence(Command("update", h), letters), Command("update", h)))
    for r in ACTIONS:
        for h in ACTIONS:
            cmd = Command("suggest", h, r)
            out.append((command_sentence(cmd, letters), cmd))
    out.append(("accept", Command("accept")))
    out.append(("reject", Command("reject")))
    for h in ACTIONS:
        cmd = Command("reject", h)
        out.append((command_sentence(cmd, letters), cmd))
    return out


_FIRE_LETTER = re.compile(r"\bfire ([A-E])\b")


def message_sentence(message: Message, action_names: Sequence[str], letters: str = "nato") -> str:
    """The robot's (or partner's) message as a sentence to speak: the team protocol's plain
    English with fire letters as NATO words ("I suggest: you take fire bravo, I take fire
    delta.")."""
    if letters not in LETTER_STYLES:
        raise InvalidParameterError(f"letters={letters!r}: expected one of {LETTER_STYLES}")
    text = message.text(action_names)
    if letters == "plain":
        return text
    return _FIRE_LETTER.sub(lambda m: "fire " + say_letter(m.group(1), letters), text)
