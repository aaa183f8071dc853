"""One place that configures numba for every compiled kernel of the package.

Numba's on-disk cache is keyed on the file of the function being compiled only, so a change in a
kernel that another kernel calls (an MDP step called by AdaPT, say) would leave a stale cache
behind. We key the cache folder on a hash of every source file that holds kernels instead: edit
any of them and everything recompiles once.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_KERNEL_SOURCES = ("domains", "learning")


def _source_hash() -> str:
    digest = hashlib.sha256()
    for folder in _KERNEL_SOURCES:
        for path in sorted((_PACKAGE / folder).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> Path:
    base = os.environ.get("PERTURB_ROBOT_CACHE") or os.environ.get("XDG_CACHE_HOME")
    root = Path(base) if base else Path.home() / ".cache"
    if not os.environ.get("PERTURB_ROBOT_CACHE"):
        root = root / "perturb-robot"
    return root / "numba" / _source_hash()


def _prefer_512_bit_vectors() -> None:
    """On a CPU with AVX-512, let LLVM vectorise loops 16 floats wide: its default tuning for
    such CPUs keeps them at 256 bits (``prefer-256-bit``). Measured here: the float32 tanh 0.33 →
    0.24 ns per element, RBDist's 500-unit training ~5 % faster; results are the same (without
    fast-math the vector width does not reorder float arithmetic). Set through numba's
    ``NUMBA_CPU_FEATURES`` (this host's features, one tuning flag off), inherited by worker
    processes; a ``NUMBA_CPU_FEATURES`` or ``NUMBA_CPU_NAME`` already set is left alone."""
    if "NUMBA_CPU_FEATURES" in os.environ or "NUMBA_CPU_NAME" in os.environ:
        return
    import llvmlite.binding as ll

    features = ll.get_host_cpu_features().flatten()
    if "+avx512f" in features.split(","):
        os.environ["NUMBA_CPU_FEATURES"] = features + ",-prefer-256-bit"


_prefer_512_bit_vectors()

import numba  # noqa: E402

# numba reads its environment when first imported: a module that imported numba before this one
# (``from numba... import`` sorts above ``from perturb_robot...``) holds the setting unread, and
# the compiler's target machine, built at the first compile or cache load, would not see it
numba.config.reload_config()

if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(_cache_dir())  # type: ignore[attr-defined]

#: ``@njit`` for the package's kernels: cached, nogil, and no fastmath (the paper's arithmetic).
njit = numba.njit(cache=True, nogil=True)
#: ``@njit`` with numpy's error model (a float division by zero gives inf, not an exception): for
#: kernels whose divisions never see a zero, as it lets the compiler vectorise their loops.
njit_vector = numba.njit(cache=True, nogil=True, error_model="numpy")
#: :data:`njit_vector` that may also fuse a multiply and an add into one FMA (LLVM's ``contract``:
#: one rounding instead of two): for float32 approximations that are not the paper's arithmetic.
njit_fma = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
