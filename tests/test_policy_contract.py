"""One contract for every policy type, saved and loaded or not: one observation in, one
``int`` out; a batch in, ``(n,)`` int64 out, equal to the one-observation calls; for
scalar, vector and image-shaped observations."""

from __future__ import annotations

import numpy as np
import pytest

from lstdmu.data import Transitions
from lstdmu.features import RBF, FeatureMap, StateAction, Tabular, grid
from lstdmu.irl.abbeel_ng import _zero_policy
from lstdmu.irl.bc import BehaviourCloning
from lstdmu.irl.solvers import LSPISolver
from lstdmu.policies import (
    ConstantPolicy,
    GreedyPolicy,
    TabularPolicy,
    TabularStochasticPolicy,
    UniformPolicy,
)
from lstdmu.policies.serialize import load_policy, save_policy


class ImageMean(FeatureMap):
    """Features of (2, 3, 3) image observations: the mean of each channel and a constant."""

    n_features = 3
    observation_shape = (2, 3, 3)

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        x = np.asarray(observations, dtype=np.float64)
        return np.column_stack([x.mean(axis=(2, 3)), np.ones(len(x))])


def _batches(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "scalar": rng.integers(0, 5, size=7),
        "vector": rng.uniform(-1, 1, size=(7, 2)),
        "image": rng.uniform(-1, 1, size=(7, 2, 3, 3)),
    }


def _deterministic(kind: str) -> list[object]:
    rng = np.random.default_rng(3)
    if kind == "scalar":
        sa = StateAction(Tabular(5), 3)
        return [
            GreedyPolicy(rng.normal(size=sa.n_features), sa),
            TabularPolicy(np.array([0, 2, 1, 1, 0]), 3),
            ConstantPolicy(1, 3, observation_shape=()),
        ]
    if kind == "vector":
        sa = StateAction(RBF(grid(*[np.linspace(-1, 1, 3)] * 2), 0.7), 3)
        return [
            GreedyPolicy(rng.normal(size=sa.n_features), sa),
            ConstantPolicy(2, 3, observation_shape=(2,)),
        ]
    sa = StateAction(ImageMean(), 2)
    return [
        GreedyPolicy(rng.normal(size=sa.n_features), sa),
        ConstantPolicy(1, 2, observation_shape=(2, 3, 3)),
    ]


def _check_deterministic(policy, batch: np.ndarray) -> None:
    actions = policy(batch)
    assert isinstance(actions, np.ndarray) and actions.dtype == np.int64
    assert actions.shape == (len(batch),)
    for obs, a in zip(batch, actions, strict=True):
        one = policy(obs)
        assert type(one) is int and one == a


@pytest.mark.parametrize("kind", ["scalar", "vector", "image"])
def test_deterministic_policies_take_one_observation_or_a_batch(kind, tmp_path):
    batch = _batches(np.random.default_rng(0))[kind]
    for i, policy in enumerate(_deterministic(kind)):
        _check_deterministic(policy, batch)
        if isinstance(policy.psi_sa.base if hasattr(policy, "psi_sa") else None, ImageMean):
            continue  # a user's feature map is not described as data
        loaded = load_policy(save_policy(policy, tmp_path / f"{kind}-{i}.json"))
        _check_deterministic(loaded, batch)
        np.testing.assert_array_equal(loaded(batch), policy(batch))


@pytest.mark.parametrize("kind", ["scalar", "vector"])
def test_stochastic_policies_sample_one_observation_or_a_batch(kind, tmp_path):
    batch = _batches(np.random.default_rng(1))[kind]
    shape = () if kind == "scalar" else (2,)
    policies = [UniformPolicy(3, observation_shape=shape)]
    if kind == "scalar":
        probs = np.random.default_rng(2).dirichlet(np.ones(3), size=5)
        policies.append(TabularStochasticPolicy(probs))
    for i, policy in enumerate(policies):
        loaded = load_policy(save_policy(policy, tmp_path / f"s{kind}-{i}.json"))
        for p in (policy, loaded):
            a = p.sample(batch, np.random.default_rng(5))
            assert a.shape == (len(batch),) and a.dtype == np.int64
            one = p.sample(batch[0], np.random.default_rng(5))
            assert type(one) is int and one == a[0]
            assert p.probabilities(batch[0]).shape == (3,)


def test_the_loops_first_policy_saved_takes_one_observation(tmp_path):
    """``pi^(0)`` of the apprenticeship loop on a Box space: a 2-vector is one observation
    (a saved ``iter-000.json`` once took it as a batch of two)."""
    sa = StateAction(
        RBF(grid(np.linspace(-1.2, 0.6, 3), np.linspace(-0.07, 0.07, 3)), [0.6, 0.05]), 3
    )
    rng = np.random.default_rng(0)
    s = rng.uniform([-1.2, -0.07], [0.6, 0.07], size=(20, 2))
    data = Transitions(
        observations=s,
        actions=rng.integers(0, 3, size=20),
        next_observations=s,
        terminations=np.zeros(20, dtype=bool),
        truncations=np.zeros(20, dtype=bool),
    )
    pi0 = _zero_policy(LSPISolver(data, sa, gamma=0.9))
    loaded = load_policy(save_policy(pi0, tmp_path / "iter-000.json"))
    for p in (pi0, loaded):
        assert p(np.array([-0.5, 0.0])) == 0 and type(p(np.array([-0.5, 0.0]))) is int
        _check_deterministic(p, s)


def test_behaviour_cloning_policy_takes_one_observation():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, size=(200, 4))
    a = (s[:, 2] + 0.5 * s[:, 3] > 0).astype(np.int64)
    data = Transitions(
        observations=s,
        actions=a,
        next_observations=s,
        terminations=np.zeros(200, dtype=bool),
        truncations=np.zeros(200, dtype=bool),
    )
    bc = BehaviourCloning(RBF(grid(*[[-0.5, 0.5]] * 4), 0.7), n_actions=2).fit(data)
    _check_deterministic(bc.policy_, s[:9])
    p = bc.policy_.action_probabilities(s[0])
    assert p.shape == (2,) and np.isclose(p.sum(), 1.0)
    sampled = bc.policy_.stochastic()
    one = sampled.sample(s[0], np.random.default_rng(1))
    assert type(one) is int
