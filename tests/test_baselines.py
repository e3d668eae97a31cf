"""Behaviour cloning: recovers a linearly separable expert, refuses a single action."""

import numpy as np
import pytest

from lstdmu.data import Transitions
from lstdmu.errors import DataError
from lstdmu.features import RBF, Tabular, grid, pendulum_features
from lstdmu.features import grid as points
from lstdmu.irl import action_agreement
from lstdmu.irl.bc import BASELINES, BehaviourCloning, ClonedPolicy

from .helpers import pendulum_data


def _expert_table_data(pi_star: np.ndarray, repeats: int, episode_length: int) -> Transitions:
    """Every non-goal cell ``repeats`` times with the expert's action, cut into episodes."""
    s = np.tile(np.arange(24), repeats)
    a = pi_star[s]
    n = len(s)
    starts = np.arange(n) % episode_length == 0
    return Transitions(
        observations=s,
        actions=a,
        next_observations=s,
        terminations=np.zeros(n, bool),
        truncations=np.roll(starts, -1),
        episode_starts=starts,
    )


@pytest.mark.parametrize("folds", ["auto", "episodes", "transitions"])
def test_recovers_the_grid_expert_on_one_hot_features(grid, folds):
    """One-hot features make any table linearly separable: BC recovers pi* everywhere."""
    data = _expert_table_data(grid.pi_star, repeats=6, episode_length=24)
    bc = BehaviourCloning(Tabular(25), n_actions=4, folds=folds).fit(data)
    assert isinstance(bc.policy_, ClonedPolicy)
    np.testing.assert_array_equal(bc.policy_(np.arange(24)), grid.pi_star[:24])
    assert action_agreement(bc.policy_, data)[0] == 1.0
    q = bc.policy_.q_values(np.arange(24))
    assert q.shape == (24, 4)
    p = bc.policy_.action_probabilities(np.arange(24))
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    never = np.setdiff1d(np.arange(4), np.unique(grid.pi_star[:24]))
    assert np.all(p[:, never] == 0) and np.all(np.isneginf(q[:, never]))
    assert bc.C_ > 0 and BASELINES["bc"] is BehaviourCloning


def test_a_single_action_is_an_error():
    data = pendulum_data(50, seed=0).replace(actions=np.full(50, 2))
    phi = RBF(grid([0.0], [0.0]))
    with pytest.raises(DataError, match="at least two distinct actions.*got only action 2"):
        BehaviourCloning(phi).fit(data)


def test_held_out_by_episode_needs_two_episodes(grid):
    data = _expert_table_data(grid.pi_star, repeats=2, episode_length=48)
    one = data.replace(episode_starts=np.arange(len(data)) == 0)
    with pytest.raises(DataError, match="at least 2 expert episodes for a held-out split, got 1"):
        BehaviourCloning(Tabular(25), folds="episodes").fit(one)
    with pytest.raises(DataError, match="folds: expected one of"):
        BehaviourCloning(Tabular(25), folds="random").fit(data)


def test_pendulum_controller_and_stochastic_clone():
    """A linear controller in the RBF features is cloned; same seed, same clone."""
    data = pendulum_data(400, seed=4)
    phi = pendulum_features()[0]
    w = np.random.default_rng(0).normal(size=(3, 10))
    actions = np.argmax(phi(data.observations) @ w.T, axis=1)
    data = data.replace(actions=actions)
    bc = BehaviourCloning(phi, Cs=[1e-2, 1.0, 1e2, 1e4]).fit(data)
    assert action_agreement(bc.policy_, data)[0] >= 0.95
    again = BehaviourCloning(phi, Cs=[1e-2, 1.0, 1e2, 1e4]).fit(data)
    np.testing.assert_array_equal(again.policy_(data.observations), bc.policy_(data.observations))
    stoch = bc.policy_.stochastic()
    rng = np.random.default_rng(1)
    a = stoch.sample(data.observations, rng)
    assert a.shape == (400,) and a.min() >= 0 and a.max() <= 2
    np.testing.assert_allclose(stoch.probabilities(data.observations).sum(axis=1), 1.0)
    with pytest.raises(DataError, match="call sample"):
        stoch(data.observations)


