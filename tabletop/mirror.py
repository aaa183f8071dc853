"""The lights mirror the fire MDP's state, one way: 0–3 lights lit per intensity, none for no fire,
and a charred cup (no lights) for a house burned out (§7.2.2: "one light for low intensity, two for
medium, three for high and zero lights for no fire or burnout").
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from perturb_robot.domains.fire import BURNED, HOUSES, N_HOUSES
from perturb_robot.vocabulary import lit_lights

LIGHT_ON = np.array([1.0, 0.55, 0.05, 1.0])
LIGHT_OFF = np.array([0.18, 0.16, 0.14, 1.0])


class LightsMirror:
    """Writes the state into the model's geom colours (ids resolved once)."""

    def __init__(self, model: mujoco.MjModel, *, prefix: str = "") -> None:
        gid = mujoco.mjtObj.mjOBJ_GEOM
        self.model = model
        self.lights = np.array(
            [
                [mujoco.mj_name2id(model, gid, f"{prefix}light_{h}_{k}") for k in (1, 2, 3)]
                for h in HOUSES
            ]
        )
        self.cups = np.array([mujoco.mj_name2id(model, gid, f"{prefix}cup_{h}") for h in HOUSES])
        if (self.lights < 0).any() or (self.cups < 0).any():
            raise KeyError(f"the scene lacks light_X_k or cup_X geoms (prefix {prefix!r})")
        self.cup_rgba = model.geom_rgba[self.cups].copy()
        self.charred = np.array([0.08, 0.07, 0.06, 1.0])
        self.state: tuple[int, ...] | None = None

    lit_count = staticmethod(lit_lights)

    def show(self, intensities: Sequence[int]) -> None:
        levels = tuple(int(x) for x in intensities)
        if len(levels) != N_HOUSES or any(not 0 <= x <= BURNED for x in levels):
            raise ValueError(f"fire state {intensities!r}: expected {N_HOUSES} intensities 0..4")
        for i, x in enumerate(levels):
            n = self.lit_count(x)
            for k in range(3):
                self.model.geom_rgba[self.lights[i, k]] = LIGHT_ON if k < n else LIGHT_OFF
            self.model.geom_rgba[self.cups[i]] = self.charred if x == BURNED else self.cup_rgba[i]
        self.state = levels

    def read(self) -> tuple[int, ...]:
        """The lit count per cup as the scene shows it (for tests: lights match the MDP)."""
        on = np.isclose(self.model.geom_rgba[self.lights][..., :3], LIGHT_ON[:3]).all(axis=-1)
        return tuple(int(x) for x in on.sum(axis=1))
