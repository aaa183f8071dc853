"""The live table view: frames the MuJoCo table renders on the server (EGL) as the arm and the
partner's hand press, JPEG-encoded once and sent to every page that watches.

Frames are produced only while the table moves (a press, the lights settling); between presses
the page keeps the last one. A slow page gets the newest frame, never a backlog.
"""

from __future__ import annotations

import io
import itertools
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from perturb_robot.web.channel import Listeners


class LiveFrames:
    """The newest JPEG frame of one table, with a counter and listeners."""

    def __init__(self, quality: int = 80, clock: Callable[[], float] = time.monotonic) -> None:
        self.quality = quality
        self._clock = clock
        self._lock = threading.Lock()
        self._jpeg: bytes | None = None
        self.count = 0
        self._times: deque[float] = deque(maxlen=240)
        self._listeners = Listeners()

    def push(self, rgb: np.ndarray) -> None:
        """Encode and publish one rendered frame (H×W×3 uint8)."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(rgb)).save(buf, "JPEG", quality=self.quality)
        with self._lock:
            self._jpeg = buf.getvalue()
            self.count += 1
            self._times.append(self._clock())
        self._listeners.notify()

    def latest(self) -> tuple[int, bytes | None]:
        with self._lock:
            return self.count, self._jpeg

    def fps(self, gap: float = 0.5) -> float | None:
        """Frames per second while the table moves: over the recent frames, counting only the
        intervals shorter than ``gap`` (longer ones are pauses between presses)."""
        with self._lock:
            t = list(self._times)
        moving = [b - a for a, b in itertools.pairwise(t) if 0 < b - a < gap]
        return len(moving) / sum(moving) if moving else None

    def subscribe(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Call ``listener()`` (from the rendering thread) after every new frame."""
        return self._listeners.add(listener)
