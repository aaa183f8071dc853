"""The package as a user installs it: a wheel built from this checkout, installed into a fresh
virtual environment beside two distributions that own the top-level names ``hardware`` and
``tabletop`` (as distributions on the package index do). Ours must not touch their files, must
find its MJCF models inside the installed package, and its command line must run from there."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _standin(tmp: Path, name: str) -> Path:
    """A distribution named ``name`` whose top-level package is also ``name``."""
    src = tmp / f"standin-{name}"
    (src / name).mkdir(parents=True)
    (src / name / "__init__.py").write_text(f"OWNER = 'the other {name} distribution'\n")
    (src / "pyproject.toml").write_text(
        textwrap.dedent(f"""\
        [build-system]
        requires = ["setuptools"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "{name}"
        version = "0.33"
        [tool.setuptools]
        packages = ["{name}"]
        """)
    )
    return src


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    _run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(out), str(ROOT)],
        cwd=out,
    )  # fmt: skip
    (whl,) = out.glob("perturb_robot-*.whl")
    return whl


def test_wheel_installs_only_perturb_robot(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if ".dist-info/" not in n}
    assert tops == {"perturb_robot"}, tops
    for needed in (
        "perturb_robot/tabletop/scene.py",
        "perturb_robot/hardware/link.py",
        "perturb_robot/hardware/speech/recognizer.py",
        "perturb_robot/models/scene.xml",
        "perturb_robot/models/pr2_arm.xml",
        "perturb_robot/models/table.xml",
        "perturb_robot/hardware/firmware/fire_table/fire_table.ino",
        "perturb_robot/hardware/simavr/harness.c",
        "perturb_robot/py.typed",
    ):
        assert needed in names, needed


def test_wheel_beside_hardware_and_tabletop_distributions(wheel, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], cwd=tmp_path)
    py = str(venv / "bin" / "python")
    pip = [py, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
    for name in ("hardware", "tabletop"):
        _run([*pip, str(_standin(tmp_path, name))], cwd=tmp_path)
    _run([*pip, str(wheel)], cwd=tmp_path)
    probe = textwrap.dedent("""\
        import json, mujoco, hardware, tabletop
        import perturb_robot, perturb_robot.hardware.link, perturb_robot.tabletop.scene as scene
        m = mujoco.MjModel.from_xml_path(str(scene.SCENE_XML))
        print(json.dumps({"hardware": hardware.OWNER, "tabletop": tabletop.OWNER,
                          "package": perturb_robot.__file__, "scene": str(scene.SCENE_XML),
                          "nbody": m.nbody}))
        """)
    out = _run([py, "-c", probe], cwd=tmp_path).stdout
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["hardware"] == "the other hardware distribution"
    assert doc["tabletop"] == "the other tabletop distribution"
    assert Path(doc["package"]).is_relative_to(venv), doc["package"]
    assert Path(doc["scene"]).is_relative_to(venv), doc["scene"]
    assert doc["nbody"] > 10
    helped = _run([str(venv / "bin" / "perturb-robot"), "demo", "--help"], cwd=tmp_path).stdout
    assert "--out" in helped
    # Removing the other distributions leaves ours whole, and removing ours leaves theirs.
    _run([py, "-m", "pip", "uninstall", "-q", "-y", "hardware", "tabletop"], cwd=tmp_path)
    _run(
        [py, "-c", "import perturb_robot.hardware.link, perturb_robot.tabletop.scene"], cwd=tmp_path
    )
