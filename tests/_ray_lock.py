"""One Ray at a time across pytest-xdist's workers."""

from __future__ import annotations

import fcntl
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def ray_exclusive() -> Iterator[None]:
    """Tests that start or look for a Ray cluster run one at a time across pytest-xdist's
    workers: two local instances starting together on 2 loaded cores time out."""
    with open(Path(tempfile.gettempdir()) / "perturb-robot-tests-ray.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield
