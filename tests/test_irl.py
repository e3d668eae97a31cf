"""The apprenticeship loop: projection and max-margin steps, mixture, guarantees on the grid."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

import lstdmu
from lstdmu import exact
from lstdmu.errors import DataError
from lstdmu.features import StateAction, Tabular
from lstdmu.irl import (
    ApprenticeshipLearner,
    ExactEstimator,
    LSPISolver,
    LSTDEstimator,
    MixturePolicy,
    MonteCarloEstimator,
    ValueIterationSolver,
    max_margin_step,
    mixture_weights,
    projection_step,
    run_apprenticeship,
    trajectory_mu,
)
from lstdmu.policies import ConstantPolicy, TabularPolicy


@pytest.fixture(scope="module")
def grid():
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    p, term, r = u.transition_matrix(), u.terminal_states(), u.state_rewards()
    _, _, best = exact.value_iteration(p, r, 0.9, term)
    return {
        "env": u,
        "P": p,
        "term": term,
        "R": r,
        "d0": u.start_distribution(),
        "expert": TabularPolicy(best, n_actions=4),
    }


def test_projection_two_iterations_by_hand():
    mu_e = np.array([1.0, 1.0])
    mu0 = np.array([0.0, 0.0])
    mubar0, theta1, t1 = projection_step(mu0, None, mu_e)
    np.testing.assert_allclose(mubar0, [0, 0])
    np.testing.assert_allclose(theta1, np.array([1, 1]) / np.sqrt(2))
    assert t1 == pytest.approx(np.sqrt(2))
    # mu1 = (2, 0): the projection of mu_E on the line mubar0 -> mu1 is (1, 0)
    mubar1, theta2, t2 = projection_step(np.array([2.0, 0.0]), mubar0, mu_e)
    np.testing.assert_allclose(mubar1, [1.0, 0.0])
    np.testing.assert_allclose(theta2, [0.0, 1.0])
    assert t2 == pytest.approx(1.0)


def _hull_distance(mus, mu_e):
    """Distance from mu_e to the convex hull of mus, by SLSQP over the simplex (independent)."""
    k = len(mus)
    res = minimize(
        lambda lam: np.sum((lam @ mus - mu_e) ** 2),
        np.full(k, 1 / k),
        bounds=[(0, 1)] * k,
        constraints=[{"type": "eq", "fun": lambda l: l.sum() - 1}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return float(np.sqrt(res.fun))


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5), st.integers(2, 4))
def test_max_margin_t_is_distance_to_hull(seed, k, p):
    rng = np.random.default_rng(seed)
    mus = rng.normal(size=(k, p))
    mu_e = rng.normal(size=p) * 3 + 4  # well outside the hull
    theta, t = max_margin_step(mus, mu_e)
    assert t == pytest.approx(_hull_distance(mus, mu_e), abs=1e-5)
    assert np.linalg.norm(theta) == pytest.approx(1.0, abs=1e-6)
    # theta separates: every margin is at least t
    assert np.all((mu_e - mus) @ theta >= t - 1e-6)


def test_mixture_weights_match_hull_projection():
    rng = np.random.default_rng(3)
    mus = rng.normal(size=(4, 3))
    mu_e = rng.normal(size=3) + 2
    lam = mixture_weights(mus, mu_e)
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0)
    assert np.linalg.norm(lam @ mus - mu_e) == pytest.approx(_hull_distance(mus, mu_e), abs=1e-5)


@pytest.mark.parametrize("method", ["projection", "max_margin"])
def test_exact_loop_reaches_small_true_error(grid, method):
    """Abbeel & Ng's guarantee: exact mu and exact solver drive the error below 0.1 in 40."""
    eye = np.eye(25)
    est = ExactEstimator(grid["P"], grid["term"], eye, 0.9, grid["d0"])
    solver = ValueIterationSolver(grid["P"], grid["term"], eye, 0.9)
    learner = ApprenticeshipLearner(
        est,
        solver,
        Tabular(25),
        method=method,
        eps=0.01,
        max_iter=40,
        evaluator=est,
        true_theta=grid["R"],
    )
    res = learner.fit(None, expert_policy=grid["expert"]).result_
    assert res.best_by_true_error.true_error < 0.1
    # the mixture is at least as close to mu_E as the best single policy
    mus = np.stack([r.true_mu for r in res.records])
    lam = res.mixture().weights
    assert (
        np.linalg.norm(lam @ mus - res.true_mu_expert) <= res.best_by_true_error.true_error + 1e-6
    )
    # with exact estimates the estimated and true errors are the same number
    for r in res.records:
        assert r.estimated_error == pytest.approx(r.true_error, abs=1e-12)
    assert learner.reward_.theta.shape == (25,)


