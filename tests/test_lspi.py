"""LSPI: optimal on the GridWorld, a textbook policy-iteration loop, and the pendulum."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu import Transitions, exact, lspi, lstd_q
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, ScaledFeatures, StateAction, Tabular
from lstdmu.policies import ConstantPolicy, GreedyPolicy
from tests.helpers import CountingRBF, grid_data

PENDULUM_ID = "lstdmu/InvertedPendulum-v0"

PENDULUM_CENTERS = pendulum_features()[0].centers


def random_pendulum_episodes(sim, n_episodes: int, rng: np.random.Generator) -> Transitions:
    """Uniformly random actions from the start distribution until failure, batched."""
    obs = sim.reset_batch(n_episodes, rng)
    live = np.arange(n_episodes)
    parts, t = [], 0
    while live.size:
        a = rng.integers(0, 3, size=live.size)
        nxt, r, term = sim.step_batch(obs, a, rng)
        parts.append((live, np.full(live.size, t), obs, a, nxt, term, r))
        obs, live, t = nxt[~term], live[~term], t + 1

    def cat(i):
        return np.concatenate([p[i] for p in parts])

    order = np.lexsort((cat(1), cat(0)))  # episode by episode, in time order
    return Transitions(
        observations=cat(2)[order],
        actions=cat(3)[order],
        next_observations=cat(4)[order],
        terminations=cat(5)[order],
        truncations=np.zeros(len(order), dtype=bool),
        episode_starts=(cat(1) == 0)[order],
        rewards=cat(6)[order],
    )


# --------------------------------------------------------------------- GridWorld
def _q_gap(q: np.ndarray) -> np.ndarray:
    srt = np.sort(q, axis=1)
    return srt[:, -1] - srt[:, -2]


def test_lspi_on_model_weighted_gridworld_is_value_iteration(grid):
    """Tabular LSPI on the exact (model-weighted) data is exact policy iteration."""
    d = exact.model_transitions(grid.p, grid.terminal)  # every (s, a, s'), uniform actions
    psi_sa = StateAction(Tabular(25), 4)
    res = lspi(d, grid.reward, psi_sa, gamma=0.9, ridge=1e-10, eps=1e-8, max_iter=30)
    assert res.converged and res.n_iterations < 30
    actions = res.policy(np.arange(25))
    unique = _q_gap(grid.q_star) > 1e-6
    assert 10 < unique.sum() < 25  # there are ties (diagonal cells) and unique maxima
    np.testing.assert_array_equal(actions[unique], grid.pi_star[unique])
    # optimal everywhere, and ties broken to the lowest action as VI does
    q_of_action = grid.q_star[np.arange(25), actions]
    np.testing.assert_allclose(q_of_action, grid.v_star, atol=1e-9)
    np.testing.assert_array_equal(actions, grid.pi_star)
    # its Q-function is Q*
    q_hat = res.policy.q_values(np.arange(25))
    nt = ~grid.terminal
    np.testing.assert_allclose(q_hat[nt], grid.q_star[nt], atol=1e-8)


def test_lspi_on_sampled_uniform_gridworld_is_near_optimal(grid):
    d = grid_data(30_000, 0, truncation_rate=0.0)  # uniform non-goal cells and actions
    psi_sa = StateAction(Tabular(25), 4)
    res = lspi(d, grid.reward, psi_sa, gamma=0.9, ridge=1e-3, eps=1e-6, max_iter=30)
    assert res.converged
    actions = res.policy(np.arange(25))
    clear = _q_gap(grid.q_star) > 0.01  # maxima that 30000 samples resolve
    assert clear.sum() >= 8
    np.testing.assert_array_equal(actions[clear], grid.pi_star[clear])
    v_pi = exact.values(grid.p, actions, grid.rewards, 0.9, grid.terminal)
    assert np.max(grid.v_star - v_pi) < 0.01


def test_lspi_recorded_rewards_equal_state_rewards_scaled(grid):
    """GridWorld: R(s) = 1 at the goal (counted once, discounted) vs r = 1 on entering it:
    the state-reward system's b is gamma times the recorded one, so w_state = gamma w_rec."""
    d = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=3000, seed=2)
    psi_sa = StateAction(Tabular(25), 4)
    kw = dict(gamma=0.9, ridge=0.1, eps=1e-6, max_iter=20)
    by_state = lspi(d, grid.reward, psi_sa, **kw)
    by_record = lspi(d, None, psi_sa, **kw)
    assert by_state.n_iterations == by_record.n_iterations
    np.testing.assert_allclose(by_state.weights, 0.9 * by_record.weights, rtol=1e-10, atol=1e-13)


