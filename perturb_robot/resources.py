"""The machine's memory, and refusing up front a job or a file whose arrays cannot fit in it.

:func:`memory_limit` is the physical RAM (``os.sysconf``), lowered to a cgroup limit when the
process runs under one; :func:`check_memory` raises one line comparing an estimate with it, so a
request such as ten billion episodes is refused before anything is allocated.
"""

from __future__ import annotations

import functools
import os

from perturb_robot.errors import InvalidParameterError, PerturbRobotError

__all__ = ["check_memory", "episode_buffer", "format_bytes", "memory_available", "memory_limit"]

_CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")


def format_bytes(n: float) -> str:
    """``n`` bytes for a person: ``512 B``, ``3.2 GB``, ``800 TB`` (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # unreachable


def _meminfo(field: str) -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


@functools.cache
def memory_limit() -> int | None:
    """Bytes of memory this process may use: RAM, or a smaller cgroup limit; None if unknown.
    Read once per process (every per-episode buffer asks)."""
    ram: int | None
    try:
        ram = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        ram = _meminfo("MemTotal")
    for path in _CGROUP_LIMITS:
        try:
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and (ram is None or int(text) < ram):
            ram = int(text)
    return ram if ram and ram > 0 else None


def memory_available() -> int | None:
    """Bytes the kernel estimates are available now (``MemAvailable``), or None."""
    return _meminfo("MemAvailable")


def check_memory(
    nbytes: float,
    what: str,
    *,
    error: type[PerturbRobotError] = InvalidParameterError,
    hint: str = "",
) -> None:
    """Raise ``error`` if ``what`` (an estimate of ``nbytes``) cannot fit in this machine's
    memory. ``hint`` says what would be valid."""
    limit = memory_limit()
    if limit is None or nbytes <= limit:
        return
    avail = memory_available()
    now = f", {format_bytes(avail)} available" if avail is not None else ""
    raise error(
        f"{what} needs about {format_bytes(nbytes)} of memory; this machine has "
        f"{format_bytes(limit)}{now}{hint}"
    )


def episode_buffer(episodes: int, dtype: str = "float64", what: str = "episodes"):
    """``np.zeros(episodes, dtype)`` for per-episode results, refused in one line (naming
    ``what``) when it cannot fit in this machine's memory — before anything is allocated."""
    import numpy as np

    itemsize = np.dtype(dtype).itemsize
    check_memory(itemsize * float(episodes), f"{what}={episodes:,}",
                 hint=" (per-episode returns are kept; use fewer episodes)")  # fmt: skip
    return np.zeros(int(episodes), dtype=dtype)