def test_loop_records_and_stops_on_eps():
    calls = []
    mu_e = np.array([1.0, 0.0])

    def estimate(policy):
        return np.array([0.0, 0.0]) if isinstance(policy, ConstantPolicy) else mu_e * 0.95

    def solve(reward):
        calls.append(reward.theta.copy())
        return "pi"

    res = run_apprenticeship(mu_e, estimate, solve, Tabular(2), eps=0.1, max_iter=10)
    # t1 = 1 > eps: one policy; mu1 = 0.95 mu_E lies on the line through mubar0 = 0 and
    # mu_E, so the projection reaches mu_E: t2 = 0 <= eps, stop
    assert len(calls) == 1 and len(res.records) == 2
    assert res.converged and res.final_t == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(calls[0], [1.0, 0.0])
    assert res.best_by_estimate.iteration == 1


def test_unknown_method_is_rejected():
    with pytest.raises(DataError, match="projection"):
        run_apprenticeship(
            np.ones(2), lambda p: np.zeros(2), lambda r: None, Tabular(2), method="gradient"
        )


def test_lstd_variant_on_grid_best_at_iteration_one(grid):
    """The LSTD variant (data only): mu_E by LSTD-mu, LSPI and LSTD-mu-q on D_E alone."""
    rng = np.random.default_rng(0)
    d_e = lstdmu.rollouts.simulate(grid["env"], grid["expert"], n_episodes=100, horizon=20, rng=rng)
    phi = Tabular(25)
    sa = StateAction(phi, 4)
    truth = ExactEstimator(grid["P"], grid["term"], np.eye(25), 0.9, grid["d0"], horizon=20)
    learner = ApprenticeshipLearner(
        LSTDEstimator(phi, phi, sa, 0.9, data=d_e),
        LSPISolver(d_e, sa, 0.9),
        phi,
        eps=0.1,
        max_iter=40,
        evaluator=truth,
        true_theta=grid["R"],
    ).fit(d_e, expert_policy=grid["expert"])
    res = learner.result_
    assert res.best_by_true_error.iteration == 1
    assert res.best_by_true_error.true_error < 0.2
    assert res.best_by_estimate.estimated_error < 1e-6  # "blind"


def test_mc_estimator_and_trajectory_mu(grid):
    phi = Tabular(25)
    rng = np.random.default_rng(1)
    mc = MonteCarloEstimator(grid["env"], phi, 0.9, 3000, 20, rng)
    exact_h = ExactEstimator(grid["P"], grid["term"], np.eye(25), 0.9, grid["d0"], horizon=20)
    target = exact_h.policy(grid["expert"])
    assert np.linalg.norm(mc.expert(None, grid["expert"]) - target) < 0.05
    d_e = lstdmu.rollouts.simulate(
        grid["env"], grid["expert"], n_episodes=3000, horizon=20, rng=rng
    )
    assert np.linalg.norm(trajectory_mu(d_e, phi, 0.9) - target) < 0.05
    with pytest.raises(DataError, match="expert_policy"):
        mc.expert(None, None)


def test_trajectory_mu_by_hand():
    # one episode 0 -> 1 -> 2 (terminal): phi(0) + g phi(1) + g^2 phi(2)
    data = lstdmu.Transitions(
        observations=np.array([0, 1]),
        actions=np.array([0, 0]),
        next_observations=np.array([1, 2]),
        terminations=np.array([False, True]),
        truncations=np.array([False, False]),
    )
    np.testing.assert_allclose(trajectory_mu(data, Tabular(3), 0.5), [1.0, 0.5, 0.25])


def test_mixture_policy_draws_once_per_episode(grid):
    left, right = ConstantPolicy(3), ConstantPolicy(2)  # W and E
    mix = MixturePolicy([left, right], np.array([0.3, 0.7]))
    d = lstdmu.rollouts.simulate(
        grid["env"], mix, n_episodes=2000, horizon=5, rng=np.random.default_rng(0)
    )
    ep = np.cumsum(d.episode_starts) - 1
    per_episode = [set(d.actions[ep == e]) for e in range(d.n_episodes)]
    assert all(len(a) == 1 for a in per_episode)  # one component for a whole episode
    share_e = np.mean([a == {2} for a in per_episode])
    assert abs(share_e - 0.7) < 0.05
    with pytest.raises(DataError):
        mix(np.zeros(3, dtype=np.int64))
    with pytest.raises(DataError, match="summing to 1"):
        MixturePolicy([left, right], np.array([0.5, 0.6]))
