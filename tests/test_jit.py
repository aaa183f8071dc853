"""The one numba configuration: 512-bit vectors where the CPU has AVX-512, whichever module
imports numba first; a user's own NUMBA_CPU_FEATURES or NUMBA_CPU_NAME left alone."""

from __future__ import annotations

import os
import subprocess
import sys

import llvmlite.binding as ll

# the features numba's compiler targets (its target machine, built on first use), after an import
# in which numba is imported before perturb_robot._jit (rbdist's ``from numba...`` line)
PROBE = (
    "import perturb_robot.learning.rbdist\n"
    "from numba.core.registry import cpu_target\n"
    "print(cpu_target.target_context.codegen().magic_tuple()[2])"
)


def _features_after_import(**env: str) -> str:
    own = ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME")
    base = {k: v for k, v in os.environ.items() if k not in own}
    done = subprocess.run(
        [sys.executable, "-c", PROBE], env={**base, **env}, capture_output=True, text=True,
        timeout=120, check=True,
    )  # fmt: skip
    return done.stdout.strip()


def test_avx512_hosts_get_512_bit_vectors_and_others_their_default():
    host = ll.get_host_cpu_features().flatten()
    got = _features_after_import()
    if "+avx512f" in host.split(","):
        assert got == host + ",-prefer-256-bit"
    else:
        assert got == host


def test_a_users_numba_cpu_settings_are_left_alone():
    assert _features_after_import(NUMBA_CPU_FEATURES="+sse2") == "+sse2"
    assert _features_after_import(NUMBA_CPU_NAME="generic") == ""
