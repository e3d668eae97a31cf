"""Assertions and data shared by the test modules.

The synthetic batches and the assertions that users may want too live in
:mod:`lstdmu.testing` (the benchmarks use the same ones); this module gives them the
tests' names.
"""

from __future__ import annotations

import numpy as np
import pytest

from lstdmu.data import Transitions
from lstdmu.features import RBF
from lstdmu.testing import assert_same_transitions, pendulum_reward, pendulum_transitions
from lstdmu.testing import gridworld_reward as grid_reward
from lstdmu.testing import gridworld_transitions as grid_data

__all__ = [
    "RTOL",
    "CountingRBF",
    "assert_close",
    "assert_same_estimate",
    "assert_same_transitions",
    "grid_data",
    "grid_problem",
    "grid_reward",
    "pendulum_data",
    "pendulum_reward",
]

RTOL = 1e-10


def assert_close(got: np.ndarray, want: np.ndarray, rtol: float = RTOL) -> None:
    """Equal to ``rtol`` relative to the largest entry of ``want``."""
    err = np.abs(got - want).max() / np.abs(want).max()
    assert err <= rtol, f"relative difference {err:.3g} > {rtol:g}"


def assert_same_estimate(got, want) -> None:
    """Two LSTD estimates: weights to 1e-10, same data counted, same start states."""
    assert_close(got.weights, want.weights)
    assert got.n_transitions == want.n_transitions
    np.testing.assert_array_equal(got.start_observations, want.start_observations)
    assert got.condition_number == pytest.approx(want.condition_number, rel=1e-6)


def pendulum_data(n: int, seed: int, weighted: bool = False) -> Transitions:
    """Synthetic pendulum transitions (``lstdmu.testing``) at the tests' truncation rate, 1 %."""
    return pendulum_transitions(n, seed, truncation_rate=0.01, weighted=weighted)


class CountingRBF(RBF):
    """An RBF that counts the observations it evaluates in ``CountingRBF.rows`` (reset it to
    0 before counting)."""

    rows = 0

    def _dense(self, observations):
        type(self).rows += len(observations)
        return super()._dense(observations)


def grid_problem(grid, n_expert: int, n_batch: int):
    """A tabular ``BatchProblem`` on the GridWorld model ``grid`` (the ``grid`` fixture):
    ``n_expert`` steps of its optimal policy from s0 (seeded, restarting at the goal) and
    ``n_batch`` uniform transitions beside them."""
    from lstdmu.data import concatenate
    from lstdmu.features import StateAction, Tabular
    from lstdmu.irl import BatchProblem

    rng = np.random.default_rng(0)
    rows, s = [], 0
    for _ in range(n_expert):
        a = int(grid.pi_star[s])
        s2 = int(rng.choice(25, p=grid.p[s, a]))
        rows.append((s, a, s2, bool(grid.terminal[s2])))
        s = 0 if grid.terminal[s2] else s2
    o, a, o2, t = (np.array(c) for c in zip(*rows, strict=True))
    expert = Transitions(observations=o, actions=a, next_observations=o2, terminations=t,
                         truncations=np.zeros(len(o), dtype=bool))  # fmt: skip
    batch = grid_data(n_batch, seed=4).replace(rewards=None)
    return BatchProblem(expert=expert, data=concatenate([expert, batch]), phi=Tabular(25),
                        psi_sa=StateAction(Tabular(25), 4), gamma=0.9)  # fmt: skip
