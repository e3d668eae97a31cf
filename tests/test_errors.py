"""Every bad input gets an exception that names what was expected and what was given."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu import (
    DataError,
    LinearReward,
    SingularSystemError,
    Transitions,
    collect,
    exact,
    lspi,
    lstd,
    lstd_mu,
    lstd_mu_q,
    lstd_q,
    montecarlo_mu,
    prepare,
    rollout,
)
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, StateAction, Tabular
from lstdmu.policies import ConstantPolicy, GreedyPolicy, TabularPolicy, UniformPolicy, act

GRID_ID = "lstdmu/GridWorld-v0"

RBF10 = pendulum_features()[0]


def raises(exc, *words):
    """``pytest.raises`` whose message must contain every word (literally)."""
    pattern = "".join(f"(?=[\\s\\S]*{re.escape(w)})" for w in words)
    return pytest.raises(exc, match=pattern)


@pytest.fixture(scope="module")
def data():
    return collect(GRID_ID, "random", n_transitions=60, seed=0)


@pytest.fixture(scope="module")
def sa():
    return StateAction(Tabular(25), 4)


# ------------------------------------------------------------------- shapes
def test_wrong_shape_in_transitions():
    with raises(DataError, "Transitions.actions", "expected shape (3,)", "got (2,)"):
        Transitions(
            observations=np.zeros(3, int),
            actions=np.zeros(2, int),
            next_observations=np.zeros(3, int),
            terminations=np.zeros(3, bool),
            truncations=np.zeros(3, bool),
        )


def test_wrong_shape_of_feature_map_output(data):
    with raises(DataError, "expected shape (60, k)", "got (61, 2)"):
        lstd_mu(data, lambda o: np.ones((len(o) + 1, 2)), Tabular(25), gamma=0.9)


def test_wrong_shape_of_reward(data):
    with raises(DataError, "reward: expected shape (60,)", "got (60, 2)"):
        lstd(data, lambda o: np.ones((len(o), 2)), Tabular(25), gamma=0.9)


def test_wrong_observation_shape_for_rbf():
    d = Transitions(
        observations=np.zeros((3, 3)),
        actions=np.zeros(3, int),
        next_observations=np.zeros((3, 3)),
        terminations=np.zeros(3, bool),
        truncations=np.zeros(3, bool),
    )
    with raises(DataError, "RBF: expected observations of shape (n, 2)", "got (3, 3)"):
        lstd_mu(d, RBF10, RBF10, gamma=0.9)


def test_wrong_shape_of_policy_probabilities(data, sa):
    class ThreeActions:
        def probabilities(self, obs):
            return np.full((len(obs), 3), 1 / 3)

    with raises(DataError, "policy.probabilities", "(", ", 4)", "got shape (", ", 3)"):
        lstd_mu_q(data, ThreeActions(), Tabular(25), sa, gamma=0.9)


def test_policy_probabilities_not_summing_to_one(data, sa):
    class Loose:
        def probabilities(self, obs):
            return np.full((len(obs), 4), 0.3)

    with raises(DataError, "expected rows summing to 1", "got row sums in [1.2, 1.2]"):
        lstd_mu_q(data, Loose(), Tabular(25), sa, gamma=0.9)


def test_wrong_shape_of_greedy_weights(sa):
    with raises(DataError, "GreedyPolicy: expected weights of shape (100,)", "got (3,)"):
        GreedyPolicy(np.zeros(3), sa)


def test_state_action_basis_passed_as_state_features(data, sa):
    with raises(DataError, "psi: expected state features", "got StateAction(Tabular(25), 4)"):
        lstd_mu(data, Tabular(25), sa, gamma=0.9)
    with raises(DataError, "phi: expected state features", "got StateAction(Tabular(25), 4)"):
        lstd_mu_q(data, ConstantPolicy(0), sa, sa, gamma=0.9)


def test_psi_sa_not_a_state_action_basis(data):
    with raises(DataError, "psi_sa: expected lstdmu.features.StateAction", "got Tabular"):
        lstd_q(data, ConstantPolicy(0), None, Tabular(25), gamma=0.9)


def test_exact_phi_of_the_wrong_shape(grid):
    # a transposed phi used to be reshaped silently into nonsense
    with raises(DataError, "phi: expected shape (25,) or (25, k)", "got (5, 25)"):
        exact.feature_expectations(grid.p, grid.pi_star, np.eye(25)[:, :5].T, 0.9)
    with raises(DataError, "phi: expected shape (25,) or (25, k)", "got (24,)"):
        exact.feature_expectations_finite_horizon(grid.p, grid.pi_star, np.ones(24), 0.9, 5)
    with raises(DataError, "phi: expected shape (25,) or (25, k)", "got (25, 2, 2)"):
        exact.state_action_feature_expectations(grid.p, grid.pi_star, np.ones((25, 2, 2)), 0.9)


def test_exact_model_transitions_bad_weights_and_policy(grid):
    with raises(DataError, "state_weights", "shape (25,)", "got shape (1,)"):
        exact.model_transitions(grid.p, state_weights=np.ones(1))
    with raises(DataError, "state_weights", "non-negative", "min -1.0"):
        exact.model_transitions(grid.p, state_weights=-np.ones(25))
    with raises(DataError, "policy", "summing to 1", "row sums in [4, 4]"):
        exact.model_transitions(grid.p, action_probs=np.ones((25, 4)))
    with raises(DataError, "policy: expected integer actions in [0, 4)"):
        exact.model_transitions(grid.p, action_probs=np.full(25, 4))


# ---------------------------------------------------------------------- NaN
def test_nan_in_observations():
    obs = np.zeros((3, 2))
    obs[1, 0] = np.nan
    with raises(DataError, "Transitions.observations: expected finite values", "nan", "index 1"):
        Transitions(
            observations=obs,
            actions=np.zeros(3, int),
            next_observations=np.zeros((3, 2)),
            terminations=np.zeros(3, bool),
            truncations=np.zeros(3, bool),
        )


def test_nan_from_a_feature_map(data):
    with raises(DataError, "expected finite features", "got NaN or infinity"):
        lstd_mu(data, lambda o: np.where(o > 3, np.nan, 1.0), Tabular(25), gamma=0.9)


def test_nan_from_a_reward(data):
    with raises(DataError, "reward: expected finite rewards", "got NaN or infinity"):
        lstd(data, lambda o: np.where(o > 3, np.nan, 1.0), Tabular(25), gamma=0.9)


def test_nan_in_a_model():
    p = np.full((2, 1, 2), 0.5)
    p[0, 0, 0] = np.nan
    with raises(DataError, "P: expected non-negative rows", "summing to 1", "got"):
        exact.values(p, [0, 0], np.zeros(2), 0.9)


# ------------------------------------------------------------ action ranges
def test_data_actions_out_of_range_for_state_action_basis(data):
    with raises(DataError, "Transitions.actions: expected actions in [0, 2)", "got", "at index"):
        lstd_mu_q(data, ConstantPolicy(0), Tabular(25), StateAction(Tabular(25), 2), gamma=0.9)


def test_state_action_design_actions_out_of_range():
    with raises(DataError, "StateAction: expected actions in [0, 4)", "got 7"):
        StateAction(Tabular(25), 4)(np.array([0, 1]), np.array([0, 7]))


def test_policy_returning_out_of_range_actions_in_lstd_mu_q(data, sa):
    with raises(DataError, "policy: expected actions in [0, 4)", "got 5"):
        lstd_mu_q(data, lambda o: np.full(len(o), 5), Tabular(25), sa, gamma=0.9)


def test_policy_returning_out_of_range_actions_in_collect():
    with raises(DataError, "policy: expected actions in [0, 4)", "got 7"):
        collect(GRID_ID, lambda o: np.array([7]), n_transitions=3, seed=0)


def test_policy_returning_out_of_range_actions_in_rollout(grid):
    with raises(DataError, "policy: expected actions in [0, 4)", "got 9"):
        rollout(grid.env, lambda o: np.full(len(o), 9), n_rollouts=2, horizon=3,
                seed=np.random.default_rng(0))  # fmt: skip


def test_policy_returning_float_actions(data, sa):
    with raises(DataError, "policy: expected", "integer actions", "got float64"):
        lstd_q(data, lambda o: np.zeros(len(o)), None, sa, gamma=0.9)


def test_tabular_states_out_of_range(data):
    shifted = data.replace(observations=data.observations + 10)
    with raises(DataError, "Tabular: expected states in [0, 25)", "got"):
        lstd_mu(shifted, Tabular(25), Tabular(25), gamma=0.9)


def test_tabular_policy_states_out_of_range():
    with raises(DataError, "TabularPolicy: expected states in [0, 2)", "got [5]"):
        TabularPolicy(np.array([0, 1]))(np.array([5]))


# ---------------------------------------------------------------- empty data
def test_empty_transitions():
    with raises(DataError, "expected at least one transition", "got 0"):
        Transitions(
            observations=np.zeros(0, int),
            actions=np.zeros(0, int),
            next_observations=np.zeros(0, int),
            terminations=np.zeros(0, bool),
            truncations=np.zeros(0, bool),
        )


@pytest.mark.parametrize("source", [[], iter([]), ()])
def test_empty_source(source):
    with raises(DataError, "expected at least one chunk of transitions", "empty source"):
        lstd_mu(source, Tabular(25), Tabular(25), gamma=0.9)


def test_source_of_the_wrong_type(data):
    with raises(DataError, "expected Transitions or an iterable of Transitions", "got int"):
        lstd_mu(5, Tabular(25), Tabular(25), gamma=0.9)
    with raises(DataError, "data chunk: expected Transitions", "got int"):
        lstd_mu([data, 5], Tabular(25), Tabular(25), gamma=0.9)


def test_no_start_states(data):
    est = lstd_mu(data.replace(episode_starts=np.zeros(60, bool)), Tabular(25), Tabular(25),
                  gamma=0.9)  # fmt: skip
    with raises(DataError, "expected a non-empty sample of start observations", "pass"):
        est.at_start()


def test_recorded_rewards_missing(data, sa):
    with raises(DataError, "reward=None: expected recorded rewards in the data", "got none"):
        lstd_q(data.replace(rewards=None), ConstantPolicy(0), None, sa, gamma=0.9)


# ---------------------------------------------------------- singular system
def test_singular_system_without_ridge(data):
    """Ridge 0 with states never visited: A has zero rows."""
    assert len(np.unique(data.observations)) < 25
    with raises(SingularSystemError, "expected a non-singular 25x25 matrix", "condition number",
                "ridge"):  # fmt: skip
        lstd_mu(data, Tabular(25), Tabular(25), gamma=0.9, ridge=0)
    # the same data with ridge is fine
    lstd_mu(data, Tabular(25), Tabular(25), gamma=0.9, ridge=1e-6)


def test_singular_state_action_system_in_lspi(data, sa):
    with raises(SingularSystemError, "expected a non-singular 100x100 matrix", "ridge"):
        lspi(data, None, sa, gamma=0.9, ridge=0)
    assert issubclass(SingularSystemError, ValueError)


# ----------------------------------------------------------- bad options
@pytest.mark.parametrize("gamma", [1.0, 1.5, -0.1, float("nan")])
def test_gamma_out_of_range(data, gamma):
    with raises(DataError, "gamma: expected a discount in [0, 1)", f"got {gamma}"):
        lstd_mu(data, Tabular(25), Tabular(25), gamma=gamma)


def test_gamma_out_of_range_everywhere(data, sa, grid):
    for call in (
        lambda: lstd_q(data, ConstantPolicy(0), None, sa, gamma=1.0),
        lambda: lspi(data, None, sa, gamma=1.0),
        lambda: montecarlo_mu(grid.env, grid.expert, Tabular(25), gamma=1.0, n_rollouts=2,
                              horizon=3, seed=0),
    ):  # fmt: skip
        with raises(DataError, "gamma: expected a discount in [0, 1)", "got 1.0"):
            call()


@pytest.mark.parametrize("ridge", [-1.0, float("inf"), float("nan")])
def test_bad_ridge(data, ridge):
    with raises(DataError, "ridge: expected a finite non-negative number", f"got {ridge}"):
        lstd(data, None, Tabular(25), gamma=0.9, ridge=ridge)


def test_lspi_max_iter_zero(data, sa):
    with raises(DataError, "lspi: expected max_iter >= 1", "got 0"):
        lspi(data, None, sa, gamma=0.9, max_iter=0)


def test_lspi_negative_eps(data, sa):
    with raises(DataError, "lspi: expected eps >= 0", "got -1"):
        lspi(data, None, sa, gamma=0.9, eps=-1)


def test_lspi_one_shot_iterator(data, sa):
    with raises(DataError, "re-iterable source", "got a one-shot iterator"):
        lspi(iter([data]), None, sa, gamma=0.9)
    with raises(DataError, "re-iterable source", "got a one-shot iterator"):
        lspi(data.iter_chunks(10), None, sa, gamma=0.9)


def test_prepared_data_with_another_basis(data, sa):
    prepared = prepare(data, sa)
    with raises(DataError, "prepared data: expected the psi_sa object", "got"):
        lspi(prepared, None, StateAction(Tabular(25), 4), gamma=0.9)
    with raises(DataError, "truncation_as_terminal", "True"):
        lstd_q(prepared, ConstantPolicy(0), None, sa, gamma=0.9, truncation_as_terminal=True)


def test_rollout_bad_counts(grid):
    with raises(DataError, "expected n_rollouts >= 1 and horizon >= 0", "got 0, 3"):
        rollout(grid.env, grid.expert, n_rollouts=0, horizon=3, seed=np.random.default_rng(0))


def test_not_a_simulator():
    with raises(DataError, "expected an object with reset_batch", "got TimeLimit"):
        rollout(gym.make("CartPole-v1"), ConstantPolicy(0), n_rollouts=1, horizon=1,
                seed=np.random.default_rng(0))  # fmt: skip


def test_collect_stopping_rule():
    with raises(DataError, "expected n_transitions or n_episodes", "got n_transitions=None"):
        collect(GRID_ID, "random", seed=0)


def test_feature_map_options():
    with raises(DataError, "Tabular: expected n_states >= 1", "got 0"):
        Tabular(0)
    with raises(DataError, "RBF: expected positive finite sigma", "got 0"):
        RBF(np.zeros((2, 2)), sigma=0)
    with raises(DataError, "RBF: expected centers of shape (m, d)", "got (0, 2)"):
        RBF(np.zeros((0, 2)))
    with raises(DataError, "StateAction: expected n_actions >= 1", "got 0"):
        StateAction(Tabular(5), 0)
    with raises(DataError, "LinearReward: expected theta of shape (5,)", "got (3,)"):
        LinearReward(np.zeros(3), Tabular(5))
    # a callable phi's width is known only once called
    reward = LinearReward(np.zeros(3), lambda o: np.ones((len(o), 2)))
    with raises(DataError, "LinearReward: expected phi with 3 features", "got 2"):
        reward(np.zeros((4, 1)))


# ------------------------------------------------------------ non-callables
def test_non_callable_reward(data, sa):
    for call in (
        lambda: lstd(data, 3, Tabular(25), gamma=0.9),
        lambda: lstd_q(data, ConstantPolicy(0), np.zeros(25), sa, gamma=0.9),
        lambda: lspi(data, "goal", sa, gamma=0.9),
    ):
        with raises(DataError, "reward: expected a callable obs -> (n,) or None", "got"):
            call()


def test_non_callable_feature_map(data):
    with raises(DataError, "feature map: expected a callable", "got ndarray"):
        lstd_mu(data, np.eye(25), Tabular(25), gamma=0.9)
    with raises(DataError, "phi: expected a feature map", "got None"):
        lstd_mu(data, None, Tabular(25), gamma=0.9)


def test_non_callable_policy(data, sa):
    with raises(DataError, "policy: expected a callable on observations", "got int"):
        lstd_mu_q(data, 5, Tabular(25), sa, gamma=0.9)
    with raises(DataError, "policy: expected a callable", "got int"):
        collect(GRID_ID, 123, n_transitions=3, seed=0)


def test_unknown_policy_string_in_collect():
    with raises(DataError, "policy: expected a callable or 'random'", "got 'greedy'"):
        collect(GRID_ID, "greedy", n_transitions=3, seed=0)


def test_stochastic_policy_misuse():
    with raises(DataError, "UniformPolicy is stochastic", "sample(observations, rng)"):
        UniformPolicy(4)(np.zeros(3, int))
    with raises(DataError, "a stochastic policy needs a numpy.random.Generator"):
        act(UniformPolicy(4), np.zeros(3, int), None, 4)


def test_errors_are_library_errors():
    assert issubclass(DataError, lstdmu.LstdmuError) and issubclass(DataError, ValueError)
    assert issubclass(SingularSystemError, lstdmu.LstdmuError)
