"""The 5 x 5 stochastic grid world of Klein, Geist & Pietquin (2011)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._batch import check_count

__all__ = [
    "GridWorldEnv",
    "wall_with_gap",
    "gridworld_reset_batch",
    "gridworld_start_distribution",
    "gridworld_state_rewards",
    "gridworld_step_batch",
    "gridworld_terminal_states",
    "gridworld_transition_matrix",
]

SIZE = 5
N_STATES = SIZE * SIZE
N_ACTIONS = 4
START_STATE = 0
GOAL_STATE = N_STATES - 1
# Probability that the move is replaced by one drawn uniformly from all four directions.
SLIP_PROB = 0.1

# (dx, dy) of actions N, S, E, W.
_MOVES = np.array([[0, 1], [0, -1], [1, 0], [-1, 0]], dtype=np.int64)


def _check_int_array(name: str, values: Any, upper: int) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be integers in [0, {upper}), got dtype {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() >= upper):
        bad = arr[(arr < 0) | (arr >= upper)]
        raise ValueError(f"{name} must be in [0, {upper}), got {bad.ravel()[:5].tolist()}")
    return arr.astype(np.int64, copy=False)


def wall_with_gap(size: int, column: int, gap_row: int) -> tuple[int, ...]:
    """The cells of a wall filling column ``column`` except the cell of row ``gap_row``
    (0 = bottom): the ``walls`` of :class:`GridWorldEnv` with one way through."""
    if not (0 <= column < size and 0 <= gap_row < size):
        raise ValueError(f"column and gap_row: expected in [0, {size}), got {column}, {gap_row}")
    return tuple(column + size * y for y in range(size) if y != gap_row)


def _check_layout(size: int, slip: float, walls: Any) -> tuple[int, float, np.ndarray]:
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 2:
        raise ValueError(f"size: expected an integer >= 2, got {size!r}")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip: expected a probability in [0, 1], got {slip!r}")
    n = int(size) * int(size)
    cells = _check_int_array("walls", np.asarray(list(walls), dtype=np.int64), n)
    blocked = np.zeros(n, dtype=bool)
    blocked[cells] = True
    if blocked[0] or blocked[n - 1]:
        raise ValueError(f"walls: expected neither the start 0 nor the goal {n - 1}, got "
                         f"{sorted(cells.tolist())}")  # fmt: skip
    return int(size), float(slip), blocked


def _move(
    states: np.ndarray, directions: np.ndarray, size: int = SIZE, blocked: np.ndarray | None = None
) -> np.ndarray:
    """Cells reached by moving each state one step in its direction; the border and the
    ``blocked`` cells (walls) keep it in place."""
    x = np.clip(states % size + _MOVES[directions, 0], 0, size - 1)
    y = np.clip(states // size + _MOVES[directions, 1], 0, size - 1)
    out = x + size * y
    if blocked is not None:
        out = np.where(blocked[out], states, out)
    return out


def gridworld_transition_matrix(
    size: int = SIZE, slip: float = SLIP_PROB, walls: Any = ()
) -> np.ndarray:
    """Exact dynamics ``P[s, a, s']``, shape ``(size^2, 4, size^2)`` (the paper's: 25 states)."""
    size, slip, blocked = _check_layout(size, slip, walls)
    n = size * size
    p = np.zeros((n, N_ACTIONS, n))
    states = np.arange(n)
    for a in range(N_ACTIONS):
        p[states, a, _move(states, np.full(n, a), size, blocked)] += 1.0 - slip
        for d in range(N_ACTIONS):
            p[states, a, _move(states, np.full(n, d), size, blocked)] += slip / N_ACTIONS
    return p


def gridworld_terminal_states(size: int = SIZE) -> np.ndarray:
    """Boolean mask ``(size^2,)``, True at the goal (the last cell) only."""
    mask = np.zeros(size * size, dtype=bool)
    mask[-1] = True
    return mask


def gridworld_state_rewards(size: int = SIZE) -> np.ndarray:
    """State rewards ``R(s)``, shape ``(size^2,)``: 1 at the goal, 0 elsewhere."""
    r = np.zeros(size * size)
    r[-1] = 1.0
    return r


def gridworld_start_distribution(size: int = SIZE) -> np.ndarray:
    """Initial state distribution ``(size^2,)``: all mass on state 0."""
    d = np.zeros(size * size)
    d[START_STATE] = 1.0
    return d


def gridworld_reset_batch(n: int, rng: np.random.Generator) -> np.ndarray:
    """Start observations of ``n`` rollouts, int64 ``(n,)``.

    ``rng`` is unused (the start is deterministic); it is taken for a uniform batch API.
    """
    return np.full(check_count(n), START_STATE, dtype=np.int64)


def gridworld_step_batch(
    obs: Any,
    actions: Any,
    rng: np.random.Generator,
    size: int = SIZE,
    slip: float = SLIP_PROB,
    walls: Any = (),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of ``n`` independent rollouts.

    Returns ``(next_obs, rewards, terminated)``: int64, float64 and bool arrays ``(n,)``.
    """
    size, slip, blocked = _check_layout(size, slip, walls)
    states = _check_int_array("obs", obs, size * size)
    acts = _check_int_array("actions", actions, N_ACTIONS)
    if states.ndim != 1 or acts.shape != states.shape:
        raise ValueError(
            f"obs and actions must be 1-D arrays of equal length, "
            f"got shapes {states.shape} and {acts.shape}"
        )
    n = states.shape[0]
    slipped = rng.random(n) < slip
    random_dirs = rng.integers(0, N_ACTIONS, size=n)
    next_states = _move(states, np.where(slipped, random_dirs, acts), size, blocked)
    terminated = next_states == size * size - 1
    return next_states, terminated.astype(np.float64), terminated


