"""``lstdmu.testing``: the synthetic batches have the shapes and dynamics they promise, are a
function of the seed, and chunked sources agree with their concatenation."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import lstdmu.testing
from lstdmu import concatenate
from lstdmu.envs.gridworld import gridworld_transition_matrix
from lstdmu.envs.pendulum import InvertedPendulumEnv
from lstdmu.errors import DataError
from lstdmu.testing import (
    SyntheticChunks,
    assert_same_transitions,
    gridworld_features,
    gridworld_reward,
    gridworld_transitions,
    pendulum_reward,
    pendulum_transitions,
)

MAKERS = {"pendulum": pendulum_transitions, "gridworld": gridworld_transitions}


def _check_ends(t, first=True):
    """No truncation on a terminated transition; starts follow the ends."""
    assert not np.any(t.terminations & t.truncations)
    ends = t.terminations | t.truncations
    assert t.episode_starts[0] == first
    np.testing.assert_array_equal(t.episode_starts[1:], ends[:-1])


def test_pendulum_batch_has_the_promised_states_and_dynamics():
    t = pendulum_transitions(5000, seed=0)
    obs = t.observations
    assert obs.shape == (5000, 2) and obs.dtype == np.float64
    assert np.all(np.abs(obs[:, 0]) <= 1.5) and np.all(np.abs(obs[:, 1]) <= 3.0)
    assert set(np.unique(t.actions)) == {0, 1, 2}
    # terminated exactly where the pole falls past pi/2 (SPEC 3), rewarded -1 there
    np.testing.assert_array_equal(t.terminations, np.abs(t.next_observations[:, 0]) > np.pi / 2)
    np.testing.assert_array_equal(t.rewards, -t.terminations.astype(float))
    assert 0.01 < t.terminations.mean() < 0.1
    assert 0 < t.truncations.sum() < 0.02 * len(t)  # 0.5 % of the rest
    assert t.weights is None
    _check_ends(t)


def test_gridworld_batch_moves_as_the_model_says():
    t = gridworld_transitions(20_000, seed=1)
    s, a, s2 = t.observations, t.actions, t.next_observations
    assert s.min() >= 0 and s.max() <= 23 and set(np.unique(a)) == {0, 1, 2, 3}
    p = gridworld_transition_matrix()
    assert np.all(p[s, a, s2] > 0)  # every move possible in the model
    np.testing.assert_array_equal(t.terminations, s2 == 24)
    np.testing.assert_array_equal(t.rewards, gridworld_reward(s2))
    assert 0.03 < t.truncations.mean() < 0.07  # 5 % of the non-terminated
    _check_ends(t)


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_same_seed_same_batch_and_weights_only_add_weights(kind):
    make = MAKERS[kind]
    a, b = make(300, seed=7), make(300, seed=7)
    assert_same_transitions(a, b)
    assert not np.array_equal(make(300, seed=8).actions, a.actions)
    w = make(300, seed=7, weighted=True)
    assert w.weights.shape == (300,) and w.weights.min() >= 0.5 and w.weights.max() <= 2.0
    assert_same_transitions(w.replace(weights=None), a)


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_truncation_rate_and_first(kind):
    make = MAKERS[kind]
    none = make(2000, seed=2, truncation_rate=0.0)
    assert not none.truncations.any()
    every = make(2000, seed=2, truncation_rate=1.0)
    np.testing.assert_array_equal(every.truncations, ~every.terminations)
    # the rate draws last: the other fields are those of any rate
    np.testing.assert_array_equal(none.next_observations, every.next_observations)
    later = make(50, seed=3, first=False)
    _check_ends(later, first=False)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(DataError, match="truncation_rate: expected a number in"):
            make(10, seed=0, truncation_rate=bad)


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_chunks_are_re_iterable_and_their_starts_carry_across(kind):
    source = SyntheticChunks(2500, 700, seed=3, kind=kind)
    chunks = list(source)
    assert [len(c) for c in chunks] == [700, 700, 700, 400]
    for again, c in zip(source, chunks, strict=True):
        assert_same_transitions(again, c)
    whole = concatenate(chunks)
    _check_ends(whole)  # the starts of one batch, as if never cut
    assert_same_transitions(chunks[1], MAKERS[kind](700, (3, 1), first=chunks[1].episode_starts[0]))


def test_chunks_refuse_an_unknown_kind():
    with pytest.raises(DataError, match=r"kind: expected one of \['gridworld', 'pendulum'\]"):
        SyntheticChunks(10, 5, kind="cartpole")


def test_rewards_and_the_tabular_basis():
    obs = np.array([[0.0, 0.0], [1.6, 0.0], [-1.58, 2.0]])
    np.testing.assert_array_equal(pendulum_reward(obs), InvertedPendulumEnv.state_rewards(obs))
    np.testing.assert_array_equal(gridworld_reward(np.array([0, 24, 23])), [0.0, 1.0, 0.0])
    t, sa = gridworld_features()
    assert t.n_features == 25 and sa.n_features == 100


def test_assert_same_transitions_names_what_differs():
    a = gridworld_transitions(20, seed=0)
    assert_same_transitions(a, a.replace())
    with pytest.raises(AssertionError, match="actions"):
        assert_same_transitions(a, a.replace(actions=(a.actions + 1) % 4))
    with pytest.raises(AssertionError, match="weights: present in one batch only"):
        assert_same_transitions(a, a.replace(weights=np.ones(20)))
    with pytest.raises(AssertionError, match="observations: dtype int32 != int64"):
        assert_same_transitions(a.replace(observations=a.observations.astype(np.int32)), a)


def test_the_module_example_runs():
    failed, tried = doctest.testmod(lstdmu.testing)
    assert tried > 0 and failed == 0
