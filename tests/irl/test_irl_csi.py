"""CSI: scores, inverted Bellman targets, the heuristic, and its guarantee on finite MDPs."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression, Ridge
from sklearn.neighbors import KNeighborsRegressor
from sklearn.svm import LinearSVC

from lstdmu import exact, lspi, prepare
from lstdmu.errors import DataError
from lstdmu.features import StateAction, Tabular
from lstdmu.irl import ALGORITHMS, CSI, Algorithm, LSPISolver, ValueIterationSolver
from lstdmu.irl.csi import csi_regression_set, csi_targets, value_iteration_sa
from tests.helpers import grid_data


class TableClassifier(ClassifierMixin, BaseEstimator):
    """A tabular classifier on one-hot inputs: the heaviest action of each state, with
    probability ``confidence`` (the rest spread over the other classes)."""

    def __init__(self, confidence=0.7):
        self.confidence = confidence

    def fit(self, x, y, sample_weight=None):
        w = np.ones(len(y)) if sample_weight is None else sample_weight
        self.classes_ = np.unique(y)
        col = np.searchsorted(self.classes_, y)
        votes = np.zeros((x.shape[1], len(self.classes_)))
        np.add.at(votes, (x.argmax(axis=1), col), w)
        self.table_ = votes.argmax(axis=1)
        return self

    def predict_proba(self, x):
        k = len(self.classes_)
        out = np.full((len(x), k), (1 - self.confidence) / (k - 1))
        out[np.arange(len(x)), self.table_[x.argmax(axis=1)]] = self.confidence
        return out


class NoScores(BaseEstimator):
    def fit(self, x, y):
        return self

    def predict(self, x):
        return np.zeros(len(x), dtype=int)


def _vi(grid):
    return ValueIterationSolver(grid.p, grid.terminal, np.eye(25), gamma=0.9)


def _sa_values(p, table, r_sa, gamma, terminal):
    """V^pi for a state-action reward, terminal next states worth 0 (CSI's convention)."""
    n = p.shape[0]
    pt = p[np.arange(n), table] * ~terminal[None, :]
    return np.linalg.solve(np.eye(n) - gamma * pt, r_sa[np.arange(n), table])


def test_registered_and_satisfies_the_contract():
    assert ALGORITHMS["csi"] is CSI
    assert isinstance(CSI(Tabular(3), n_actions=2, gamma=0.9, solver=None), Algorithm)


def test_targets_and_regression_set_equal_a_plain_loop():
    rng = np.random.default_rng(0)
    n, n_a = 7, 3
    q_taken, q_next = rng.normal(size=n), rng.normal(size=(n, n_a))
    absorbing = rng.random(n) < 0.3
    got = csi_targets(q_taken, q_next, absorbing, gamma=0.8)
    want = [q_taken[i] - (0 if absorbing[i] else 0.8 * max(q_next[i])) for i in range(n)]
    np.testing.assert_allclose(got, want, rtol=1e-15)
    obs, act, w = np.arange(n) * 10, rng.integers(n_a, size=n), rng.uniform(1, 2, n)
    o, a, t, ww = csi_regression_set(obs, act, got, w, n_a, heuristic=True)
    rows = [(obs[i], act[i], got[i], w[i]) for i in range(n)]
    rows += [(obs[i], b, min(got) - 1, w[i]) for i in range(n) for b in range(n_a) if b != act[i]]
    for col, want_col in zip((o, a, t, ww), zip(*rows, strict=True), strict=True):
        np.testing.assert_allclose(col, want_col, rtol=1e-15)


def _grid_csi(grid, **options):
    """CSI on the model-weighted expert data of the grid (every (s, pi_E(s), s') weighted by
    P), a classifier whose rule is the expert's, value iteration as the solver."""
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    return data, CSI(
        Tabular(25),
        n_actions=4,
        gamma=0.9,
        solver=_vi(grid),
        classifier=LogisticRegression(C=100.0, max_iter=5000),
        **options,
    ).fit(data)


@pytest.mark.parametrize("scores", ["predict_proba", "decision_function"])
def test_recovers_a_reward_whose_optimal_policy_is_the_experts_on_the_grid(grid, scores):
    """Model-weighted expert data (every (s, pi_E(s), s') weighted by P), a classifier whose
    rule is the expert's, an exact (tabular) regression: value iteration on R_hat(s, a)
    returns the expert's policy."""
    _, model = _grid_csi(grid, regressor=Ridge(alpha=1e-10, fit_intercept=False), scores=scores)
    nt = ~grid.terminal
    s = np.arange(25)
    np.testing.assert_array_equal(model.classifier_policy_(s)[nt], grid.pi_star[nt])
    np.testing.assert_array_equal(model.policy_(s)[nt], grid.pi_star[nt])
    assert model.scores_method_ == scores
    assert model.reward_.theta is not None and model.reward_.theta.shape == (100,)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.data())
