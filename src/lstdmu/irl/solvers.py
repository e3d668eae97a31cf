"""MDP solvers for a linear state reward; each satisfies :class:`lstdmu.irl.base.MDPSolver`.

- :class:`LSPISolver`: LSPI on a fixed batch (model-free).
- :class:`ValueIterationSolver`: value iteration on a finite MDP's exact model.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .. import exact
from .._params import short_repr
from ..data import Transitions
from ..estimators import PreparedData, prepare
from ..features import StateAction
from ..policies import TabularPolicy
from ..policy_iteration import lspi
from ..rewards import LinearReward

__all__ = ["LSPISolver", "ValueIterationSolver"]


@dataclass(eq=False)
class LSPISolver:
    """LSPI on a fixed batch of transitions (prepared once, reused for every reward);
    ``eps``, ``max_iter`` and ``stop`` (the stopping rule) as in :func:`lstdmu.lspi`."""

    __repr__ = short_repr

    data: Transitions | PreparedData
    psi_sa: StateAction
    _: KW_ONLY
    gamma: float
    ridge: float = 0.1
    eps: float = 0.1
    max_iter: int = 20
    truncation_as_terminal: bool = False
    stop: str = "relative"

    @cached_property
    def prepared(self) -> PreparedData:
        """``data`` prepared once for every reward (cached on first use)."""
        if isinstance(self.data, PreparedData):
            return self.data
        return prepare(self.data, self.psi_sa, truncation_as_terminal=self.truncation_as_terminal)

    def solve(self, reward: LinearReward) -> Any:
        return lspi(
            self.prepared,
            reward,
            self.psi_sa,
            gamma=self.gamma,
            ridge=self.ridge,
            eps=self.eps,
            max_iter=self.max_iter,
            truncation_as_terminal=self.truncation_as_terminal,
            stop=self.stop,
        ).policy


@dataclass(eq=False)
class ValueIterationSolver:
    """Exact optimal policy of a finite MDP for ``R(s) = theta . phi(s)``."""

    __repr__ = short_repr

    transition_matrix: np.ndarray
    terminal: np.ndarray
    phi_matrix: np.ndarray
    _: KW_ONLY
    gamma: float

    def solve(self, reward: LinearReward) -> TabularPolicy:
        r = self.phi_matrix @ reward.theta
        _, _, best = exact.value_iteration(self.transition_matrix, r, self.gamma, self.terminal)
        return TabularPolicy(best, n_actions=self.transition_matrix.shape[1])
