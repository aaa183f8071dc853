"""The layer contract: every import (module level or inside a function) points down the stack

    domains ← learning ← team ← experiments ← embodiments (tabletop, hardware) ← cli

and nothing imports the checkout's top-level folders ``tabletop``/``hardware`` by those names (they
install only as ``perturb_robot.tabletop`` / ``perturb_robot.hardware``). The graph is read from
the source with :mod:`ast`, so a lazy import inside a function counts like any other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "perturb_robot"

# Higher number = higher layer. Modules directly in perturb_robot/ (errors, vocabulary, _jit) sit
# below everything; the command line sits on top.
LAYERS: dict[str, int] = {
    "domains": 1,
    "learning": 2,
    "team": 3,
    "experiments": 4,
    "envs": 4,
    "tabletop": 5,
    "hardware": 5,
    "web": 5,
    "cli": 7,
}
ALIASES = {"__main__": "cli"}
FOUNDATION = 0
# Embodiments and the browser front end are peers; the hardware session may drive the tabletop
# arm and the browser may show either, never the reverse.
PEER_EDGES = {("hardware", "tabletop"), ("web", "tabletop"), ("web", "hardware")}


def _layer_of(module: str) -> tuple[str, int]:
    parts = module.split(".")
    if parts[0] != "perturb_robot" or len(parts) == 1:
        return ("", FOUNDATION)
    name = ALIASES.get(parts[1], parts[1])
    return (name, LAYERS.get(name, FOUNDATION))


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                keep = len(base) - node.level + (1 if is_pkg else 0)
                target = ".".join(base[:keep] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
    return found


def _source_files() -> list[Path]:
    # The package as installed: perturb_robot/ with its linked-in tabletop/ and hardware/.
    return sorted(p for p in PACKAGE.rglob("*.py") if "build" not in p.parts)


def test_package_links_the_embodiments_in():
    for name in ("tabletop", "hardware", "models"):
        assert (PACKAGE / name).is_dir(), f"perturb_robot/{name} must link the {name}/ folder"


def _upward(module: str, target: str) -> bool:
    """Whether ``module`` importing ``target`` breaks the layers."""
    if not target.startswith("perturb_robot"):
        return False
    src_name, src_layer = _layer_of(module)
    dst_name, dst_layer = _layer_of(target)
    if dst_name == src_name or (src_name, dst_name) in PEER_EDGES:
        return False
    return dst_layer >= src_layer and not (dst_layer == FOUNDATION == src_layer)


def test_every_import_points_down_the_layers():
    violations = []
    for path in _source_files():
        module = _module_name(path)
        for lineno, target in _imports(path, module):
            if _upward(module, target):
                where = path.relative_to(ROOT)
                violations.append(f"{where}:{lineno} {module} imports {target}")
    assert not violations, "imports against the layers:\n" + "\n".join(violations)


@pytest.mark.parametrize("top", ["tabletop", "hardware", "models"])
def test_no_top_level_import_of_checkout_folders(top):
    offenders = []
    for path in [*_source_files(), *sorted((ROOT / "tests").rglob("*.py"))]:
        for lineno, target in _imports(path, _module_name(path) if PACKAGE in path.parents else ""):
            if target == top or target.startswith(top + "."):
                offenders.append(f"{path.relative_to(ROOT)}:{lineno} imports {target}")
    assert not offenders, "\n".join(offenders)


@pytest.mark.parametrize(
    ("module", "target", "bad"),
    [
        ("perturb_robot.learning.adapt", "perturb_robot.team.session", True),
        ("perturb_robot.domains.fire", "perturb_robot.learning", True),
        ("perturb_robot.team.session", "perturb_robot.tabletop.embodiment", True),
        ("perturb_robot.experiments.sweep", "perturb_robot.cli", True),
        ("perturb_robot.tabletop.env", "perturb_robot.hardware.link", True),
        ("perturb_robot.errors", "perturb_robot.domains", True),
        ("perturb_robot.cli", "perturb_robot.hardware.link", False),
        ("perturb_robot.hardware.session_io", "perturb_robot.tabletop.embodiment", False),
        ("perturb_robot.team.session", "perturb_robot.learning.adapt", False),
        ("perturb_robot.domains.fire", "perturb_robot.errors", False),
    ],
)
def test_the_contract_judges_edges(module, target, bad):
    assert _upward(module, target) is bad


def test_the_contract_reads_lazy_and_relative_imports(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from ..team import session\n    import perturb_robot.cli\n")
    found = _imports(src, "perturb_robot.learning.m")
    assert found == [(2, "perturb_robot.team"), (3, "perturb_robot.cli")]
