"""The exact finite-MDP tools: Bellman equations, brute force, closed-form invariants."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lstdmu import DataError, exact


@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_feature_expectations_solve_the_bellman_equation(data, draw_mdp):
    m = draw_mdp(data)
    mu = exact.feature_expectations(m.p, m.policy, m.phi, m.gamma, m.terminal)
    p_pi = np.einsum("sa,sat->st", m.probs, m.p)
    nt = ~m.terminal
    np.testing.assert_allclose(mu[m.terminal], m.phi[m.terminal], atol=1e-12)
    np.testing.assert_allclose(mu[nt], (m.phi + m.gamma * p_pi @ mu)[nt], atol=1e-10)
    # state-action form: phi(s) + gamma E[mu(s')|s, a], averaging to mu under pi
    mu_sa = exact.state_action_feature_expectations(m.p, m.policy, m.phi, m.gamma, m.terminal)
    expected = m.phi[:, None, :] + m.gamma * np.einsum("sat,tk->sak", m.p, mu)
    np.testing.assert_allclose(mu_sa[nt], expected[nt], atol=1e-10)
    np.testing.assert_allclose(
        mu_sa[m.terminal], np.repeat(m.phi[m.terminal, None], m.n_actions, 1)
    )
    np.testing.assert_allclose(np.einsum("sa,sak->sk", m.probs, mu_sa), mu, atol=1e-10)
    # values and q_values are the one-feature case
    v = exact.values(m.p, m.policy, m.phi[:, 0], m.gamma, m.terminal)
    q = exact.q_values(m.p, m.policy, m.phi[:, 0], m.gamma, m.terminal)
    np.testing.assert_allclose(v, mu[:, 0], atol=1e-12)
    np.testing.assert_allclose(q, mu_sa[:, :, 0], atol=1e-12)


def _brute_force_finite_horizon(m, horizon: int) -> np.ndarray:
    """Enumerate every path of ``horizon`` actions and apply the definition literally."""
    n_s, n_a = m.n_states, m.n_actions
    out = np.zeros_like(m.phi)
    for s0 in range(n_s):
        for path in itertools.product(range(n_a), range(n_s), repeat=horizon):
            prob, states, s = 1.0, [s0], s0
            for t in range(horizon):
                a, s2 = path[2 * t], path[2 * t + 1]
                prob *= m.probs[s, a] * m.p[s, a, s2]
                states.append(s2)
                s = s2
            if prob == 0.0:
                continue
            # T = first terminal index; count t < min(T, H) and, if T <= H, s_T once
            term_at = next((t for t, st_ in enumerate(states) if m.terminal[st_]), None)
            total = np.zeros(m.phi.shape[1])
            stop = horizon if term_at is None else min(term_at, horizon)
            for t in range(stop):
                total += m.gamma**t * m.phi[states[t]]
            if term_at is not None and term_at <= horizon:
                total += m.gamma**term_at * m.phi[states[term_at]]
            out[s0] += prob * total
    return out


@settings(max_examples=15, deadline=None)
@given(data=st.data(), horizon=st.integers(0, 3))
def test_finite_horizon_equals_brute_force(data, draw_mdp, horizon):
    m = draw_mdp(data)
    if m.n_states * m.n_actions > 9:  # keep the enumeration small
        m = type(m)(
            m.p[:3, :2, :3] / m.p[:3, :2, :3].sum(axis=2, keepdims=True),
            m.terminal[:3] if not m.terminal[:3].all() else np.array([False, True, True]),
            m.phi[:3],
            m.gamma,
            (m.policy[:3] % 2) if m.policy.ndim == 1 else _renorm(m.policy[:3, :2]),
            m.state_weights[:3],
            _renorm(m.behaviour[:3, :2]),
        )
    got = exact.feature_expectations_finite_horizon(
        m.p, m.policy, m.phi, m.gamma, horizon, m.terminal
    )
    np.testing.assert_allclose(got, _brute_force_finite_horizon(m, horizon), atol=1e-12)


def _renorm(p: np.ndarray) -> np.ndarray:
    p = p.copy()
    p[p.sum(axis=1) == 0] = 1.0
    return p / p.sum(axis=1, keepdims=True)


@settings(max_examples=30, deadline=None)
@given(data=st.data(), horizon=st.integers(0, 60))
def test_occupancy_sums_and_horizon_limit(data, draw_mdp, horizon):
    """Without terminal states and with one-hot phi, mu(s) sums to sum_t gamma^t."""
    m = draw_mdp(data)
    onehot = np.eye(m.n_states)
    g = m.gamma
    mu = exact.feature_expectations(m.p, m.policy, onehot, g, None)
    np.testing.assert_allclose(mu.sum(axis=1), 1.0 / (1.0 - g), rtol=1e-10)
    mu_h = exact.feature_expectations_finite_horizon(m.p, m.policy, onehot, g, horizon, None)
    np.testing.assert_allclose(mu_h.sum(axis=1), (1.0 - g**horizon) / (1.0 - g), rtol=1e-10)
    # with terminal states, the finite-horizon value approaches the infinite one:
    # |mu - mu_H| <= gamma^H max|mu|
    mu = exact.feature_expectations(m.p, m.policy, m.phi, g, m.terminal)
    mu_h = exact.feature_expectations_finite_horizon(m.p, m.policy, m.phi, g, horizon, m.terminal)
    assert np.abs(mu - mu_h).max() <= g**horizon * np.abs(mu).max() + 1e-12


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_value_iteration_beats_every_deterministic_policy(data, draw_mdp):
    m = draw_mdp(data)
    r = m.phi[:, 0]
    v_star, q_star, pi = exact.value_iteration(m.p, r, m.gamma, m.terminal)
    # Bellman optimality
    backup = r[:, None] + m.gamma * np.where(m.terminal[:, None], 0.0, m.p @ v_star)
    np.testing.assert_allclose(q_star, backup, atol=1e-10)
    np.testing.assert_allclose(v_star, q_star.max(axis=1), atol=1e-12)
    np.testing.assert_allclose(
        exact.values(m.p, pi, r, m.gamma, m.terminal), v_star, atol=1e-9
    )  # fmt: skip
    best = np.full(m.n_states, -np.inf)
    for table in itertools.product(range(m.n_actions), repeat=m.n_states):
        v = exact.values(m.p, np.array(table), r, m.gamma, m.terminal)
        assert np.all(v <= v_star + 1e-9)
        best = np.maximum(best, v)
    np.testing.assert_allclose(best, v_star, atol=1e-9)


def test_value_iteration_breaks_ties_to_lowest_action():
    rng = np.random.default_rng(0)
    p = rng.uniform(0.1, 1.0, size=(4, 2, 4))
    p /= p.sum(axis=2, keepdims=True)
    p = np.concatenate([p[:, 1:], p, p[:, :1]], axis=1)  # actions 0 == 2 and 1 == 3
    r = np.array([0.0, 1.0, -0.5, 0.2])
    _, q, pi = exact.value_iteration(p, r, 0.9)
    np.testing.assert_allclose(q[:, 0], q[:, 2], atol=1e-12)
    assert np.all(pi <= 1)
    np.testing.assert_array_equal(pi, np.argmax(q[:, :2], axis=1))


def test_model_transitions_weights():
    rng = np.random.default_rng(1)
    p = rng.uniform(size=(5, 3, 5)) * (rng.random((5, 3, 5)) < 0.6)
    p[p.sum(axis=2) == 0, 0] = 1.0
    p /= p.sum(axis=2, keepdims=True)
    terminal = np.array([False, True, False, False, True])
    d = rng.uniform(0.1, 1.0, size=5)
    pi = rng.uniform(size=(5, 3))
    pi /= pi.sum(axis=1, keepdims=True)
    data = exact.model_transitions(p, terminal, state_weights=d, action_probs=pi)
    expected = d[:, None, None] * pi[:, :, None] * p
    expected[terminal] = 0.0
    got = np.zeros_like(p)
    np.add.at(got, (data.observations, data.actions, data.next_observations), data.weights)
    np.testing.assert_allclose(got, expected, atol=1e-15)
    assert len(data) == np.count_nonzero(expected)  # only P > 0 from non-terminal states
    assert not terminal[data.observations].any()
    np.testing.assert_array_equal(data.terminations, terminal[data.next_observations])
    assert not data.truncations.any()
    # a deterministic table is read as a policy; default: uniform actions, unit state weights
    det = exact.model_transitions(p, terminal, action_probs=np.array([2, 0, 1, 1, 0]))
    np.testing.assert_array_equal(det.actions, np.array([2, 0, 1, 1, 0])[det.observations])
    uni = exact.model_transitions(p, terminal)
    sums = np.bincount(uni.observations, weights=uni.weights, minlength=5)
    np.testing.assert_allclose(sums, np.where(terminal, 0.0, 1.0))


def test_gridworld_exact_quantities(grid):
    """The optimal policy heads for the goal; the 20-step task and the infinite one are
    gamma^20 apart at most."""
    mu = exact.feature_expectations(grid.p, grid.pi_star, np.eye(25), 0.9, grid.terminal)
    mu_h = exact.feature_expectations_finite_horizon(
        grid.p, grid.pi_star, np.eye(25), 0.9, 20, grid.terminal
    )
    assert np.abs(mu[0] - mu_h[0]).max() <= 0.9**20 * np.abs(mu).max()
    assert 0 < np.linalg.norm(mu[0] - mu_h[0]) < 1e-3
    # V* = mu . R; from s0 the goal is 8 moves away, so V*(s0) is a bit below 0.9^8
    assert grid.v_star[0] == pytest.approx(mu[0] @ grid.rewards, abs=1e-10)
    assert 0.3 < grid.v_star[0] < 0.9**8
    assert grid.v_star[24] == 1.0
    x, y = np.arange(25) % 5, np.arange(25) // 5
    moves_up_or_right = np.isin(grid.pi_star, [0, 2])
    assert moves_up_or_right[:24].all()
    assert np.all(grid.pi_star[(x == 4) & (y < 4)] == 0)  # right column: north
    assert np.all(grid.pi_star[(y == 4) & (x < 4)] == 2)  # top row: east


_HALF = np.full((2, 1, 2), 0.5)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda: exact.feature_expectations(np.ones((2, 2)), [0, 0], np.eye(2), 0.9),
            r"P: expected shape \(S, A, S\), got \(2, 2\)",
        ),
        (
            lambda: exact.feature_expectations(np.ones((2, 1, 2)), [0, 0], np.eye(2), 0.9),
            "summing to 1",
        ),
        (
            lambda: exact.policy_probabilities(np.array([0, 3]), 2, 2),
            r"expected integer actions in \[0, 2\)",
        ),
        (
            lambda: exact.policy_probabilities(np.array([[0.5, 0.6], [1, 0]]), 2, 2),
            "summing to 1",
        ),
        (
            lambda: exact.policy_probabilities(np.zeros((2, 3)), 2, 2),
            r"expected shape \(2,\) or \(2, 2\), got \(2, 3\)",
        ),
        (
            lambda: exact.value_iteration(_HALF, np.zeros(3), 0.9),
            r"rewards: expected shape \(2,\), got \(3,\)",
        ),
        (
            lambda: exact.feature_expectations(_HALF, [0, 0], np.eye(2), 0.9, [True]),
            r"terminal: expected shape \(2,\), got \(1,\)",
        ),
    ],
)
def test_exact_validation(call, match):
    with pytest.raises(DataError, match=match):
        call()
