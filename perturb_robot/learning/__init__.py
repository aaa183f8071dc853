"""Learners over joint Q(s, a_h, a_r): Q-learning, AdaPT (Figs. 3, 5), PRQL (Fig. 4), PRQL-RBDist.

Inner loops are numba kernels (``*_kernel`` functions) that follow the paper's update order
exactly; the functions exported here validate their inputs and call them. The exports load on
first use, so the light :mod:`~perturb_robot.learning.params` imports without numba.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from perturb_robot.learning.adapt import AdaPTResult, adapt
    from perturb_robot.learning.evaluation import evaluate, greedy_returns, sample_transitions
    from perturb_robot.learning.library import QLibrary, train_library
    from perturb_robot.learning.params import QParams, RBMParams, TransferParams
    from perturb_robot.learning.prql import PRQLResult, prql
    from perturb_robot.learning.q_learning import QLearningResult, q_learning
    from perturb_robot.learning.rbdist import prql_rbdist

_HOMES = {
    "AdaPTResult": "adapt",
    "adapt": "adapt",
    "evaluate": "evaluation",
    "greedy_returns": "evaluation",
    "sample_transitions": "evaluation",
    "QLibrary": "library",
    "train_library": "library",
    "QParams": "params",
    "RBMParams": "params",
    "TransferParams": "params",
    "PRQLResult": "prql",
    "prql": "prql",
    "QLearningResult": "q_learning",
    "q_learning": "q_learning",
    "prql_rbdist": "rbdist",
}

__all__ = [
    "AdaPTResult",
    "PRQLResult",
    "QLearningResult",
    "QLibrary",
    "QParams",
    "RBMParams",
    "TransferParams",
    "adapt",
    "evaluate",
    "greedy_returns",
    "prql",
    "prql_rbdist",
    "q_learning",
    "sample_transitions",
    "train_library",
]


class _Package(types.ModuleType):
    """Keeps ``adapt``, ``prql``, ``q_learning`` the functions when their submodules of the same
    names load (the import system sets the submodule on the package), as eager imports would."""

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and _HOMES.get(name) == name:
            if name in vars(self):
                return
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value
