"""Physics-backed presses: a button registers when its cap travels past a threshold *and* its touch
sensor fires; it re-arms only after the cap comes back (hysteresis).

Each button is a cap on a slide joint (travel 0 at rest, negative when pushed) with a touch sensor
on its top. :class:`ButtonBank` reads all of them from raw MuJoCo arrays (ids resolved once) and
turns the physics into press events.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from perturb_robot.domains.fire import HOUSES
from perturb_robot.errors import EmbodimentError

SIDES = ("robot", "human")
PRESS_TRAVEL = 0.006  # m: pressed beyond 6 mm of the 10 mm travel
RELEASE_TRAVEL = 0.003  # m: re-armed when back within 3 mm


class UnknownButtonError(EmbodimentError, KeyError):
    """A button name that the scene does not have."""


def button_name(side: str, house: str) -> str:
    if side not in SIDES or house not in HOUSES:
        raise UnknownButtonError(
            f"no button for side {side!r}, fire {house!r}: sides {SIDES}, fires {HOUSES}"
        )
    return f"button_{side}_{house}"


@dataclass
class PressEvent:
    side: str
    house: str
    time: float


class ButtonBank:
    """All ten buttons: travel, touch, and press registration with hysteresis."""

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        prefix: str = "",
        press: float = PRESS_TRAVEL,
        release: float = RELEASE_TRAVEL,
    ) -> None:
        if not 0 < release < press:
            raise ValueError(f"need 0 < release ({release}) < press ({press})")
        self.press, self.release = press, release
        self.names = [button_name(s, h) for s in SIDES for h in HOUSES]
        self.keys = [(s, h) for s in SIDES for h in HOUSES]
        jid, sid = [], []
        for n in self.names:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}{n}_joint")
            t = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"{prefix}{n}_touch")
            if j < 0 or t < 0:
                raise UnknownButtonError(f"the scene has no joint/touch sensor for {prefix}{n}")
            jid.append(j)
            sid.append(t)
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in jid])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in jid])
        self.sensor_adr = np.array([model.sensor_adr[t] for t in sid])
        self.down = np.zeros(len(self.names), dtype=bool)

    def travel(self, data: mujoco.MjData) -> np.ndarray:
        """How far each cap is pushed in (m, ≥ 0)."""
        return np.maximum(0.0, -data.qpos[self.qpos_adr])

    def touch(self, data: mujoco.MjData) -> np.ndarray:
        return data.sensordata[self.sensor_adr].copy()

    def update(self, data: mujoco.MjData) -> list[PressEvent]:
        """Call after each physics step; returns the presses that registered in it."""
        travel = self.travel(data)
        touch = data.sensordata[self.sensor_adr]
        events = []
        new = (~self.down) & (travel > self.press) & (touch > 0)
        for i in np.flatnonzero(new):
            events.append(PressEvent(*self.keys[i], float(data.time)))
        self.down |= new
        self.down &= ~(travel < self.release)
        return events

    def reset(self) -> None:
        self.down[:] = False

    def index(self, side: str, house: str) -> int:
        return self.names.index(button_name(side, house))