def test_guarantee_with_scores_in_unit_interval(draw_mdp, data):
    """For every finite MDP: scores in [0, 1], the classifier right on every state and an
    exact regression make pi_E optimal for R_hat (module doc), heuristic included."""
    mdp = draw_mdp(data, deterministic=True)
    n_s, n_a = mdp.n_states, mdp.n_actions
    nt = ~mdp.terminal
    r_true = data.draw(hnp.arrays(np.float64, n_s, elements=st.floats(-1, 1)), label="reward")
    _, _, pi_e = exact.value_iteration(mdp.p, r_true, mdp.gamma, mdp.terminal)
    assume(len(np.unique(pi_e[nt])) >= 2)  # a classifier needs two classes
    batch = exact.model_transitions(
        mdp.p, mdp.terminal, state_weights=mdp.state_weights, action_probs=pi_e
    )
    model = CSI(
        Tabular(n_s),
        n_actions=n_a,
        gamma=mdp.gamma,
        solver=ValueIterationSolver(mdp.p, mdp.terminal, np.eye(n_s), gamma=mdp.gamma),
        classifier=TableClassifier(confidence=data.draw(st.floats(0.6, 1.0), label="conf")),
        regressor=Ridge(alpha=1e-10, fit_intercept=False),
    ).fit(batch)
    r_sa = model.reward_.all_actions(np.arange(n_s))
    v_star, q_star, _ = value_iteration_sa(mdp.p, r_sa, mdp.gamma, mdp.terminal)
    v_e = _sa_values(mdp.p, pi_e, r_sa, mdp.gamma, mdp.terminal)
    np.testing.assert_allclose(v_e[nt], v_star[nt], rtol=0, atol=1e-7)
    # strictly: the expert's action is the unique best one
    gap = q_star[nt, pi_e[nt]][:, None] - np.where(
        np.arange(n_a)[None, :] == pi_e[nt][:, None], -np.inf, q_star[nt]
    )
    assert np.all(gap > 0)
    np.testing.assert_array_equal(model.policy_(np.arange(n_s))[nt], pi_e[nt])


def test_lspi_solver_gets_the_regressed_rewards(grid):
    """With an LSPISolver, the policy is LSPI on the batch with r_t = R_hat(s_t, a_t)."""
    batch = grid_data(2000, seed=1)
    sa = StateAction(Tabular(25), 4)
    expert = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    model = CSI(
        Tabular(25), n_actions=4, gamma=0.9, solver=LSPISolver(batch, sa, gamma=0.9, eps=1e-6)
    ).fit(expert)
    r = model.reward_(batch.observations, batch.actions)
    want = lspi(batch.replace(rewards=r), None, sa, gamma=0.9, ridge=0.1, eps=1e-6).policy
    np.testing.assert_array_equal(model.policy_.weights, want.weights)
    s = np.flatnonzero(~grid.terminal)
    agree = np.mean(model.policy_(s) == grid.pi_star[s])
    assert agree >= 0.8, agree


def test_bad_inputs(grid):
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    make = lambda **kw: CSI(Tabular(25), n_actions=4, gamma=0.9, **{"solver": _vi(grid), **kw})  # noqa: E731
    with pytest.raises(DataError, match=r"expected a classifier with scores.*predict_proba or "):
        make(classifier=NoScores()).fit(data)
    with pytest.raises(DataError, match=r"expected a predict_proba method.*LinearSVC"):
        make(classifier=LinearSVC(), scores="predict_proba").fit(data)
    with pytest.raises(DataError, match="scores: expected one of"):
        make(scores="logits").fit(data)
    with pytest.raises(DataError, match=r"regressor: expected fit.*sample_weight"):
        make(regressor=KNeighborsRegressor()).fit(data)
    one = data[data.actions == data.actions[0]]
    with pytest.raises(DataError, match="expected at least 2 distinct actions"):
        make().fit(one)
    with pytest.raises(DataError, match="solver: expected LSPISolver, ValueIterationSolver"):
        make(solver=object()).fit(data)
    sa = StateAction(Tabular(25), 4)
    prepared = prepare(grid_data(100, seed=2), sa)
    with pytest.raises(DataError, match="expected LSPISolver.data as Transitions"):
        make(solver=LSPISolver(prepared, sa, gamma=0.9)).fit(data)
    with pytest.raises(DataError, match="reward_features: expected a StateAction"):
        make(reward_features=Tabular(25)).fit(data)


def test_user_models_are_not_fitted():
    """The classifier and regressor given are cloned, left unfitted."""
    import gymnasium as gym

    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    p, term, r = u.transition_matrix(), u.terminal_states(), u.state_rewards()
    _, _, pi = exact.value_iteration(p, r, 0.9, term)
    clf, reg = LogisticRegression(), Ridge()
    CSI(
        Tabular(25),
        n_actions=4,
        gamma=0.9,
        solver=ValueIterationSolver(p, term, np.eye(25), gamma=0.9),
        classifier=clf,
        regressor=reg,
    ).fit(exact.model_transitions(p, term, action_probs=pi))
    assert not hasattr(clf, "classes_") and not hasattr(reg, "coef_")


def _regression_set(model, data):
    """The regression inputs and targets CSI fitted (sample order, then the heuristic's)."""
    obs, act, tgt, w = csi_regression_set(
        data.observations, data.actions, model.targets_, data.sample_weights, model.n_actions
    )
    return StateAction(Tabular(25), 4)(obs, act), tgt, w


