"""The project's shared words, in one light module (it imports nothing, so the command line,
the browser, the board and the speech grammar can use it without loading numba or MuJoCo).

- the fire task's five fires A–E and their intensities 0–4 (0 no fire, 1–3 low to high,
  4 burned down), the WAIT action after the five fires;
- the lights: three per fire (a cup on the table, LEDs on the board); intensity k lights k of
  them, a burned-down house none;
- the study's three conditions (§7.1) and the simulated partner types (§6.2.1);
- the two domains, where episodes start, how a learned Q is scored.
"""

from __future__ import annotations

FIRES: tuple[str, ...] = ("A", "B", "C", "D", "E")
N_FIRES = len(FIRES)
#: Intensities 0..4; 4 is burned down.
N_LEVELS = 5
BURNED = 4
#: The action index of waiting (after one action per fire).
WAIT = N_FIRES
ACTION_NAMES: tuple[str, ...] = (*FIRES, "WAIT")

LIGHTS_PER_FIRE = 3

#: §7.1: perturbation training with AdaPT, perturbation training with Q-learning, procedural.
CONDITIONS: tuple[str, ...] = ("perturbation-adapt", "perturbation-q", "procedural-q")
#: §6.2.1's simulated partners, plus the softmax (Boltzmann) partner.
PARTNER_TYPES: tuple[str, ...] = ("rational", "semi-rational", "random", "noisy-rational")
#: ``fitted:PATH``: a partner fitted to logs (``perturb-robot fit-partner``), where a type may go.
FITTED_PREFIX = "fitted:"

#: The fire task (§5.1) and the collaborative GridWorld (§5.2).
DOMAINS: tuple[str, ...] = ("fire", "grid")
#: Where an episode starts: the task's own initial state, or a uniformly random state.
START_MODES: tuple[str, ...] = ("task", "random")
#: The fire tasks' initial states: one for every task, or each task its own (§5.1).
INITIAL_MODES: tuple[str, ...] = ("single", "per_task")
#: Scoring a learned Q: greedy executions that keep learning (online) or with Q frozen.
EVAL_MODES: tuple[str, ...] = ("online", "frozen")


def lit_lights(level: int) -> int:
    """How many of a fire's three lights are lit at intensity ``level`` (0–4)."""
    return level if 1 <= level <= 3 else 0
