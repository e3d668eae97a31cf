"""Batched rollouts and Monte-Carlo feature expectations: exact answers and a plain loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu import montecarlo_mu, rollout
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, Tabular
from lstdmu.policies import UniformPolicy
from lstdmu.td import exact

GRID_ID = "lstdmu/GridWorld-v0"
PENDULUM_ID = "lstdmu/InvertedPendulum-v0"

HORIZON = 20


def _grid_policy(grid, kind):
    if kind == "expert":
        return grid.pi_star, grid.expert
    return np.full((25, 4), 0.25), UniformPolicy(4)


# ------------------------------------------------------------------ Monte Carlo
@pytest.mark.parametrize("kind", ["expert", "uniform"])
def test_montecarlo_mu_agrees_with_exact_finite_horizon(grid, kind):
    table, policy = _grid_policy(grid, kind)
    n = 4000
    est = montecarlo_mu(
        grid.env, policy, Tabular(25), gamma=0.9, n_rollouts=n, horizon=HORIZON, seed=7
    )
    truth = exact.feature_expectations_finite_horizon(
        grid.p, table, np.eye(25), 0.9, HORIZON, grid.terminal
    )[0]
    assert est.n_rollouts == n and est.mean.shape == (25,)
    # per state within 5 standard errors (a floor for states the rollouts never reach)
    np.testing.assert_array_less(np.abs(est.mean - truth), 5 * est.standard_error + 2e-3)
    # and overall: squared error about the sum of variances
    assert np.sum((est.mean - truth) ** 2) < 4 * np.sum(est.standard_error**2) + 1e-6
    assert np.abs(truth).sum() > 0.5
    # the expert reaches the goal; its estimated value is mu . R
    v = exact.feature_expectations_finite_horizon(
        grid.p, table, grid.rewards, 0.9, HORIZON, grid.terminal
    )[0]
    se_v = est.standard_error[24]
    assert abs(est.mean @ grid.rewards - v) < 5 * se_v + 1e-3


def test_montecarlo_mu_from_given_start_states(grid):
    starts = np.array([3, 12, 20, 23])
    est = montecarlo_mu(
        grid.env, grid.expert, Tabular(25), gamma=0.9, n_rollouts=4000, horizon=HORIZON,
        seed=3, start_observations=starts,
    )  # fmt: skip
    truth = exact.feature_expectations_finite_horizon(
        grid.p, grid.pi_star, np.eye(25), 0.9, HORIZON, grid.terminal
    )[starts].mean(axis=0)
    np.testing.assert_array_less(np.abs(est.mean - truth), 5 * est.standard_error + 2e-3)
    assert est.mean[[3, 12, 20, 23]].min() > 0.2  # each start state is counted


def test_montecarlo_mu_is_seeded(grid):
    a = montecarlo_mu(grid.env, UniformPolicy(4), Tabular(25), gamma=0.9, n_rollouts=50,
                      horizon=HORIZON, seed=1)  # fmt: skip
    b = montecarlo_mu(grid.env, UniformPolicy(4), Tabular(25), gamma=0.9, n_rollouts=50,
                      horizon=HORIZON, seed=1)  # fmt: skip
    c = montecarlo_mu(grid.env, UniformPolicy(4), Tabular(25), gamma=0.9, n_rollouts=50,
                      horizon=HORIZON, seed=2)  # fmt: skip
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean, c.mean)


# ----------------------------------------------------------- rollout semantics
def test_rollout_feature_sums_returns_and_lengths(grid):
    rng = np.random.default_rng(0)
    out = rollout(grid.env, UniformPolicy(4), n_rollouts=500, horizon=HORIZON, seed=rng,
                  gamma=0.9, phi=Tabular(25))  # fmt: skip
    assert out.lengths.max() <= HORIZON and out.lengths.min() >= 8  # 8 moves to the goal
    assert out.terminated.any() and not out.terminated.all()
    np.testing.assert_array_equal(out.lengths[~out.terminated], HORIZON)
    # recorded reward 1 on entering the goal (discounted gamma^(T-1)); the state reward
    # of the goal counted once at gamma^T: feature_sums . R = gamma * return
    np.testing.assert_allclose(out.feature_sums @ grid.rewards, 0.9 * out.returns, atol=1e-12)
    np.testing.assert_allclose(
        out.returns[out.terminated], 0.9 ** (out.lengths - 1.0)[out.terminated]
    )
    np.testing.assert_array_equal(out.returns[~out.terminated], 0.0)
    # one state counted per action plus the terminal one: undiscounted sums are lengths (+1)
    flat = rollout(grid.env, UniformPolicy(4), n_rollouts=200, horizon=HORIZON,
                   seed=np.random.default_rng(1), gamma=1.0, phi=Tabular(25))  # fmt: skip
    np.testing.assert_allclose(flat.feature_sums.sum(axis=1), flat.lengths + flat.terminated)
    # horizon 0: nothing happens
    none = rollout(grid.env, grid.expert, n_rollouts=3, horizon=0, seed=rng, phi=Tabular(25))
    np.testing.assert_array_equal(none.lengths, 0)
    np.testing.assert_array_equal(none.feature_sums, np.zeros((3, 25)))


def test_rollout_accepts_env_and_id():
    for sim in (GRID_ID, gym.make(GRID_ID), gym.make(GRID_ID).unwrapped):
        out = rollout(sim, UniformPolicy(4), n_rollouts=5, horizon=5, seed=np.random.default_rng(0))
        assert out.lengths.shape == (5,)


# ------------------------------------------------- rollout = plain gymnasium loop
def gym_episode(env, policy, rng, horizon, gamma, phi):
    """One episode with Gymnasium's single-env API, sharing ``rng`` with the policy."""
    env.unwrapped.np_random = rng  # the env draws from the same stream as rollout's sim
    obs, _ = env.reset()
    sums = np.zeros(phi.n_features)
    ret, length, terminated = 0.0, 0, False
    for t in range(horizon):
        sums += gamma**t * phi(np.asarray(obs)[None])[0]
        sample = getattr(policy, "sample", None)
        a = (sample if callable(sample) else lambda o, _: policy(o))(np.asarray(obs)[None], rng)
        obs2, r, term, trunc, _ = env.step(int(a[0]))
        ret += gamma**t * r
        length += 1
        if term:
            sums += gamma ** (t + 1) * phi(np.asarray(obs2)[None])[0]
            terminated = True
            break
        if trunc:
            break
        obs = obs2
    return length, terminated, ret, sums


