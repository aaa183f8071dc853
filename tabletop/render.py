"""Offscreen rendering (EGL, falling back to OSMesa; see ``tabletop/__init__``) and MP4 writing
with the ffmpeg binary that imageio-ffmpeg ships."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

WIDTH, HEIGHT = 640, 480


class SceneRenderer:
    """Renders one camera of a model at a fixed size."""

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str = "overview",
        width: int = WIDTH,
        height: int = HEIGHT,
        shadows: bool = True,
    ) -> None:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise KeyError(f"the scene has no camera {camera!r}")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.model = model
        self.renderer = mujoco.Renderer(model, height, width)
        self.camera = camera
        self.width, self.height = width, height
        self.shadows = shadows  # off: about 2.5x faster on the CPU (live views)

    def frame(self, data: mujoco.MjData) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        return self.renderer.render().copy()

    def project(self, data: mujoco.MjData, point: np.ndarray) -> tuple[int, int]:
        """Pixel (col, row) of a world point in this camera (for pixel checks)."""
        model = self.model
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera)
        pos, rot = data.cam_xpos[cid], data.cam_xmat[cid].reshape(3, 3)
        fovy = np.deg2rad(model.cam_fovy[cid])
        rel = rot.T @ (np.asarray(point) - pos)  # camera frame: x right, y up, -z forward
        f = 0.5 * self.height / np.tan(0.5 * fovy)
        col = self.width / 2 + f * rel[0] / -rel[2]
        row = self.height / 2 - f * rel[1] / -rel[2]
        return round(float(col)), round(float(row))

    def close(self) -> None:
        self.renderer.close()


class VideoWriter:
    """H.264 MP4 (yuv420p) through imageio-ffmpeg; counts the frames it wrote."""

    def __init__(self, path: str | Path, size: tuple[int, int] = (WIDTH, HEIGHT), fps: int = 30):
        import imageio_ffmpeg

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frames = 0
        self._gen = imageio_ffmpeg.write_frames(
            str(self.path),
            size,
            fps=fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            quality=7,
            macro_block_size=16,
        )
        self._gen.send(None)

    def write(self, frame: np.ndarray) -> None:
        self._gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
        self.frames += 1

    def close(self) -> Path:
        self._gen.close()
        return self.path


def count_frames(path: str | Path) -> int:
    """Frames in a video file, decoded by ffmpeg (for tests and the summary)."""
    import imageio_ffmpeg

    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    return int(n)


def save_png(frame: np.ndarray, path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(path, frame)
    return path
