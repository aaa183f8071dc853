"""Command-line options declared once, on the configuration dataclasses (CleanRL's one typed
config as the single source of options).

A config field becomes an option by its :func:`option` metadata: the field's name gives the flag
(``eval_episodes`` → ``--eval-episodes``), its default the default ``--help`` shows, the metadata
the help text, the choices and how one word is parsed. A field holding a nested config
(``params: QParams``) contributes that config's options under their own heading.
:func:`add_options` puts a config's options on an argparse parser; :func:`from_args` builds the
config from what the command line gave, every field not given keeping the dataclass's default
(and the dataclass validating the whole). This module imports nothing heavy: ``--help`` stays
fast however many configs the commands show.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import MISSING, dataclass
from typing import Any, TypeVar

from perturb_robot.errors import InvalidParameterError

T = TypeVar("T")
_KEY = "perturb_robot.option"
_SEP = "__"


@dataclass(frozen=True)
class Option:
    """How one config field appears on the command line.

    help: the text ``--help`` shows (the default is appended). flag: the option's name when not
    ``--field-name``. parse: one word → a value (default: by the default's type). many: one or
    more words → a tuple. choices, metavar: as argparse has them. default_text: what the
    default means when it is computed later (a ``None`` default). prefix: for a nested config,
    put before each of its flags (``rbm-`` → ``--rbm-epochs``).
    """

    help: str
    flag: str | None = None
    parse: Callable[[str], Any] | None = None
    many: bool = False
    choices: tuple | None = None
    metavar: str | None = None
    default_text: str | None = None
    prefix: str = ""


def option(
    default: Any = MISSING,
    *,
    help: str,
    default_factory: Any = MISSING,
    **kw: Any,
) -> Any:
    """A dataclass field that is also a command-line option (see :class:`Option`)."""
    meta = {_KEY: Option(help=help, **kw)}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# -- parsing one word ----------------------------------------------------------------------
def parse_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def parse_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def parse_seed(text: str) -> int:
    """A seed: an integer >= 0 (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer >= 0") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative: expected an integer >= 0")
    return value


_PAIR = "W,D (fire: wind,dryness) or ROW,COL (grid: the goal's cell)"


def parse_pair(text: str) -> tuple[float, float] | tuple[int, int]:
    """A task key ``A,B`` (fire ``W,D``, grid goal ``ROW,COL``; brackets allowed); the config
    checks the range for its domain."""
    parts = text.strip("[]() ").replace(" ", "").split(",")
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not of the form {_PAIR}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"{text!r} is not of the form {_PAIR}")
    if a == int(a) and b == int(b):
        return (int(a), int(b))
    return (a, b)


def _by_default(value: Any) -> Callable[[str], Any]:
    if isinstance(value, bool):
        raise TypeError("a bool option is a flag")
    if isinstance(value, int):
        return parse_int
    if isinstance(value, float):
        return parse_float
    return str


def _show(value: Any, sep: str = " ") -> str:
    if isinstance(value, tuple | list):
        return sep.join(_show(v, ",") for v in value) or "none"
    if isinstance(value, float) and value == int(value) and abs(value) < 1e15:
        return f"{value:g}"
    return str(value)


# -- fields --------------------------------------------------------------------------------
def _default(f: dataclasses.Field) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def _options(cls: type, path: str = "", prefix: str = ""):
    """(dest, flag, field, Option, default) for each option of ``cls``, nested configs flattened;
    a nested config yields ``(path, None, field, Option, default)`` first, as its heading."""
    for f in dataclasses.fields(cls):
        opt = f.metadata.get(_KEY)
        if opt is None:
            continue
        dest = f"{path}{f.name}"
        default = _default(f)
        if dataclasses.is_dataclass(default):
            yield dest, None, f, opt, default
            yield from _options(type(default), dest + _SEP, prefix + opt.prefix)
            continue
        flag = opt.flag or "--" + prefix + f.name.replace("_", "-")
        yield dest, flag, f, opt, default


def add_options(
    parser: argparse.ArgumentParser,
    cls: type,
    *,
    skip: Iterable[str] = (),
    defaults: dict[str, Any] | None = None,
) -> None:
    """Add ``cls``'s options to ``parser``. ``skip``: field names (or ``a__b`` paths) to leave
    out; ``defaults``: a command's own defaults, shown in ``--help`` and used by
    :func:`from_args` (they still go through the dataclass's validation)."""
    skipped = set(skip)
    shown = dict(defaults or {})
    dests: list[str] = []
    group: Any = parser
    for dest, flag, _f, opt, default in _options(cls):
        if dest in skipped or any(dest.startswith(s + _SEP) for s in skipped):
            continue
        if flag is None:
            group = parser.add_argument_group(opt.help)
            continue
        if not dest.count(_SEP):
            group = parser
        default = shown.get(dest, default)
        kw: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS}
        text = opt.default_text or _show(default)
        if isinstance(default, bool):
            kw["action"] = argparse.BooleanOptionalAction
            text = "on" if default else "off"
        else:
            first = default[0] if opt.many and default else default
            kw["type"] = opt.parse or _by_default(first)
            if opt.many:
                kw["nargs"] = "+"
            if opt.choices is not None:
                kw["choices"] = opt.choices
            if opt.choices is None:
                kw["metavar"] = opt.metavar or dest.rsplit(_SEP, 1)[-1].upper()
        kw["help"] = f"{opt.help} (default: {text})"
        group.add_argument(flag, **kw)
        dests.append(dest)
    parser.set_defaults(**{_key(cls): (shown, tuple(dests))})


def _key(cls: type) -> str:
    return f"_options_{cls.__module__}.{cls.__qualname__}"


def from_args(
    cls: type[T], args: argparse.Namespace, base: dict[str, Any] | None = None, **overrides: Any
) -> T:
    """``cls`` from the options the command line gave, every other field at the command's
    default (:func:`add_options`), then ``base`` (a profile such as ``--quick``; field names or
    ``a__b`` paths), then the dataclass's; ``overrides`` (field names) win over everything."""
    shown, dests = getattr(args, _key(cls), ({}, ()))
    values = {**shown, **(base or {})}
    values.update({k: v for k, v in vars(args).items() if k in dests})
    try:
        return _build(cls, values, "", overrides)
    except InvalidParameterError as exc:  # name the option the value came from
        flags = {flag: dest for dest, flag, *_ in _options(cls) if flag and dest in vars(args)}
        for flag, dest in flags.items():
            if str(exc).startswith(dest.rsplit(_SEP, 1)[-1] + "="):
                raise InvalidParameterError(f"{flag}: {exc}") from None
        raise


def _build(cls: type[T], values: dict[str, Any], path: str, overrides: dict[str, Any]) -> T:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        dest = f"{path}{f.name}"
        if not path and f.name in overrides:
            kw[f.name] = overrides[f.name]
            continue
        default = _default(f)
        if f.metadata.get(_KEY) is not None and dataclasses.is_dataclass(default):
            prefix = dest + _SEP
            if any(k.startswith(prefix) for k in values):
                kw[f.name] = _build(type(default), values, prefix, {})
            continue
        if dest in values and f.metadata.get(_KEY) is not None:
            value = values[dest]
            kw[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**kw)