class FeedbackPolicy:
    """Pendulum: push against the angle and velocity (balances for a while)."""

    def __call__(self, obs):
        u = -(3.0 * obs[:, 0] + obs[:, 1])
        return np.where(u > 0.2, 0, np.where(u < -0.2, 2, 1)).astype(np.int64)


@pytest.mark.parametrize(
    ("env_id", "kind", "horizon"),
    [(GRID_ID, "expert", 20), (GRID_ID, "uniform", 20), (PENDULUM_ID, "feedback", 400),
     (PENDULUM_ID, "uniform", 400)],
)  # fmt: skip
def test_rollout_equals_gymnasium_loop_with_identical_streams(grid, env_id, kind, horizon):
    if env_id == GRID_ID:
        policy = grid.expert if kind == "expert" else UniformPolicy(4)
        phi = Tabular(25)
    else:
        policy = FeedbackPolicy() if kind == "feedback" else UniformPolicy(3)
        phi = RBF(grid_centres(), 1.0)
    env = gym.make(env_id)
    for seed in range(8):
        want = gym_episode(env, policy, np.random.default_rng(seed), horizon, 0.9, phi)
        got = rollout(env.unwrapped, policy, n_rollouts=1, horizon=horizon,
                      seed=np.random.default_rng(seed), gamma=0.9, phi=phi)  # fmt: skip
        assert got.lengths[0] == want[0]
        assert got.terminated[0] == want[1]
        assert got.returns[0] == pytest.approx(want[2], abs=1e-12)
        np.testing.assert_allclose(got.feature_sums[0], want[3], rtol=1e-12, atol=1e-12)


def grid_centres():
    return pendulum_features()[0].centers