# ------------------------------------------------------- textbook policy iteration
def textbook_lspi(data, reward_fn, gamma, ridge, eps, max_iter, tat=False):
    """Dense LSTD-Q + greedy improvement, with SPEC 2's conventions, one matrix at a time."""
    f = RBF(PENDULUM_CENTERS, 1.0)
    x = StateAction(f, 3)(data.observations, data.actions)
    fn = f(data.next_observations)
    w_t = data.sample_weights
    absorbing = data.terminations | (data.truncations if tat else False)
    target = reward_fn(data.observations) + gamma * data.terminations * reward_fn(
        data.next_observations
    )
    b = x.T @ (w_t * target)
    w, history = np.zeros(30), []
    for _ in range(max_iter):
        q = fn @ w.reshape(3, 10).T
        greedy = np.argmax(q >= q.max(axis=1, keepdims=True) - 1e-9, axis=1)
        xn = np.zeros((len(data), 30))
        for a in range(3):
            rows = greedy == a
            xn[rows, a * 10 : (a + 1) * 10] = fn[rows]
        xn[absorbing] = 0.0
        a_mat = (x * w_t[:, None]).T @ (x - gamma * xn) + ridge * np.eye(30)
        w_new = np.linalg.solve(a_mat, b)
        history.append(np.linalg.norm(w_new - w))
        w = w_new
        if history[-1] < eps:
            break
    return w, history


@pytest.mark.parametrize(("tat", "n"), [(False, 800), (True, 800), (False, 40_000)])
def test_lspi_equals_textbook_policy_iteration(tat, n):
    """n = 40000: past the size at which batches are processed in row blocks."""
    rng = np.random.default_rng(0)
    obs = rng.uniform([-1.5, -2], [1.5, 2], size=(n, 2))
    flag = rng.integers(0, 6, size=n)
    d = Transitions(
        observations=obs,
        actions=rng.integers(0, 3, size=n),
        next_observations=obs + rng.normal(scale=0.2, size=(n, 2)),
        terminations=flag == 0,
        truncations=flag == 1,
        weights=rng.uniform(0.5, 1.5, size=n),
    )

    def reward(o):
        return -np.abs(o[:, 0]) - 0.1 * o[:, 1] ** 2

    psi_sa = StateAction(RBF(PENDULUM_CENTERS, 1.0), 3)
    res = lspi(
        d, reward, psi_sa, gamma=0.9, ridge=1e-2, eps=1e-6, max_iter=15,
        truncation_as_terminal=tat,
    )  # fmt: skip
    w_ref, hist_ref = textbook_lspi(d, reward, 0.9, 1e-2, 1e-6, 15, tat)
    assert res.n_iterations == len(hist_ref) > 2
    np.testing.assert_allclose(res.history, hist_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res.weights, w_ref, rtol=1e-8, atol=1e-10)
    assert res.converged == (hist_ref[-1] < 1e-6)


def test_lspi_sources_agree_and_semantics(grid):
    d = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=2000, seed=4)
    psi_sa = StateAction(Tabular(25), 4)
    kw = dict(gamma=0.9, ridge=0.1, eps=1e-4, max_iter=20)
    whole = lspi(d, grid.reward, psi_sa, **kw)
    chunks = list(d.iter_chunks(300))
    for src in (chunks, tuple(chunks), lstdmu.prepare(d, psi_sa)):
        other = lspi(src, grid.reward, psi_sa, **kw)
        assert other.n_iterations == whole.n_iterations
        np.testing.assert_allclose(other.weights, whole.weights, rtol=1e-10, atol=1e-12)
    # history and convergence
    assert whole.converged and whole.history[-1] < 1e-4
    assert all(h >= 1e-4 for h in whole.history[:-1])
    assert len(whole.condition_numbers) == whole.n_iterations
    assert isinstance(whole.policy, GreedyPolicy)
    np.testing.assert_array_equal(whole.policy.weights, whole.weights)
    # max_iter stops without convergence
    capped = lspi(d, grid.reward, psi_sa, **{**kw, "max_iter": 1})
    assert capped.n_iterations == 1 and not capped.converged
    # one iteration = LSTD-Q of pi_0 = action 0 everywhere (the greedy policy of w = 0)
    q0 = lstd_q(d, ConstantPolicy(0), grid.reward, psi_sa, gamma=0.9, ridge=0.1)
    np.testing.assert_allclose(capped.weights, q0.weights[:, 0], rtol=1e-12, atol=1e-14)
    # an explicit initial policy is used
    init = lspi(d, grid.reward, psi_sa, **{**kw, "max_iter": 1}, initial_policy=grid.expert)
    q_e = lstd_q(d, grid.expert, grid.reward, psi_sa, gamma=0.9, ridge=0.1)
    np.testing.assert_allclose(init.weights, q_e.weights[:, 0], rtol=1e-12, atol=1e-14)
    assert np.abs(init.weights - capped.weights).max() > 1e-3


