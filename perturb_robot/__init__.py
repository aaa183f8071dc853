"""perturb-robot: perturbation training for human-robot teams.

The engine (team MDPs, Q-learning, AdaPT, PRQL, PRQL-RBDist) lives in :mod:`perturb_robot.domains`
and :mod:`perturb_robot.learning`; experiments and the CLI sit on top. This package imports no
MuJoCo or hardware package: the ``tabletop`` and ``hardware`` layers import it, never the reverse.
"""

__version__ = "0.1.0"