class GridWorldEnv(gym.Env):
    """
    ## Description

    A 5 x 5 grid world with noisy moves, the first benchmark of Klein, Geist & Pietquin,
    "Batch, Off-policy and Model-free Apprenticeship Learning" (EWRL 2011). The agent starts
    in the bottom-left corner and must reach the top-right corner.

    The exact model is exposed for dynamic-programming baselines: `transition_matrix()`,
    `terminal_states()`, `state_rewards()` and `start_distribution()` (also available as
    module-level functions), as well as vectorised rollouts via `reset_batch` and `step_batch`.

    ## Observation Space

    `Discrete(25)`: the cell `(x, y)`, both 0-indexed from the bottom-left corner, is encoded
    as `s = x + 5 * y`.

    ## Action Space

    `Discrete(4)`:

    - 0: North (y + 1)
    - 1: South (y - 1)
    - 2: East (x + 1)
    - 3: West (x - 1)

    ## Transition Dynamics

    With probability 0.9 the intended move is made; with probability 0.1 the move is drawn
    uniformly from the four directions (so the intended one has total probability 0.925 and
    each other direction 0.025). A move into a wall leaves the agent in place.

    ## Reward

    1.0 for the step entering the goal cell (4, 4), 0.0 otherwise. As a state reward `R(s)`
    (see `state_rewards()`), 1 at state 24 and 0 elsewhere.

    ## Starting State

    Always the cell (0, 0), i.e. state 0.

    ## Episode End

    1. Termination: the agent enters the goal cell (4, 4), state 24.
    2. Truncation: 20 steps (set by the `lstdmu/GridWorld-v0` registration).

    ## Arguments

    ```python
    import gymnasium as gym
    from lstdmu.envs import register_envs

    register_envs()
    env = gym.make("lstdmu/GridWorld-v0", render_mode="ansi")
    ```

    - `render_mode`: `None` or `"ansi"` (a text drawing of the grid).
    - `size` (5), `slip` (0.1), `walls` (none): a `size x size` grid (start the cell 0,
      goal the last), the slip probability, and cells that cannot be entered (a move
      into one leaves the agent in place; `wall_with_gap(size, column, gap_row)` makes a
      wall with one way through). The defaults are the paper's grid.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    n_states = N_STATES
    n_actions = N_ACTIONS
    start_state = START_STATE
    goal_state = GOAL_STATE

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        size: int = SIZE,
        slip: float = SLIP_PROB,
        walls: Any = (),
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.size, self.slip, blocked = _check_layout(size, slip, walls)
        self.walls = tuple(int(c) for c in np.flatnonzero(blocked))
        self.n_states = self.size * self.size
        self.goal_state = self.n_states - 1
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.state = START_STATE

    # Exact model.

    def transition_matrix(self) -> np.ndarray:
        """Exact dynamics ``P[s, a, s']``, shape ``(n_states, 4, n_states)``."""
        return gridworld_transition_matrix(self.size, self.slip, self.walls)

    def terminal_states(self) -> np.ndarray:
        """Boolean mask ``(n_states,)``, True at the goal only."""
        return gridworld_terminal_states(self.size)

    def state_rewards(self) -> np.ndarray:
        """State rewards ``R(s)``, shape ``(n_states,)``."""
        return gridworld_state_rewards(self.size)

    def start_distribution(self) -> np.ndarray:
        """Initial state distribution ``(n_states,)``."""
        return gridworld_start_distribution(self.size)

    # Batched simulation.

    def reset_batch(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Start observations of ``n`` rollouts, int64 ``(n,)``."""
        return gridworld_reset_batch(n, rng)

    def step_batch(
        self, obs: Any, actions: Any, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of ``n`` rollouts: ``(next_obs, rewards, terminated)``, each ``(n,)``."""
        return gridworld_step_batch(obs, actions, rng, self.size, self.slip, self.walls)

    # Gymnasium API.

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        self.state = START_STATE
        return np.int64(self.state), {}

    def step(self, action: Any) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        # The batch kernel with n = 1, so single and batched steps share one sampler.
        next_s, reward, terminated = self.step_batch(
            np.array([self.state]), np.array([action]), self.np_random
        )
        self.state = int(next_s[0])
        return np.int64(self.state), float(reward[0]), bool(terminated[0]), False, {}

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        rows = []
        for y in reversed(range(self.size)):
            cells = []
            for x in range(self.size):
                s = x + self.size * y
                cells.append("A" if s == self.state else "G" if s == self.goal_state
                             else "#" if s in self.walls else ".")  # fmt: skip
            rows.append(" ".join(cells))
        return "\n".join(rows) + "\n"