# ---------------------------------------------------------------------- pendulum
@pytest.fixture(scope="module")
def pendulum():
    return gym.make(PENDULUM_ID).unwrapped


def _pendulum_lspi(sim, seed: int, ridge: float = 1e-6):
    rng = np.random.default_rng(seed)
    data = random_pendulum_episodes(sim, 1000, rng)
    psi_sa = StateAction(RBF(PENDULUM_CENTERS, 1.0), 3)
    res = lspi(
        data, lambda obs: sim.state_rewards(obs), psi_sa,
        gamma=0.95, ridge=ridge, eps=0.01, max_iter=50,
    )  # fmt: skip
    return data, res


def test_pendulum_lspi_quick(pendulum):
    """One training set (fast suite): the learnt policy balances."""
    data, res = _pendulum_lspi(pendulum, seed=123)
    assert data.n_episodes == 1000 and data.terminations.sum() == 1000
    assert res.converged
    out = lstdmu.rollout(
        pendulum, res.policy, n_rollouts=20, horizon=3000, seed=np.random.default_rng(0)
    )
    assert out.lengths.mean() >= 2500


@pytest.mark.slow
def test_pendulum_lspi_balances_like_lagoudakis_parr(pendulum):
    """1000 random episodes, 20 independent training sets, 100 evaluation runs each capped
    at 3000 steps: mean balancing time >= 2500 (Lagoudakis & Parr 2003: about 2850)."""
    t0 = time.perf_counter()
    means, iterations = [], []
    for seed in range(20):
        data, res = _pendulum_lspi(pendulum, seed)
        out = lstdmu.rollout(
            pendulum, res.policy, n_rollouts=100, horizon=3000,
            seed=np.random.default_rng(10_000 + seed),
        )  # fmt: skip
        means.append(out.lengths.mean())
        iterations.append(res.n_iterations)
    elapsed = time.perf_counter() - t0
    print(
        f"\npendulum LSPI: mean balancing {np.mean(means):.1f} steps "
        f"(per training set {np.round(means).astype(int).tolist()}), "
        f"LSPI iterations {iterations}, {elapsed:.1f} s"
    )
    assert np.mean(means) >= 2500


@pytest.mark.parametrize("rule", ["absolute", "relative"])
def test_lspi_stops_at_the_first_change_below_eps(rule):
    """``absolute`` (SPEC 2): ``||w_{k+1} - w_k|| < eps`` stops, ``>= eps`` goes on;
    ``relative``: the same with ``||w_{k+1} - w_k|| / ||w_{k+1}||``; for several eps."""
    rng = np.random.default_rng(3)
    sim = gym.make(PENDULUM_ID).unwrapped
    data = random_pendulum_episodes(sim, 200, rng)
    psi_sa = StateAction(RBF(PENDULUM_CENTERS, 1.0), 3)
    kw = dict(gamma=0.95, ridge=1e-3, max_iter=12, stop=rule)
    full = lspi(data, None, psi_sa, eps=0.0, **kw)
    assert len(full.history) == 12 and not full.converged and full.stopped_by == "max_iter"
    norms = [np.linalg.norm(w) for w in _weights_per_iteration(data, psi_sa, kw)]
    np.testing.assert_allclose(full.relative_history, np.array(full.history) / norms, rtol=1e-12)
    hist = np.array(full.history if rule == "absolute" else full.relative_history)
    for k in range(1, 6):
        eps = float(hist[k]) * (1 + 1e-9)  # just above the k-th change
        stop = int(np.flatnonzero(hist < eps)[0]) + 1
        res = lspi(data, None, psi_sa, eps=eps, **kw)
        assert res.converged and res.n_iterations == stop and res.stopped_by == rule
        np.testing.assert_allclose(res.history, full.history[:stop], rtol=1e-10)
        # eps equal to that change: not below it, so LSPI goes on to the next smaller one
        at = lspi(data, None, psi_sa, eps=float(hist[stop - 1]), **kw)
        later = np.flatnonzero(hist < hist[stop - 1])
        assert at.n_iterations == (int(later[0]) + 1 if later.size else 12) > stop


def _weights_per_iteration(data, psi_sa, kw):
    """w_1 .. w_12, each from LSPI capped at that many iterations."""
    return [
        lspi(data, None, psi_sa, **{**kw, "eps": 0.0, "max_iter": k}).weights for k in range(1, 13)
    ]