def test_rollout_matches_gymnasium_loop_in_distribution(grid):
    """Many rollouts at once (other stream order) vs independent single-env episodes."""
    n = 1500
    batch = rollout(grid.env, UniformPolicy(4), n_rollouts=n, horizon=HORIZON,
                    seed=np.random.default_rng(0), gamma=0.9, phi=Tabular(25))  # fmt: skip
    env = gym.make(GRID_ID)
    rng = np.random.default_rng(1)
    loop = [gym_episode(env, UniformPolicy(4), rng, HORIZON, 0.9, Tabular(25)) for _ in range(n)]
    lengths = np.array([x[0] for x in loop], dtype=float)
    term = np.array([x[1] for x in loop], dtype=float)
    sums = np.array([x[3] for x in loop])
    for a, b in ((batch.lengths.astype(float), lengths), (batch.terminated * 1.0, term)):
        se = np.sqrt(a.var() / n + b.var() / n)
        assert abs(a.mean() - b.mean()) < 5 * se
    se = np.sqrt(batch.feature_sums.var(axis=0) / n + sums.var(axis=0) / n)
    np.testing.assert_array_less(
        np.abs(batch.feature_sums.mean(axis=0) - sums.mean(axis=0)), 5 * se + 1e-3
    )


def test_rollout_does_not_modify_start_observations(grid):
    starts = np.array([0, 5, 10])
    copy = starts.copy()
    rollout(grid.env, grid.expert, n_rollouts=20, horizon=HORIZON, seed=np.random.default_rng(0),
            start_observations=starts)  # fmt: skip
    np.testing.assert_array_equal(starts, copy)


def test_lstdmu_module_exports_rollout_tools():
    assert lstdmu.rollout is rollout and lstdmu.montecarlo_mu is montecarlo_mu


def test_rollout_greedy_policy_sharing_phi_equals_unshared():
    """A greedy policy on phi's own basis reuses phi's values: same actions, same outcome."""
    sim = gym.make(PENDULUM_ID).unwrapped
    rbf = RBF(grid_centres(), 1.0)
    psi_sa = lstdmu.features.StateAction(rbf, 3)
    policy = lstdmu.policies.GreedyPolicy(np.random.default_rng(0).normal(size=30), psi_sa)
    kw = dict(n_rollouts=50, horizon=100, gamma=0.9)
    shared = rollout(sim, policy, seed=np.random.default_rng(1), phi=rbf, **kw)
    other = rollout(sim, policy, seed=np.random.default_rng(1), phi=RBF(grid_centres(), 1.0), **kw)
    np.testing.assert_array_equal(shared.lengths, other.lengths)
    np.testing.assert_array_equal(shared.feature_sums, other.feature_sums)
    assert shared.lengths.min() < 100  # not a vacuous comparison: some episodes fail


def test_rollout_refuses_a_plain_gymnasium_env_and_points_to_evaluate():
    for fn in (rollout, lstdmu.simulate):
        kw = {"n_rollouts": 2} if fn is rollout else {"n_episodes": 2}
        with pytest.raises(lstdmu.DataError, match=r"reset_batch.*use lstdmu\.evaluate"):
            fn(gym.make("CartPole-v1"), "random", horizon=5, seed=0, **kw)


def test_rollout_and_simulate_accept_a_one_observation_callable(grid):
    table = grid.pi_star

    def expert(state):  # written for one Gymnasium observation
        return int(table[int(state)])

    kw = dict(n_rollouts=40, horizon=HORIZON, gamma=0.9, phi=Tabular(25))
    got = rollout(grid.env, expert, seed=np.random.default_rng(4), **kw)
    want = rollout(grid.env, grid.expert, seed=np.random.default_rng(4), **kw)
    np.testing.assert_array_equal(got.lengths, want.lengths)
    np.testing.assert_array_equal(got.feature_sums, want.feature_sums)
    a = lstdmu.simulate(grid.env, expert, n_episodes=10, horizon=HORIZON,
                        seed=np.random.default_rng(2))  # fmt: skip
    np.testing.assert_array_equal(a.actions, table[a.observations])
    with pytest.raises(lstdmu.DataError, match=r"<lambda>: policy: expected .*returned float"):
        rollout(grid.env, lambda s: 0.5, n_rollouts=3, horizon=5, seed=np.random.default_rng(0))
