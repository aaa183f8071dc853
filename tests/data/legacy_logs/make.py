"""How the legacy logs here were made (with the code of commit c4ee2cd, before the typed record
schema): a complete session of a simulated random partner, and one aborted in the middle of its
second training round (input closed), with the robot checkpoint it left (gzipped). Do not rerun:
the point of these files is that an older perturb-robot wrote them."""

import gzip
import shutil
import sys
from pathlib import Path

from perturb_robot.team.colearning import CoLearningConfig, offline_base
from perturb_robot.team.partners import make_partner
from perturb_robot.team.session import SessionAborted, SimulatedIO, run_session

SMALL = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}


class Aborting(SimulatedIO):
    def __init__(self, n: int):
        super().__init__(make_partner("random"), seed=0)
        self.n = n

    def step_done(self, task, result, texts):
        super().step_done(task, result, texts)
        self.n -= 1
        if self.n == 0:
            raise SessionAborted("input closed (legacy fixture)")


out = Path(sys.argv[1])
base = offline_base(3000, seed=0)
for pid, cond, io in (
    ("L01", "perturbation-adapt", SimulatedIO(make_partner("random"), seed=0)),
    ("L02", "procedural-q", SimulatedIO(make_partner("random"), seed=1)),
    ("L03", "perturbation-adapt", Aborting(30)),
):
    cfg = CoLearningConfig(condition=cond, **SMALL)
    try:
        run_session(pid, cond, io, out / f"{pid}.jsonl", cfg=cfg, base=base, seed=0)
    except SessionAborted:
        ckpt = out / f"{pid}.jsonl.robot.npz"
        with open(ckpt, "rb") as src, gzip.open(str(ckpt) + ".gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
        ckpt.unlink()
    else:
        (out / f"{pid}.jsonl.robot.npz").unlink()
