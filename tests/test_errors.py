"""One error root: every exception class the package defines descends from PerturbRobotError
(warnings aside), so the command line maps each to one line and exit status 2 in one place.
Read from the source with ast, the linked-in tabletop/ and hardware/ included."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "perturb_robot"
ROOT = "PerturbRobotError"


def _classes() -> dict[str, tuple[str, list[str]]]:
    """Class name -> (where, its base names), over every module of the package."""
    out: dict[str, tuple[str, list[str]]] = {}
    files = [p for p in PACKAGE.rglob("*.py") if "build" not in p.parts]
    for sub in ("hardware", "tabletop"):  # linked folders: walk them explicitly
        files += [p for p in (PACKAGE / sub).resolve().rglob("*.py") if "build" not in p.parts]
    for path in set(files):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = [b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", "")
                         for b in node.bases]  # fmt: skip
                out[node.name] = (f"{path.name}:{node.lineno}", bases)
    return out


def _chain(name: str, classes: dict, seen: frozenset = frozenset()) -> set[str]:
    if name in seen or name not in classes:
        return {name}
    found = {name}
    for b in classes[name][1]:
        found |= _chain(b, classes, seen | {name})
    return found


def test_every_exception_descends_from_the_one_root():
    classes = _classes()
    assert ROOT in classes and len(classes) > 50
    builtin_errors = {n for n in dir(builtins) if isinstance(getattr(builtins, n), type)
                      and issubclass(getattr(builtins, n), BaseException)}  # fmt: skip
    strays = []
    for name, (where, _) in classes.items():
        chain = _chain(name, classes)
        if not chain & builtin_errors or name == ROOT:
            continue  # not an exception
        if any(issubclass(getattr(builtins, b), Warning) for b in chain & builtin_errors):
            continue
        if ROOT not in chain:
            strays.append(f"{name} ({where})")
    assert not strays, strays