@pytest.mark.parametrize("kernel_gamma", [0.5, 10.0])
def test_svr_by_name_is_the_authors_kernel_regression(grid, kernel_gamma):
    """regressor="svr": R_hat is sklearn's SVR(C=1, epsilon=0.2, gamma=g) on the regression
    set, as a saveable KernelStateActionReward, and the policy is value iteration's on it."""
    from sklearn.svm import SVR

    from lstdmu.policies.rewards import KernelStateActionReward

    data, model = _grid_csi(grid, regressor="svr", kernel_gamma=kernel_gamma)
    assert isinstance(model.reward_, KernelStateActionReward)
    x, y, w = _regression_set(model, data)
    want = SVR(C=1.0, epsilon=0.2, gamma=kernel_gamma).fit(x, y, sample_weight=w)
    s = np.arange(25)
    sa = StateAction(Tabular(25), 4)
    r_sa = model.reward_.all_actions(s)
    for a in range(4):
        want_a = want.predict(sa(s, np.full(25, a)))
        np.testing.assert_allclose(r_sa[:, a], want_a, rtol=1e-12, atol=1e-12)
    _, _, best = value_iteration_sa(grid.p, r_sa, 0.9, grid.terminal)
    np.testing.assert_array_equal(model.policy_(s), best)
    nt = ~grid.terminal
    if kernel_gamma == 10.0:  # a kernel narrower than the one-hot distances: a table
        np.testing.assert_array_equal(model.policy_(s)[nt], grid.pi_star[nt])


def test_named_regressors_refuse_what_they_do_not_know(grid):
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    make = lambda **kw: CSI(Tabular(25), n_actions=4, gamma=0.9, solver=_vi(grid), **kw)  # noqa: E731
    with pytest.raises(DataError, match=r"regressor: expected one of \('ridge', 'svr'\).*'lasso'"):
        make(regressor="lasso").fit(data)
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(DataError, match="kernel_gamma: expected a positive number"):
            make(regressor="svr", kernel_gamma=bad).fit(data)
    ridge = make(regressor="ridge").fit(data)
    default = make().fit(data)
    np.testing.assert_array_equal(ridge.reward_.theta, default.reward_.theta)


# ------------------------------------------------------------ policy="classifier"
@pytest.mark.parametrize("n_actions", [2, 3])
def test_the_classifier_policy_is_pi_c_kept_as_arrays(n_actions, tmp_path):
    """policy='classifier' hands over pi_C (no MDP solved: no solver needed), as a
    ClonedPolicy with pi_C's actions, the same after a save and a load."""
    from lstdmu.data import Transitions
    from lstdmu.features import RBF
    from lstdmu.irl.base import algorithm_options, check_algorithm_options
    from lstdmu.policies.cloned import ClonedPolicy
    from lstdmu.policies.serialize import load_policy, save_policy

    rng = np.random.default_rng(n_actions)
    obs = rng.uniform(-1, 1, (120, 2))
    actions = np.minimum((obs[:, 0] + 1) * n_actions / 2, n_actions - 1).astype(np.int64)
    nxt = np.clip(obs + rng.normal(0, 0.1, obs.shape), -1, 1)
    n = len(obs)
    data = Transitions(observations=obs, actions=actions, next_observations=nxt,
                       terminations=np.zeros(n, bool), truncations=np.zeros(n, bool),
                       episode_starts=np.r_[True, np.zeros(n - 1, bool)])  # fmt: skip
    phi = RBF.from_bounds(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), 3)
    model = CSI(phi, n_actions=n_actions, gamma=0.9, solver=None, policy="classifier").fit(data)
    assert isinstance(model.policy_, ClonedPolicy)
    probe = rng.uniform(-1.2, 1.2, (500, 2))
    want = model.classifier_policy_(probe)
    np.testing.assert_array_equal(model.policy_(probe), want)
    assert np.mean(model.policy_(obs) == actions) > 0.8  # pi_C does fit the expert
    save_policy(model.policy_, tmp_path / "pi_c")
    np.testing.assert_array_equal(load_policy(tmp_path / "pi_c.json")(probe), want)
    # an option of the command line (--option policy=classifier), checked by type
    assert algorithm_options(CSI)["policy"] == "solve"
    check_algorithm_options("csi", CSI, {"policy": "classifier"})
    with pytest.raises(DataError, match=r"policy: expected one of \['solve', 'classifier'\]"):
        CSI(phi, n_actions=n_actions, gamma=0.9, solver=None, policy="pi_c").fit(data)


def test_the_classifier_policy_of_a_nonlinear_classifier_is_pi_c_itself(grid):
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    model = CSI(Tabular(25), n_actions=4, gamma=0.9, solver=None, classifier=TableClassifier(),
                policy="classifier").fit(data)  # fmt: skip
    assert model.policy_ is model.classifier_policy_
    s = np.arange(25)
    np.testing.assert_array_equal(model.policy_(s), model.classifier_policy_(s))
