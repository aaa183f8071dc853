"""The collaborative GridWorld of §5.2: two agents on a 10×10 grid reach a shared goal.

A state is both positions, ``s = pos_h · 100 + pos_r`` with ``pos = row · 10 + col`` (10,000
states). Each agent moves UP, DOWN, LEFT, RIGHT or WAITs; a move goes the intended way with
probability 0.8 and to either side (perpendicular) with 0.1 each; a move off the grid stays put.
Rewards per step: −1; +1 for each agent that enters a token cell alone, +5 (once) when two or more
agents enter the same token cell together; −5 for each agent that ends the step on a pit; +20 when
every agent stands on the goal, which ends the episode.

A token pays when an agent *enters* its cell. ``token_mode`` says how often (docs/readings.md):

- ``"once"`` (default): each token pays once per episode — the team "collects" it. The paper's
  state is the two positions only (10,000 states), so which tokens are gone is episode memory
  outside the state: the compiled step keeps it as a bit mask in its work buffer (reset at each
  episode's start) and the exact distributions take it as ``collected``.
- ``"every_entry"``: tokens are never used up and R is a function of ⟨s, a, s'⟩; the team can
  then farm a token (in, out, in together: +5 every two steps), which outpays every goal within
  H = 30 and makes the policy ignore the goal.

The layout (Fig. 7's is not given) ships as ``data/gridworld_layout.json``.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Sequence
from functools import cache
from importlib import resources

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import KIND_GRID, TeamMDP, check_n_agents
from perturb_robot.errors import InvalidParameterError, InvalidStateError

UP, DOWN, LEFT, RIGHT, WAIT = range(5)
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
#: The two perpendicular slips of each move.
SLIPS = ((LEFT, RIGHT), (RIGHT, LEFT), (DOWN, UP), (UP, DOWN), (WAIT, WAIT))
EMPTY, TOKEN, PIT = 0, 1, 2

(P_AGENTS, P_ROWS, P_COLS, P_GOAL, P_STEP, P_ALONE, P_TOGETHER, P_PIT, P_GOAL_R, P_INTENDED,
 P_ONCE) = range(11)  # fmt: skip
N_PARAMS = 11
TOKEN_MODES = ("once", "every_entry")
#: Work-buffer slot holding the episode's collected-token bit mask (see grid_reset).
W_COLLECTED = 60
MAX_TOKENS = 62


@cache
def load_layout() -> dict:
    """The shipped layout: rows, cols, tokens, pits, start, training and test goals."""
    text = resources.files("perturb_robot.domains").joinpath("data/gridworld_layout.json")
    return json.loads(text.read_text())


@njit
def grid_reset(work):
    """Start an episode: no token collected yet."""
    work[W_COLLECTED] = 0


@njit
def grid_step(p, cells, work, s, joint):
    """Sample one step of the GridWorld.

    ``cells`` is ``kernel_params()[1]``: the cell types, then each cell's token index (−1 if
    none). ``work`` is int64 scratch of length > W_COLLECTED; slot W_COLLECTED carries the
    episode's collected tokens between steps (``grid_reset`` clears it).
    """
    n = int(p[P_AGENTS])
    rows = int(p[P_ROWS])
    cols = int(p[P_COLS])
    n_cells = rows * cols
    once = p[P_ONCE] > 0.0
    x = s
    for k in range(n - 1, -1, -1):
        work[k] = x % n_cells
        x //= n_cells
    x = joint
    for k in range(n - 1, -1, -1):
        work[n + k] = x % 5
        x //= 5
    p_int = p[P_INTENDED]
    for k in range(n):
        a = work[n + k]
        pos = work[k]
        if a != WAIT:
            u = np.random.random()
            if u >= p_int:
                a = SLIPS[a][0] if u < p_int + 0.5 * (1.0 - p_int) else SLIPS[a][1]
            r = pos // cols + MOVES[a][0]
            c = pos % cols + MOVES[a][1]
            if 0 <= r < rows and 0 <= c < cols:
                pos = r * cols + c
        work[2 * n + k] = pos
    reward = -p[P_STEP]
    goal = int(p[P_GOAL])
    at_goal = 0
    s2 = 0
    for k in range(n):
        new = work[2 * n + k]
        s2 = s2 * n_cells + new
        if new == goal:
            at_goal += 1
        if cells[new] == PIT:
            reward -= p[P_PIT]
        if cells[new] == TOKEN and new != work[k]:
            first = True
            for m in range(k):
                if work[2 * n + m] == new and work[m] != new:
                    first = False
            bit = np.int64(1) << cells[n_cells + new]
            if first and once and (work[W_COLLECTED] & bit) != 0:
                first = False  # already collected this episode
            if first:
                together = 0
                for m in range(k, n):
                    if work[2 * n + m] == new and work[m] != new:
                        together += 1
                reward += p[P_TOGETHER] if together >= 2 else p[P_ALONE]
                if once:
                    work[W_COLLECTED] |= bit
    done = at_goal == n
    if done:
        reward += p[P_GOAL_R]
    return s2, reward, done


Cell = tuple[int, int]


class GridTask(TeamMDP):
    """One GridWorld task: the shared layout with one goal cell.

    Args:
        goal: goal cell ``(row, col)``.
        start: each agent's start cell, agent 0 (human) first; defaults to the layout's.
        tokens, pits: cells; default to the shipped layout's.
        rows, cols: grid size (10 × 10).
        n_agents: team size (2 is the paper's); ``start`` must then give one cell per agent.
        step_cost, token_alone, token_together, pit_penalty, goal_reward, p_intended: the
            paper's −1, +1, +5, −5, +20 and 0.8.
        token_mode: ``"once"`` (a token pays once per episode) or ``"every_entry"``.
    """

    domain = "grid"
    action_names = ("UP", "DOWN", "LEFT", "RIGHT", "WAIT")

    def __init__(
        self,
        goal: Sequence[int] = (0, 0),
        *,
        start: Sequence[Sequence[int]] | None = None,
        tokens: Sequence[Sequence[int]] | None = None,
        pits: Sequence[Sequence[int]] | None = None,
        rows: int | None = None,
        cols: int | None = None,
        n_agents: int = 2,
        step_cost: float = 1.0,
        token_alone: float = 1.0,
        token_together: float = 5.0,
        pit_penalty: float = 5.0,
        goal_reward: float = 20.0,
        p_intended: float = 0.8,
        token_mode: str = "once",
    ) -> None:
        layout = load_layout()
        self.rows = int(rows if rows is not None else layout["rows"])
        self.cols = int(cols if cols is not None else layout["cols"])
        if self.rows < 1 or self.cols < 1:
            raise InvalidParameterError(f"grid size {self.rows}x{self.cols} must be at least 1x1")
        n_agents = check_n_agents(n_agents)
        if not 0.0 <= p_intended <= 1.0:
            raise InvalidParameterError(f"p_intended={p_intended!r} is out of range: 0..1")
        self.n_agents = n_agents
        self.goal = self._cell(goal, "goal")
        self.tokens = tuple(
            self._cell(c, "token") for c in (tokens if tokens is not None else layout["tokens"])
        )
        self.pits = tuple(
            self._cell(c, "pit") for c in (pits if pits is not None else layout["pits"])
        )
        if start is None:
            start = layout["start"][:n_agents]
        self.start = tuple(self._cell(c, "start") for c in start)
        if len(self.start) != n_agents:
            raise InvalidParameterError(
                f"start gives {len(self.start)} cells for {n_agents} agents: one per agent needed"
            )
        if token_mode not in TOKEN_MODES:
            raise InvalidParameterError(
                f"token_mode={token_mode!r}: expected one of {', '.join(TOKEN_MODES)}"
            )
        self.token_mode = token_mode
        if len(set(self.tokens)) > MAX_TOKENS:
            raise InvalidParameterError(
                f"{len(set(self.tokens))} tokens: at most {MAX_TOKENS} are supported"
            )
        overlap = sorted(set(self.tokens) & set(self.pits))
        if overlap:
            raise InvalidParameterError(f"cells {overlap} are both a token and a pit: choose one")
        if self.goal in self.pits:
            raise InvalidParameterError(f"goal {self.goal} is a pit: choose another cell")
        if all(c == self.goal for c in self.start):
            raise InvalidParameterError(f"every agent starts on the goal {self.goal}")
        self.step_cost = float(step_cost)
        self.token_alone = float(token_alone)
        self.token_together = float(token_together)
        self.pit_penalty = float(pit_penalty)
        self.goal_reward = float(goal_reward)
        self.p_intended = float(p_intended)
        self.n_cells = self.rows * self.cols
        self.n_states = self.n_cells**n_agents

    def _cell(self, cell: Sequence[int], what: str) -> Cell:
        try:
            r, c = cell
            if int(r) != r or int(c) != c:
                raise ValueError
            r, c = int(r), int(c)
        except (TypeError, ValueError, OverflowError):
            raise InvalidParameterError(
                f"{what} cell {cell!r} is not a (row, col) pair of integers"
            ) from None
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            raise InvalidParameterError(
                f"{what} cell {tuple(cell)!r} is off the grid: rows 0..{self.rows - 1}, "
                f"cols 0..{self.cols - 1}"
            )
        return (r, c)

    # -- coding ------------------------------------------------------------------------------
    def encode(self, *cells: Sequence[int]) -> int:
        """Agent cells (agent 0 first) → state index."""
        if len(cells) != self.n_agents:
            raise InvalidStateError(f"expected {self.n_agents} cells, got {len(cells)}")
        s = 0
        for cell in cells:
            r, c = self._cell(cell, "agent")
            s = s * self.n_cells + r * self.cols + c
        return s

    def decode(self, s: int) -> tuple[Cell, ...]:
        """State index → agent cells, agent 0 first."""
        self.check_state(s)
        out = []
        for _ in range(self.n_agents):
            pos = s % self.n_cells
            out.append((pos // self.cols, pos % self.cols))
            s //= self.n_cells
        return tuple(reversed(out))

    def cell_table(self) -> np.ndarray:
        cells = np.full(self.n_cells, EMPTY, dtype=np.int64)
        for r, c in self.tokens:
            cells[r * self.cols + c] = TOKEN
        for r, c in self.pits:
            cells[r * self.cols + c] = PIT
        return cells

    # -- TeamMDP -----------------------------------------------------------------------------
    @property
    def kernel_kind(self) -> int:
        return KIND_GRID

    def kernel_params(self) -> tuple[np.ndarray, np.ndarray]:
        p = np.zeros(N_PARAMS)
        p[P_AGENTS] = self.n_agents
        p[P_ROWS] = self.rows
        p[P_COLS] = self.cols
        p[P_GOAL] = self.goal[0] * self.cols + self.goal[1]
        p[P_STEP] = self.step_cost
        p[P_ALONE] = self.token_alone
        p[P_TOGETHER] = self.token_together
        p[P_PIT] = self.pit_penalty
        p[P_GOAL_R] = self.goal_reward
        p[P_INTENDED] = self.p_intended
        p[P_ONCE] = self.token_mode == "once"
        index = np.full(self.n_cells, -1, dtype=np.int64)
        for k, (r, c) in enumerate(dict.fromkeys(self.tokens)):
            index[r * self.cols + c] = k
        return p, np.concatenate([self.cell_table(), index])

    def initial_states(self) -> list[int]:
        return [self.encode(*self.start)]

    def is_goal(self, s: int) -> bool:
        return all(c == self.goal for c in self.decode(s))

    def goal_mask(self) -> np.ndarray:
        mask = np.zeros(self.n_states, dtype=bool)
        mask[self.encode(*([self.goal] * self.n_agents))] = True
        return mask

    def _entered(self, s: int, s2: int, collected: Collection[Cell]) -> dict[Cell, int]:
        """Token cells entered on s → s' that pay, with how many agents entered each."""
        entered: dict[Cell, int] = {}
        for b, a in zip(self.decode(s), self.decode(s2), strict=True):
            if a in self.tokens and a != b:
                if self.token_mode == "once" and a in collected:
                    continue
                entered[a] = entered.get(a, 0) + 1
        return entered

    def collected_after(self, s: int, s2: int, collected: Collection[Cell] = ()) -> frozenset:
        """The episode's collected tokens after s → s' (always empty for ``every_entry``)."""
        if self.token_mode != "once":
            return frozenset()
        return frozenset(collected) | frozenset(self._entered(s, s2, collected))

    def reward(self, s: int, s2: int, collected: Collection[Cell] = ()) -> float:
        """R(s, a, s'); it depends on the action only through s'. ``collected``: the tokens
        already collected this episode (``token_mode="once"``)."""
        after = self.decode(s2)
        r = -self.step_cost
        for a in after:
            if a in self.pits:
                r -= self.pit_penalty
        for count in self._entered(s, s2, collected).values():
            r += self.token_together if count >= 2 else self.token_alone
        if all(a == self.goal for a in after):
            r += self.goal_reward
        return r

    def _moves(self, cell: Cell, action: int) -> list[tuple[Cell, float]]:
        if action == WAIT:
            return [(cell, 1.0)]
        side = (1.0 - self.p_intended) / 2
        out = []
        for a, pr in (
            (action, self.p_intended),
            (SLIPS[action][0], side),
            (SLIPS[action][1], side),
        ):
            r, c = cell[0] + MOVES[a][0], cell[1] + MOVES[a][1]
            out.append(((r, c) if 0 <= r < self.rows and 0 <= c < self.cols else cell, pr))
        return out

    def transition_distribution(
        self, s: int, joint: int, collected: Collection[Cell] = ()
    ) -> dict[int, tuple[float, float]]:
        """Exact {s': (P, R)}; ``collected`` as in :meth:`reward` (default: an episode's start)."""
        cells = self.decode(s)
        actions = self.split_joint(joint)
        branches: list[tuple[tuple[Cell, ...], float]] = [((), 1.0)]
        for cell, a in zip(cells, actions, strict=True):
            branches = [((*acc, c), p * q) for acc, p in branches for c, q in self._moves(cell, a)]
        out: dict[int, float] = {}
        for after, pr in branches:
            s2 = self.encode(*after)
            out[s2] = out.get(s2, 0.0) + pr
        return {s2: (pr, self.reward(s, s2, collected)) for s2, pr in out.items() if pr > 0}

    @property
    def state_radices(self) -> tuple[int, ...]:
        return (self.rows, self.cols) * self.n_agents  # each agent's row and column

    def describe(self) -> dict:
        return {
            "domain": self.domain,
            "goal": list(self.goal),
            "start": [list(c) for c in self.start],
            "tokens": [list(c) for c in self.tokens],
            "pits": [list(c) for c in self.pits],
            "rows": self.rows,
            "cols": self.cols,
            "n_agents": self.n_agents,
            "step_cost": self.step_cost,
            "token_alone": self.token_alone,
            "token_together": self.token_together,
            "pit_penalty": self.pit_penalty,
            "goal_reward": self.goal_reward,
            "p_intended": self.p_intended,
            "token_mode": self.token_mode,
        }

    def task_label(self) -> str:
        return f"({self.goal[0]},{self.goal[1]})"

    def task_key(self) -> list[int]:
        return list(self.goal)

    def __repr__(self) -> str:
        return f"GridTask(goal={self.goal}, start={self.start})"


def training_goals() -> list[Cell]:
    return [tuple(c) for c in load_layout()["training_goals"]]


def test_goals() -> list[Cell]:
    return [tuple(c) for c in load_layout()["test_goals"]]


def random_test_goals(n: int, seed: int) -> list[Cell]:
    """``n`` distinct goals off the corners, pits and starts (the paper's random test goals)."""
    layout = load_layout()
    banned = {tuple(c) for c in layout["training_goals"] + layout["pits"] + layout["start"]}
    cells = [
        (r, c) for r in range(layout["rows"]) for c in range(layout["cols"]) if (r, c) not in banned
    ]
    if not 1 <= n <= len(cells):
        raise InvalidParameterError(f"n={n} random test goals: expected 1..{len(cells)}")
    rng = np.random.default_rng(seed)
    return [cells[i] for i in sorted(rng.choice(len(cells), size=n, replace=False))]
