"""The compiled exchange's joint-action counts, shared by the tests that compare it with the
Python protocol (team/compiled.py against team/exchange.py)."""

from __future__ import annotations

from collections import Counter

import numpy as np

from perturb_robot.learning.kernels import seed_kernel
from perturb_robot.team.compiled import (
    communicate_k,
    feasible_actions_k,
    options_vector,
    partner_vector,
)


def compiled_joint_counts(task, s, Q, Qr, C, n_actions, partner, eps_sugg, eps_acc, opts,
                          opens, n, seed=5) -> Counter:  # fmt: skip
    """How often each joint action (human · n_actions + robot) ends ``n`` compiled exchanges
    from state ``s`` opened by ``opens``, the kernel seeded with ``seed``."""
    feas = np.zeros(n_actions, dtype=np.int64)
    nf = feasible_actions_k(task.kernel_kind, s, n_actions, feas)
    seed_kernel(seed)
    pv, ov = partner_vector(partner), options_vector(opts)
    return Counter(communicate_k(opens == "robot", Q, Qr, C, s, n_actions, pv, eps_sugg, eps_acc,
                                 ov, feas, nf)[0] for _ in range(n))  # fmt: skip
