"""``python -m perturb_robot`` runs the command line."""

import sys

from perturb_robot.cli import main

sys.exit(main())
