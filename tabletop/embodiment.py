"""The tabletop as a session embodiment: the same session engine as the abstract task, with every
joint action pressed on the physics table and the lights mirroring each new state.

:class:`TabletopEmbodiment` is one of the session's embodiments (beside, never around, the
participant who decides and answers): ``perform`` presses both buttons before the MDP steps (a
failed press raises :class:`~perturb_robot.tabletop.table.PressError`, so the MDP never steps
silently), ``step_done`` shows the new state in the lights. Frames can be rendered to a video, or
handed to ``on_frame`` (the browser's live view), while it runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from perturb_robot.domains.fire import decode_fire
from perturb_robot.tabletop.render import SceneRenderer, VideoWriter
from perturb_robot.tabletop.table import FireTable
from perturb_robot.team.roles import Embodiment

if TYPE_CHECKING:
    from perturb_robot.team.colearning import Round

LIGHTS_HOLD = 0.35  # s of simulated time to show the lights after a step


class TabletopEmbodiment(Embodiment):
    """The MuJoCo table: presses every joint action, shows every state."""

    name = "tabletop"

    def __init__(
        self,
        *,
        video: str | None = None,
        fps: int = 24,
        camera: str = "overview",
        on_frame: Callable[[np.ndarray], None] | None = None,
        shadows: bool = True,
        active: Callable[[Round], bool] | None = None,
    ):
        self.video = None
        self.renderer = None
        self.frames = 0
        self.extra_on_frame = on_frame
        self.active = active or (lambda rnd: True)  # which rounds it embodies (all by default)
        self._on = True
        self.table = FireTable(on_frame=self._frame if (video or on_frame) else None, fps=fps)
        if video or on_frame:
            self.renderer = SceneRenderer(self.table.scene.model, camera, shadows=shadows)
        if video:
            self.video = VideoWriter(video, fps=fps)
        self.reports: list[dict] = []
        self.lights_checked: list[bool] = []

    def _frame(self, data) -> None:
        assert self.renderer is not None
        img = self.renderer.frame(data)
        self.frames += 1
        if self.video:
            self.video.write(img)
        if self.extra_on_frame:
            self.extra_on_frame(img)

    # Embodiment ------------------------------------------------------------------------------
    def round_started(self, rnd, task, state: int) -> None:
        self._on = bool(self.active(rnd))
        if self._on:
            self.table.show(decode_fire(state))
            self.table.settle(LIGHTS_HOLD)

    def perform(self, state: int, human_action: int, robot_action: int) -> dict | None:
        if not self._on:
            return None
        report = self.table.execute(human_action, robot_action).to_dict()
        self.reports.append(report)
        return report

    def step_done(self, task, result, texts) -> None:
        if not self._on:
            return
        levels = decode_fire(result.next_state)
        self.table.show(levels)
        self.table.settle(LIGHTS_HOLD)
        shown = self.table.scene.lights.read()
        self.lights_checked.append(
            shown == tuple(self.table.scene.lights.lit_count(x) for x in levels)
        )

    def close(self) -> None:
        if self.video:
            self.video.close()
        if self.renderer:
            self.renderer.close()
