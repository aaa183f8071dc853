"""The participant log's records, one ``TypedDict`` per kind: the one schema that the writer
(:class:`~perturb_robot.team.log.SessionLog`, the session engine), resume and
:mod:`perturb_robot.experiments.analysis` share, so a field renamed here is a type error in all
three (mypy, tests/test_types.py).

Each field's annotation also carries its check, ``Annotated[type, Check(test, "expected")]``:
:func:`~perturb_robot.team.log.validate_record` reads the checks from here, so the types and the
validation are one table. ``NotRequired`` fields may be absent (logs of older sessions lack some);
a key no class names is allowed and left unchecked. On disk a record is one JSON object whose
keys come in the order ``schema, kind, seq, time`` and then the fields as the writer passed them.
"""

# No ``from __future__ import annotations`` here: on Python 3.11 a TypedDict needs its
# annotations evaluated to tell NotRequired fields apart (``__required_keys__``).

import math
import re
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, NotRequired, TypedDict

__all__ = [
    "DECIDERS",
    "INITIATORS",
    "MESSAGE_TYPES",
    "PARTICIPANT_ID_RULE",
    "PHASES",
    "POST_SESSION",
    "RECORD_FIELDS",
    "RECORD_KINDS",
    "SCHEMA_VERSION",
    "SENDERS",
    "Check",
    "Common",
    "EventFields",
    "EventRecord",
    "HeaderFields",
    "HeaderRecord",
    "MessageRecord",
    "QuestionnaireFields",
    "QuestionnaireRecord",
    "Record",
    "RoundFields",
    "RoundRecord",
    "StepFields",
    "StepRecord",
    "field_checks",
    "is_likert",
    "is_participant",
]

SCHEMA_VERSION = 1
INITIATORS = ("robot", "human")
SENDERS = ("robot", "human")
MESSAGE_TYPES = ("suggest", "update", "accept", "reject")
DECIDERS = ("partner", "robot", "robot-timeout")
PHASES = ("start", "end")
#: The ``session`` of the post-experiment questionnaire (§7.1, §8), asked once after the tests.
POST_SESSION = "post-experiment"
#: A participant id: a name that is also a safe file name (it names ``<id>.jsonl``).
PARTICIPANT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", re.ASCII)
PARTICIPANT_ID_RULE = (
    "1 to 64 ASCII letters, digits, '-' or '_', starting with a letter or digit "
    "(pattern [A-Za-z0-9][A-Za-z0-9_-]{0,63})"
)


@dataclass(frozen=True)
class Check:
    """How a field is validated: ``test(value)`` is true for a valid value; ``expected`` says
    what a valid one is (in the one-line error)."""

    test: Callable[[Any], bool]
    expected: str


# --- value checks ---------------------------------------------------------------------------


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _is_int_list(v: Any) -> bool:
    return isinstance(v, list) and all(_is_int(x) for x in v)


def _is_num_tree(v: Any) -> bool:
    return _is_num(v) or (isinstance(v, list) and all(_is_num_tree(x) for x in v))


def is_likert(v: Any) -> bool:
    return _is_int(v) and 1 <= v <= 5


def is_participant(v: Any) -> bool:
    return isinstance(v, str) and PARTICIPANT_ID.fullmatch(v) is not None


def _choices(options: Sequence[str]) -> str:
    return " or ".join(repr(o) for o in options)


def _one_of(options: Sequence[str]) -> Check:
    return Check(lambda v: isinstance(v, str) and v in options, _choices(options))


NAT = Check(lambda v: _is_int(v) and v >= 0, "an int >= 0")
INT = Check(_is_int, "an int")
NAME = Check(lambda v: isinstance(v, str) and v != "", "a non-empty string")
SESSION = Check(NAME.test, "a non-empty string such as 'practice-1', 'train-1' or 'test-2'")
NUMBER = Check(_is_num, "a finite number")
SECONDS = Check(lambda v: _is_num(v) and v >= 0, "a finite number >= 0")
UNIX_TIME = Check(SECONDS.test, "unix seconds")
BOOL = Check(lambda v: isinstance(v, bool), "true or false")
OBJECT = Check(lambda v: isinstance(v, dict), "a JSON object")
LIST = Check(lambda v: isinstance(v, list), "a list")
FIRES = Check(_is_int_list, "a list of ints (the fire intensities)")
TASK = Check(lambda v: _is_int_list(v) and len(v) == 2, "a list of 2 ints [wind, dryness]")
JOINT = Check(TASK.test, "a list of 2 ints [a_h, a_r]")
MESSAGES = Check(LIST.test, "a list of message objects")
THRESHOLDS = Check(
    lambda v: isinstance(v, dict) and all(_is_num(v.get(k)) for k in ("eps_sugg", "eps_acc")),
    "{'eps_sugg': number, 'eps_acc': number}",
)
Q_VALUES = Check(
    lambda v: isinstance(v, dict) and all(_is_num_tree(x) for x in v.values()),
    "an object of name -> number or list of numbers",
)
ANSWERS = Check(
    lambda v: isinstance(v, dict) and all(x is None or is_likert(x) for x in v.values()),
    "an object of statement -> Likert answer (an int 1..5, or null when not answered)",
)


# --- the records ----------------------------------------------------------------------------


class Common(TypedDict):
    """What every record carries; the log sets these (with ``kind``), never the writer."""

    schema: int
    seq: Annotated[int, NAT]
    time: Annotated[float, UNIX_TIME]