# ------------------------------------------------------------------ saved and loaded
def _cartpole_like(n: int, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, size=(n, 4))
    a = (s[:, 2] + 0.5 * s[:, 3] > 0).astype(np.int64)
    starts = np.arange(n) % 50 == 0
    return Transitions(observations=s, actions=a, next_observations=s,
                       terminations=np.zeros(n, bool), truncations=np.roll(starts, -1),
                       episode_starts=starts)  # fmt: skip


@pytest.mark.parametrize("case", ["two actions", "three of four actions"])
def test_a_cloned_policy_saves_and_loads_exactly(tmp_path, grid, case):
    from lstdmu.policies.serialize import load_policy, save_policy

    if case == "two actions":
        data = _cartpole_like(300, 0)
        phi = RBF(points([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5]), 0.7)
        obs = _cartpole_like(97, 1).observations
    else:
        table = np.where(grid.pi_star == 3, 0, grid.pi_star)  # action 3 never taken
        data = _expert_table_data(table, repeats=4, episode_length=24)
        phi, obs = Tabular(25), np.arange(25)
    bc = BehaviourCloning(phi, n_actions=4 if case != "two actions" else 2).fit(data)
    path = save_policy(bc.policy_, tmp_path / "bc")
    import json

    doc = json.loads(path.read_text())
    assert doc["policy"]["type"] == "ClonedPolicy" and "pickle" not in path.read_text()
    with np.load(tmp_path / doc["arrays"], allow_pickle=False) as npz:
        assert {"mean", "scale", "coef", "intercept", "classes"} <= set(npz.files)
    back = load_policy(path)
    assert isinstance(back, ClonedPolicy)
    np.testing.assert_array_equal(back(obs), bc.policy_(obs))
    np.testing.assert_array_equal(back.action_probabilities(obs),
                                  bc.policy_.action_probabilities(obs))  # fmt: skip
    np.testing.assert_array_equal(back.q_values(obs), bc.policy_.q_values(obs))
    assert back(obs[0]) == bc.policy_(obs[0]) and type(back(obs[0])) is int
    # the arrays give scikit-learn's own probabilities
    p = bc.model_.predict_proba(phi(obs))
    np.testing.assert_allclose(back.action_probabilities(obs)[:, bc.model_[-1].classes_], p,
                               rtol=1e-10, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(bc.model_.predict(phi(obs)), back(obs))


def test_a_cloned_policy_file_is_checked(tmp_path):
    import hashlib
    import json

    from lstdmu.policies import serialize
    from lstdmu.policies.serialize import load_policy, save_policy

    bc = BehaviourCloning(Tabular(25), n_actions=4).fit(
        _expert_table_data(np.arange(25) % 4, repeats=3, episode_length=24)
    )
    path = save_policy(bc.policy_, tmp_path / "bc")
    doc = json.loads(path.read_text())
    for field, value, phrase in [
        ("n_actions", 1, "n_actions: expected an integer in"),
        ("n_actions", True, "n_actions: expected an integer in"),
        ("classes", {"array": "mean"}, "classes: expected integers"),
        ("mean", {"array": "coef"}, "mean: expected shape (25,)"),
    ]:
        bad = json.loads(json.dumps(doc))
        bad["policy"][field] = value
        bad[serialize._DIGEST] = hashlib.sha256(serialize._canonical(bad)).hexdigest()
        path.write_text(json.dumps(bad))
        with pytest.raises(DataError, match=phrase.replace("(", r"\(").replace(")", r"\)")):
            load_policy(path)


def test_default_search_is_cheaper_on_large_data():
    """From ``large`` transitions on, 3 folds; an int Cs spreads over c_range."""
    assert BehaviourCloning(Tabular(25)).large == 20_000
    bc = BehaviourCloning(Tabular(25), large=100)
    data = _expert_table_data(np.arange(25) % 4, repeats=5, episode_length=24)
    assert len(bc._splits(data, data.actions)) == 3
    assert len(BehaviourCloning(Tabular(25), large=None)._splits(data, data.actions)) == 5
    np.testing.assert_allclose(BehaviourCloning(Tabular(25), Cs=3, c_range=(1e-2, 1))._grid(),
                               [1e-2, 1e-1, 1])  # fmt: skip
    with pytest.raises(DataError, match="c_range"):
        BehaviourCloning(Tabular(25), c_range=(1, 0))._grid()