# ------------------------------------------------------------ scale-free stopping
def _scaled(base, c: float, n_actions: int) -> StateAction:
    """``c * base`` as a state-action basis."""
    k = base.n_features
    return StateAction(ScaledFeatures(base, np.zeros(k), np.full(k, 1.0 / c)), n_actions)


SCALES = (1e-8, 1e-4, 1.0, 1e4, 1e8)


def test_lspi_default_stopping_rule_is_scale_free():
    """Features scaled by c and the ridge by c^2 scale the weights by 1/c: the default
    rule stops at the same iteration with the same policy at every scale (the absolute
    rule of SPEC 2 stops after one iteration at c = 1e8, far from the converged policy)."""
    sim = gym.make(PENDULUM_ID).unwrapped
    data = random_pendulum_episodes(sim, 300, np.random.default_rng(5))
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    probe = data.next_observations

    def run(c, **kw):
        return lspi(data, sim.state_rewards, _scaled(rbf, c, 3), gamma=0.95, ridge=1e-3 * c * c,
                    max_iter=40, **kw)  # fmt: skip

    converged = run(1.0, eps=0.0)  # 40 iterations: its policy is a fixed point
    assert converged.relative_history[-1] == 0.0
    q = converged.policy.q_values(probe)
    clear = np.sort(q, axis=1)[:, -1] - np.sort(q, axis=1)[:, -2] > 1e-9 * np.abs(q).max()
    assert clear.mean() > 0.99  # ties aside
    want = converged.policy(probe)
    for eps in (0.1, 0.01):
        results = [run(c, eps=eps) for c in SCALES]
        iterations = {r.n_iterations for r in results}
        assert len(iterations) == 1 and 1 < iterations.pop() < 40, eps
        for c, r in zip(SCALES, results, strict=True):
            assert r.stopped_by == "relative" and r.converged, c
            np.testing.assert_array_equal(r.policy(probe)[clear], want[clear], err_msg=str(c))
            np.testing.assert_allclose(r.weights * c, results[2].weights, rtol=1e-6, atol=1e-9)
    absolute = run(1e8, eps=0.1, stop="absolute")
    assert absolute.n_iterations == 1 and absolute.stopped_by == "absolute"
    assert np.mean(absolute.policy(probe) == want) < 0.9


def test_solvers_default_to_the_scale_free_rule_and_experiments_to_spec():
    from lstdmu.experiments.base import LSPI_STOP
    from lstdmu.irl import LSPISolver

    d = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=200, seed=1)
    assert LSPISolver(d, StateAction(Tabular(25), 4), gamma=0.9).stop == "relative"
    assert LSPI_STOP == "absolute"  # SPEC 2: the reproduction's numbers
    with pytest.raises(lstdmu.errors.DataError, match="stop in"):
        lspi(d, None, StateAction(Tabular(25), 4), gamma=0.9, stop="policy")


def test_linear_reward_targets_reuse_the_prepared_base_features():
    """LSPI's reward ``theta . phi`` on the state-action basis's own ``phi``: the targets come
    from the prepared data's base features (phi is evaluated only at the terminal next
    states), with the same weights, bit for bit, as a reward the loop cannot look into."""
    rng = np.random.default_rng(3)
    n = 4000
    obs = rng.uniform(-1, 1, size=(n, 2))
    term = rng.random(n) < 0.05
    data = Transitions(
        observations=obs,
        actions=rng.integers(0, 3, size=n),
        next_observations=np.clip(obs + rng.normal(0, 0.1, size=(n, 2)), -1, 1),
        terminations=term,
        truncations=np.zeros(n, dtype=bool),
    )
    phi = CountingRBF(lstdmu.features.grid(*[np.linspace(-1, 1, 4)] * 2), sigma=0.5)
    sa = StateAction(phi, 3)
    prepared = lstdmu.td.statistics.prepare(data, sa)
    reward = lstdmu.policies.rewards.LinearReward(rng.normal(size=phi.n_features), phi)
    CountingRBF.rows = 0
    fast = lspi(prepared, reward, sa, gamma=0.9, eps=1e-8, max_iter=3)
    # the alive next states (greedy actions, once) and the terminal ones (targets)
    assert CountingRBF.rows == (n - term.sum()) + term.sum()
    CountingRBF.rows = 0
    plain = lspi(prepared, lambda o: reward(o), sa, gamma=0.9, eps=1e-8, max_iter=3)
    # the next states' features are kept in the prepared data; every observation again
    assert CountingRBF.rows == n + term.sum()
    np.testing.assert_array_equal(fast.weights, plain.weights)
    assert fast.history == plain.history
