"""Offscreen rendering of the table (perturb_robot.tabletop.render): the overview camera shows the
lights the
state asks for where SceneRenderer.project says they are, a burned house's cup is dark, and the
MP4/PNG writers produce files that decode."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest

import perturb_robot.tabletop  # noqa: F401  (chooses MUJOCO_GL before MuJoCo loads)

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("dm_control")
pytest.importorskip("imageio_ffmpeg")

from perturb_robot.domains.fire import HOUSES  # noqa: E402
from perturb_robot.tabletop.render import (  # noqa: E402
    HEIGHT,
    WIDTH,
    SceneRenderer,
    VideoWriter,
    count_frames,
    save_png,
)
from perturb_robot.tabletop.scene import FireTablePhysics  # noqa: E402

if not os.environ.get("MUJOCO_GL"):  # MuJoCo was imported before tabletop could choose
    pytest.skip(
        "MuJoCo was imported before tabletop set MUJOCO_GL; import tabletop first (or set "
        "MUJOCO_GL=egl/osmesa) to render offscreen",
        allow_module_level=True,
    )

STATE = (3, 0, 1, 0, 4)


@pytest.fixture(scope="module")
def view():
    scene = FireTablePhysics()
    renderer = SceneRenderer(scene.model, "overview")
    scene.lights.show(STATE)
    mujoco.mj_forward(scene.model, scene.data)
    renderer.frame(scene.data)  # warm-up: a new renderer's first frame can differ
    frame = renderer.frame(scene.data)
    yield scene, renderer, frame
    renderer.close()


def patch(renderer, scene, frame, point, half: int = 1) -> np.ndarray:
    """Mean RGB of the (2·half+1)² pixels around a world point's projection."""
    col, row = renderer.project(scene.data, point)
    assert half <= col < WIDTH - half and half <= row < HEIGHT - half, (col, row)
    px = frame[row - half : row + half + 1, col - half : col + half + 1].reshape(-1, 3)
    return px.astype(float).mean(axis=0)


def test_a_frame_is_an_rgb_image(view) -> None:
    _, _, frame = view
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert frame.std() > 10, "not a blank image"


def test_rendered_lights_show_the_state(view) -> None:
    """State (3, 0, 1, 0, 4): A's three lights, C's first, nothing else. A lit light is orange
    (red well above blue) and brighter than the unlit lights of the same cup."""
    scene, renderer, frame = view
    assert scene.lights.read() == (3, 0, 1, 0, 0)
    orange, bright = {}, {}
    for h in HOUSES:
        for k in (1, 2, 3):
            rgb = patch(renderer, scene, frame, scene.light_position(h, k))
            orange[h, k] = rgb[0] - rgb[2]
            bright[h, k] = rgb.mean()
    lit = {("A", 1), ("A", 2), ("A", 3), ("C", 1)}  # E is burned out (4): no lights
    unlit = set(orange) - lit
    lo_lit = min(orange[x] for x in lit)
    hi_unlit = max(orange[x] for x in unlit)
    assert lo_lit > 3 * max(hi_unlit, 1.0) and lo_lit - hi_unlit > 60, (orange, lit)
    # within cup C: the lit light is brighter than its unlit neighbours
    assert bright["C", 1] > 1.5 * max(bright["C", 2], bright["C", 3]), bright
    # A's lit lights are brighter than B's unlit ones (same light, next cup)
    assert min(bright["A", k] for k in (1, 2, 3)) > 1.5 * max(bright["B", k] for k in (1, 2, 3))


def test_a_burned_house_has_a_dark_cup(view) -> None:
    scene, renderer, frame = view
    cup = {h: patch(renderer, scene, frame, scene.data.geom(f"cup_{h}").xpos, 2) for h in HOUSES}
    assert cup["E"].mean() < 0.3 * cup["B"].mean(), {h: v.round() for h, v in cup.items()}
    assert cup["E"].mean() < 0.3 * min(cup[h].mean() for h in "ABC")


def test_project_puts_the_tool_on_the_image_and_lights_in_a_row(view) -> None:
    scene, renderer, _ = view
    cols = [renderer.project(scene.data, scene.light_position(h, 2))[0] for h in HOUSES]
    assert cols == sorted(cols), "A to E run left to right in the overview"
    col, row = renderer.project(scene.data, scene.tool_position())
    assert 0 <= col < WIDTH and 0 <= row < HEIGHT


def test_renderer_rejects_an_unknown_camera(view) -> None:
    scene, _, _ = view
    with pytest.raises(KeyError, match="nope"):
        SceneRenderer(scene.model, "nope")


def test_video_writer_and_png(view, tmp_path) -> None:
    _, _, frame = view
    video = VideoWriter(tmp_path / "sub" / "clip.mp4", fps=10)
    for k in range(7):
        img = frame.copy()
        img[: 10 * (k + 1), :40] = 255
        video.write(img)
    path = video.close()
    assert video.frames == 7
    assert path.read_bytes()[4:8] == b"ftyp"
    assert count_frames(path) == 7
    png = save_png(frame, tmp_path / "img" / "still.png")
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    assert struct.unpack(">II", head[16:24]) == (WIDTH, HEIGHT)