class MessageRecord(TypedDict):
    """One message of a step's exchange (Fig. 9): who sent it, what it is, what it said."""

    sender: str  # "robot" or "human"
    type: str  # "suggest", "update", "accept" or "reject"
    text: str
    human_action: NotRequired[int]
    robot_action: NotRequired[int]


class Thresholds(TypedDict):
    eps_sugg: float
    eps_acc: float


class HeaderFields(TypedDict):
    """Line 1: whose log it is and how the session runs (``config``)."""

    participant: Annotated[str, Check(is_participant, PARTICIPANT_ID_RULE)]
    condition: Annotated[str, NAME]
    created: Annotated[str, NAME]
    package_version: Annotated[str, NAME]
    config: Annotated[dict[str, Any], OBJECT]


class StepFields(TypedDict):
    """One step of a round: the exchange, the joint action and what it did."""

    session: Annotated[str, SESSION]
    round: Annotated[int, NAT]
    step: Annotated[int, NAT]
    state: Annotated[list[int], FIRES]
    step_state: NotRequired[Annotated[int, NAT]]  # the state's index (resume replays from it)
    initiator: Annotated[str, _one_of(INITIATORS)]
    messages: Annotated[list[MessageRecord], MESSAGES]
    joint_action: Annotated[list[int], JOINT]
    next_state: Annotated[list[int], FIRES]
    next_state_index: NotRequired[Annotated[int, NAT]]
    reward: Annotated[float, NUMBER]
    done: NotRequired[Annotated[bool, BOOL]]
    seconds: Annotated[float, SECONDS]
    decision_seconds: NotRequired[Annotated[float, SECONDS]]
    thresholds: Annotated[Thresholds, THRESHOLDS]
    q_values: Annotated[dict[str, float | list[float]], Q_VALUES]
    timed_out: Annotated[bool, BOOL]
    decided_by: Annotated[str, _one_of(DECIDERS)]
    robot_q: NotRequired[Annotated[int, NAT]]  # the robot's library entry in use
    embodiment: NotRequired[Annotated[dict[str, Any], OBJECT]]  # what the presses reported
    speech: NotRequired[Annotated[list[Any], LIST]]  # what speech heard (a spoken partner)
    task: NotRequired[Annotated[list[int], TASK]]


class RoundFields(TypedDict):
    """A round's start or end marker; the end has the round's accumulated reward."""

    session: Annotated[str, SESSION]
    round: Annotated[int, NAT]
    phase: Annotated[str, _one_of(PHASES)]
    task: Annotated[list[int], TASK]
    model: NotRequired[Annotated[list[int], TASK]]  # the robot's approximate model (start)
    variant: NotRequired[Annotated[int, INT]]  # the training variant, -1 in a test (start)
    steps: NotRequired[Annotated[int, NAT]]  # the round's number of steps (end)
    team_reward: NotRequired[Annotated[float, NUMBER]]  # (end)


class QuestionnaireFields(TypedDict):
    """Likert answers: after a training round (its ``session``/``round``), or the
    post-experiment block (``session`` :data:`POST_SESSION`, ``round`` 0)."""

    session: Annotated[str, SESSION]
    round: Annotated[int, NAT]
    answers: Annotated[dict[str, int | None], ANSWERS]
    missing_reason: NotRequired[Annotated[str, NAME]]


class EventFields(TypedDict):
    """A free-form note (resume, abort, a stopped round); any further keys say more."""

    message: Annotated[str, NAME]


class HeaderRecord(Common, HeaderFields):
    kind: Literal["header"]


class StepRecord(Common, StepFields):
    kind: Literal["step"]


class RoundRecord(Common, RoundFields):
    kind: Literal["round"]


class QuestionnaireRecord(Common, QuestionnaireFields):
    kind: Literal["questionnaire"]


class EventRecord(Common, EventFields):
    kind: Literal["event"]


#: Any record, told apart by ``kind`` (``if rec["kind"] == "step":`` narrows it for mypy).
Record = HeaderRecord | StepRecord | RoundRecord | QuestionnaireRecord | EventRecord

#: kind -> the fields a record of that kind has besides :class:`Common`.
RECORD_FIELDS: dict[str, type] = {
    "header": HeaderFields,
    "step": StepFields,
    "round": RoundFields,
    "questionnaire": QuestionnaireFields,
    "event": EventFields,
}
RECORD_KINDS = tuple(RECORD_FIELDS)


def field_checks(cls: type) -> tuple[tuple[str, Check, bool], ...]:
    """``(field, check, required)`` of a record class, in its declaration order."""
    hints = typing.get_type_hints(cls, include_extras=True)
    required = cls.__required_keys__  # type: ignore[attr-defined]  # a TypedDict's
    out = []
    for name, hint in hints.items():
        while typing.get_origin(hint) in (NotRequired, typing.Required):
            hint = typing.get_args(hint)[0]
        checks = [m for m in getattr(hint, "__metadata__", ()) if isinstance(m, Check)]
        if name == "schema":
            continue  # checked on its own (its message names the version this code reads)
        if len(checks) != 1:  # a field of the schema is validated, or it is not in the schema
            raise TypeError(f"{cls.__name__}.{name}: expected Annotated[type, Check(...)]")
        out.append((name, checks[0], name in required))
    return tuple(out)
