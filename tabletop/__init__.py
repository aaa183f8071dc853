"""The MuJoCo embodiment of the fire task: a PR2-like arm pressing physics buttons under lit cups.

The abstract fire MDP is the authority on state: the scene mirrors it (lights, charred cups) and
reports actions (button presses); it never invents state. This package imports
``perturb_robot``; the engine never imports it.
"""

import os as _os
import subprocess as _subprocess
import sys as _sys


def _choose_gl() -> None:
    """Headless rendering: EGL if it works here, else OSMesa (decided before MuJoCo loads)."""
    if "MUJOCO_GL" in _os.environ or "mujoco" in _sys.modules:
        return
    probe = "import mujoco; mujoco.GLContext(8, 8).make_current()"
    env = {**_os.environ, "MUJOCO_GL": "egl"}
    try:
        ok = (
            _subprocess.run(
                [_sys.executable, "-c", probe], env=env, capture_output=True, timeout=60
            ).returncode
            == 0
        )
    except (OSError, _subprocess.TimeoutExpired):
        ok = False
    _os.environ["MUJOCO_GL"] = "egl" if ok else "osmesa"


_choose_gl()
