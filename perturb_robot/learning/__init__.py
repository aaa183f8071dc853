"""Learners over joint Q(s, a_h, a_r): Q-learning, AdaPT (Figs. 3, 5), PRQL (Fig. 4), PRQL-RBDist.

Inner loops are numba kernels (``*_kernel`` functions) that follow the paper's update order
exactly; the functions exported here validate their inputs and call them.
"""

from perturb_robot.learning.adapt import AdaPTResult, adapt
from perturb_robot.learning.evaluation import evaluate, greedy_returns, sample_transitions
from perturb_robot.learning.library import QLibrary, train_library
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.prql import PRQLResult, prql
from perturb_robot.learning.q_learning import QLearningResult, q_learning
from perturb_robot.learning.rbdist import RBMParams, prql_rbdist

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
