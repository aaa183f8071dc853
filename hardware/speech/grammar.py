"""The JSGF grammar (pocketsphinx) and the phrase list (vosk), generated from the command
language of :mod:`perturb_robot.hardware.speech.commands` — the same tree the parser is compiled
from."""

from __future__ import annotations

from perturb_robot.hardware.speech.commands import (
    FORMS,
    LETTER_STYLES,
    RULES,
    Alt,
    Opt,
    Ref,
    Seq,
    Slot,
    Word,
    letter_rule,
    normalize,
    utterances,
)

GRAMMAR_NAME = "robot_commands"
TOP_RULE = "command"


def _jsgf(element) -> str:
    if isinstance(element, Word):
        return element.token
    if isinstance(element, Seq):
        return " ".join(_jsgf(i) for i in element.items)
    if isinstance(element, Alt):
        return "(" + " | ".join(_jsgf(o) for o in element.options) + ")"
    if isinstance(element, Opt):
        return "[" + _jsgf(element.item) + "]"
    if isinstance(element, Ref):
        return f"<{element.rule}>"
    if isinstance(element, Slot):
        return _jsgf(element.item)
    raise TypeError(f"not a language element: {element!r}")


def jsgf(letters: str = "both") -> str:
    """The grammar as JSGF text. ``letters``: "both" (A–E and alpha…echo), "nato" or "plain"."""
    rules = dict(RULES, letter=letter_rule(letters))
    lines = ["#JSGF V1.0;", "", f"grammar {GRAMMAR_NAME};", ""]
    lines += [f"<{name}> = {_jsgf(element)};" for name, element in rules.items()]
    lines += [f"<{form.name}> = {_jsgf(form.element)};" for form in FORMS]
    lines.append(f"public <{TOP_RULE}> = " + " | ".join(f"<{f.name}>" for f in FORMS) + ";")
    return "\n".join(lines) + "\n"


def _words(element, out: set[str], spoken: bool) -> None:
    if isinstance(element, Word):
        out.add(element.token if spoken else element.text)
    elif isinstance(element, Seq):
        for i in element.items:
            _words(i, out, spoken)
    elif isinstance(element, Alt):
        for o in element.options:
            _words(o, out, spoken)
    elif isinstance(element, Opt | Slot):
        _words(element.item, out, spoken)
    elif isinstance(element, Ref):
        _words(RULES[element.rule], out, spoken)
    else:
        raise TypeError(f"not a language element: {element!r}")


def vocabulary(*, spoken: bool = False) -> list[str]:
    """Every word of the language, sorted; ``spoken=True`` gives the recognizer's spellings
    (``a.`` for the letter A)."""
    out: set[str] = set()
    for form in FORMS:
        _words(form.element, out, spoken)
    return sorted(out)


def phrases() -> list[str]:
    """The vosk phrase list: every command's sentence with NATO and with plain letters, each
    sentence's words alone (vosk may join them in other orders; the parser checks), and
    ``[unk]`` so that other speech is not forced onto a command."""
    out: list[str] = []
    for letters in LETTER_STYLES:
        for text, _ in utterances(letters):
            sentence = " ".join(normalize(text))
            if sentence not in out:
                out.append(sentence)
    out += [w for w in vocabulary() if w not in out]
    out.append("[unk]")
    return out
