"""TreeQPolicy's vectorised walk against a plain walk of every tree, row by row."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lstdmu.policies.nonparametric import TreeQPolicy


def _loop_q(pol: TreeQPolicy, obs: np.ndarray) -> np.ndarray:
    """Each row down each tree by scikit-learn's rule, one node at a time."""
    q = np.empty((len(obs), pol.n_actions))
    for i, s in enumerate(np.asarray(obs, dtype=np.float64)):
        for a in range(pol.n_actions):
            if pol.mode == "joint":
                x = np.concatenate([s, np.eye(pol.n_actions)[a]])
                trees = np.arange(len(pol.roots))
            else:
                x = s
                trees = np.flatnonzero(pol.tree_action == a)
            x = x.astype(np.float32).astype(np.float64)
            leaves = []
            for t in trees:
                node = pol.roots[t]
                while pol.left[node] >= 0:
                    go_left = x[pol.feature[node]] <= pol.threshold[node]
                    node = pol.left[node] if go_left else pol.right[node]
                leaves.append(pol.value[node])
            q[i, a] = np.asarray(leaves)[None].mean(axis=1)[0]
    return q


def _policy(seed: int, mode: str, n_actions: int, n_trees: int) -> TreeQPolicy:
    from sklearn.ensemble import ExtraTreesRegressor

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(200, 2))
    models = []
    for a in range(1 if mode == "joint" else n_actions):
        inputs = np.hstack([x, np.eye(n_actions)[rng.integers(n_actions, size=200)]])
        if mode == "per_action":
            inputs = x
        y = rng.normal(size=200)
        model = ExtraTreesRegressor(n_trees, min_samples_leaf=2, random_state=a)
        models.append(model.fit(inputs, y))
    return TreeQPolicy.from_sklearn(models, n_actions=n_actions, n_inputs=2, mode=mode)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    mode=st.sampled_from(["joint", "per_action"]),
    n_actions=st.integers(1, 3),
    n_trees=st.integers(1, 6),
    n_rows=st.integers(1, 12),
)
def test_walk_equals_the_plain_loop_bit_for_bit(seed, mode, n_actions, n_trees, n_rows):
    pol = _policy(seed, mode, n_actions, n_trees)
    rng = np.random.default_rng(seed + 1)
    obs = rng.normal(scale=1.5, size=(n_rows, 2))
    inner = np.flatnonzero((pol.left >= 0) & (pol.feature < 2))  # a test on a state value
    if inner.size:  # queries exactly on a threshold (the <= side)
        node = inner[rng.integers(inner.size)]
        obs[0, pol.feature[node]] = pol.threshold[node]
    np.testing.assert_array_equal(pol.q_values(obs), _loop_q(pol, obs))
    np.testing.assert_array_equal(pol(obs), np.argmax(_loop_q(pol, obs), axis=1))


@pytest.mark.parametrize("mode", ["joint", "per_action"])
def test_walk_sends_nan_right_and_infinities_as_scikit_learn(mode):
    pol = _policy(3, mode, 2, 4)
    obs = np.array([[np.nan, 0.1], [np.inf, -np.inf], [0.0, np.nan]])
    np.testing.assert_array_equal(pol.q_values(obs), _loop_q(pol, obs))
