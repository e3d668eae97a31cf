"""Assertions shared by the test modules."""

from __future__ import annotations

import numpy as np
import pytest

from lstdmu.data import FIELDS, Transitions
from lstdmu.envs.gridworld import gridworld_step_batch
from lstdmu.envs.pendulum import InvertedPendulumEnv

RTOL = 1e-10


def assert_same_transitions(a: Transitions, b: Transitions) -> None:
    """Every field equal, with the same dtype (absent fields absent in both)."""
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype, (name, x.dtype, y.dtype)
            np.testing.assert_array_equal(x, y, err_msg=name)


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
    """Pendulum-shaped transitions: states spread over the region the RBF covers, the real
    dynamics, terminations where the pole falls, truncations sprinkled."""
    rng = np.random.default_rng(seed)
    obs = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-3.0, 3.0, n)])
    act = rng.integers(3, size=n)
    nxt, rew, term = InvertedPendulumEnv().step_batch(obs, act, rng)
    trunc = (rng.random(n) < 0.01) & ~term
    return Transitions(
        observations=obs,
        actions=act,
        next_observations=nxt,
        terminations=term,
        truncations=trunc,
        rewards=rew,
        weights=rng.uniform(0.5, 2.0, n) if weighted else None,
    )


def grid_data(n: int, seed: int, weighted: bool = False) -> Transitions:
    """Uniformly random GridWorld cells and actions, the real moves, truncations sprinkled."""
    rng = np.random.default_rng(seed)
    s = rng.integers(24, size=n)
    a = rng.integers(4, size=n)
    s2, rew, term = gridworld_step_batch(s, a, rng)
    trunc = (rng.random(n) < 0.05) & ~term
    return Transitions(
        observations=s,
        actions=a,
        next_observations=s2,
        terminations=term,
        truncations=trunc,
        rewards=rew,
        weights=rng.uniform(0.5, 2.0, n) if weighted else None,
    )


def pendulum_reward(obs: np.ndarray) -> np.ndarray:
    return InvertedPendulumEnv.state_rewards(obs)


def grid_reward(obs: np.ndarray) -> np.ndarray:
    return (np.asarray(obs) == 24).astype(np.float64)
