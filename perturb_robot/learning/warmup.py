"""Compile (or load from numba's cache) every kernel once, so later timings measure work only."""

from __future__ import annotations

import time

import numpy as np

_DONE = False


def warm_up() -> float:
    """Run each kernel on tiny inputs for both domains; returns the seconds it took."""
    global _DONE
    t0 = time.perf_counter()
    if _DONE:
        return 0.0
    from perturb_robot.domains import FireTask, GridTask
    from perturb_robot.learning.adapt import adapt
    from perturb_robot.learning.evaluation import evaluate, sample_transitions
    from perturb_robot.learning.prql import prql
    from perturb_robot.learning.q_learning import q_learning

    for task in (FireTask(1, 1), GridTask((0, 0))):
        q = q_learning(task, 2, local=True, seed=1)
        q_learning(task, 2, seed=1)
        lib = np.stack([q.Q, q.Q])
        assert q.Q_local is not None  # learned with local=True
        adapt(task, lib, 2, seed=1)
        adapt(task, lib, 2, library_local=np.stack([q.Q_local, q.Q_local]), seed=1)
        prql(task, lib, 2, seed=1)
        evaluate(task, q.Q, 1, seed=1)
        evaluate(task, q.Q, 1, mode="frozen", seed=1)
        sample_transitions(task, 2, seed=1)
    _DONE = True
    return time.perf_counter() - t0
