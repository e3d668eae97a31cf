"""LSTD, LSTD-Q and LSTD-mu against exact answers, a textbook loop and each other."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lstdmu
from lstdmu import Transitions, exact, lstd, lstd_mu, lstd_mu_q, lstd_q
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, StateAction, Tabular
from lstdmu.policies import ConstantPolicy, GreedyPolicy, TabularPolicy, UniformPolicy

GRID_ID = "lstdmu/GridWorld-v0"

EXACT_RIDGE = 1e-12
PENDULUM_CENTERS = pendulum_features()[0].centers


class StochasticTablePolicy:
    """A stochastic policy over integer states given by a table ``probs[s, a]``."""

    def __init__(self, probs: np.ndarray) -> None:
        self.table = np.asarray(probs, dtype=np.float64)
        self.n_actions = self.table.shape[1]

    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        return self.table[np.asarray(observations).reshape(-1)]

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        p = self.probabilities(observations)
        u = rng.random(len(p))[:, None]
        return np.minimum((u > np.cumsum(p, axis=1)).sum(axis=1), p.shape[1] - 1).astype(np.int64)


def as_policy(policy: np.ndarray, n_actions: int):
    """A table (S,) or (S, A) as an lstdmu policy object."""
    policy = np.asarray(policy)
    if policy.ndim == 1:
        return TabularPolicy(policy, n_actions)
    return StochasticTablePolicy(policy)


# ------------------------------------------------------------------ textbook loop
def rbf_row(s: np.ndarray, centers: np.ndarray = PENDULUM_CENTERS, sigma: float = 1.0):
    """``[1, exp(-||s - c_i||^2 / (2 sigma^2))]`` for one state, written out."""
    out = [1.0]
    for c in centers:
        d2 = sum((float(s[j]) - float(c[j])) ** 2 for j in range(len(c)))
        out.append(float(np.exp(-d2 / (2.0 * sigma**2))))
    return np.array(out)


def onehot(i: int, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[int(i)] = 1.0
    return out


def sa_row(f: np.ndarray, a: int, n_actions: int) -> np.ndarray:
    """``psi(s, a) = e_a (x) f(s)``."""
    return np.kron(onehot(a, n_actions), f)


def textbook(data, phi_row, x_row, next_row, gamma, ridge, truncation_as_terminal=False):
    """The LSTD(-mu) system one transition at a time (SPEC 2), solved densely.

    ``x_row(t)`` = psi_t, ``next_row(t)`` = psi'_t (used only when the transition
    bootstraps), ``phi_row(s)`` = reward features of one state.
    """
    a_mat, b_mat = None, None
    w = data.sample_weights
    for t in range(len(data)):
        s, s2 = data.observations[t], data.next_observations[t]
        term = bool(data.terminations[t])
        absorbing = term or (truncation_as_terminal and bool(data.truncations[t]))
        x = x_row(t)
        xn = np.zeros_like(x) if absorbing else next_row(t)
        target = np.atleast_1d(phi_row(s)).astype(float)
        if term:
            target = target + gamma * np.atleast_1d(phi_row(s2))
        if a_mat is None:
            a_mat, b_mat = np.zeros((len(x), len(x))), np.zeros((len(x), len(target)))
        a_mat += w[t] * np.outer(x, x - gamma * xn)
        b_mat += w[t] * np.outer(x, target)
    return np.linalg.solve(a_mat + ridge * np.eye(len(a_mat)), b_mat)


def random_pendulum_data(seed: int, n: int, weighted: bool) -> Transitions:
    """Random states, actions, terminations and truncations mixed."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform([-1.6, -3.0], [1.6, 3.0], size=(n, 2))
    nxt = obs + rng.normal(scale=0.3, size=(n, 2))
    flag = rng.integers(0, 4, size=n)  # 0, 1: continue; 2: terminated; 3: truncated
    return Transitions(
        observations=obs,
        actions=rng.integers(0, 3, size=n),
        next_observations=nxt,
        terminations=flag == 2,
        truncations=flag == 3,
        weights=rng.uniform(0.0, 2.0, size=n) if weighted else None,
    )


class SignPolicy:
    """Deterministic on the pendulum: push against the angle (0 if theta > 0, else 2)."""

    n_actions = 3

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(obs)[:, 0] > 0, 0, 2).astype(np.int64)


class SignStochasticPolicy:
    """Stochastic, with zero probabilities on part of the state space."""

    n_actions = 3

    def probabilities(self, obs: np.ndarray) -> np.ndarray:
        pos = np.asarray(obs)[:, 0] > 0
        return np.where(pos[:, None], [0.7, 0.3, 0.0], [0.2, 0.3, 0.5])

    def sample(self, obs, rng):  # pragma: no cover - not used by the estimators
        raise AssertionError("the estimators must use probabilities, not sample")


def rel_close(actual, desired, rtol=1e-10):
    actual, desired = np.asarray(actual), np.asarray(desired)
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=rtol * scale)


# ---------------------------------------------------------- 1. exact, random MDP
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_lstd_mu_equals_exact_on_random_mdp(data, draw_mdp):
    m = draw_mdp(data)
    d = exact.model_transitions(
        m.p, m.terminal, state_weights=m.state_weights, action_probs=m.policy
    )
    states = np.arange(m.n_states)
    est = lstd_mu(d, lambda s: m.phi[s], Tabular(m.n_states), gamma=m.gamma, ridge=EXACT_RIDGE)
    mu = exact.feature_expectations(m.p, m.policy, m.phi, m.gamma, m.terminal)
    nt = ~m.terminal
    np.testing.assert_allclose(est(states)[nt], mu[nt], rtol=0, atol=1e-8)
    # LSTD of the first feature as a reward: the exact value function
    v = lstd(d, lambda s: m.phi[s, 0], Tabular(m.n_states), gamma=m.gamma, ridge=EXACT_RIDGE)
    v_true = exact.values(m.p, m.policy, m.phi[:, 0], m.gamma, m.terminal)
    np.testing.assert_allclose(v(states)[nt], v_true[nt], rtol=0, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_lstd_mu_q_and_lstd_q_equal_exact_on_random_mdp(data, draw_mdp):
    m = draw_mdp(data)
    d = exact.model_transitions(
        m.p, m.terminal, state_weights=m.state_weights, action_probs=m.behaviour
    )
    states = np.arange(m.n_states)
    psi_sa = StateAction(Tabular(m.n_states), m.n_actions)
    pi = as_policy(m.policy, m.n_actions)
    est = lstd_mu_q(d, pi, lambda s: m.phi[s], psi_sa, gamma=m.gamma, ridge=EXACT_RIDGE)
    mu_sa = exact.state_action_feature_expectations(m.p, m.policy, m.phi, m.gamma, m.terminal)
    mu = exact.feature_expectations(m.p, m.policy, m.phi, m.gamma, m.terminal)
    nt = ~m.terminal
    np.testing.assert_allclose(est.all_actions(states)[nt], mu_sa[nt], rtol=0, atol=1e-8)
    np.testing.assert_allclose(est(states)[nt], mu[nt], rtol=0, atol=1e-8)
    q = lstd_q(d, pi, lambda s: m.phi[s, 0], psi_sa, gamma=m.gamma, ridge=EXACT_RIDGE)
    q_true = exact.q_values(m.p, m.policy, m.phi[:, 0], m.gamma, m.terminal)
    np.testing.assert_allclose(q.q_values(states)[nt], q_true[nt], rtol=0, atol=1e-8)


def _grid_policies(g):
    return {
        "expert": (g.pi_star, g.expert),
        "uniform": (np.full((25, 4), 0.25), UniformPolicy(4)),
    }


@pytest.mark.parametrize("shared", [False, True], ids=["phi-separate", "phi-is-psi"])
@pytest.mark.parametrize("kind", ["expert", "uniform"])
def test_gridworld_lstd_mu_equals_exact(grid, kind, shared):
    table, _ = _grid_policies(grid)[kind]
    d = exact.model_transitions(grid.p, grid.terminal, action_probs=table)
    psi = Tabular(25)
    est = lstd_mu(d, psi if shared else Tabular(25), psi, gamma=0.9, ridge=EXACT_RIDGE)
    mu = exact.feature_expectations(grid.p, table, np.eye(25), 0.9, grid.terminal)
    nt = ~grid.terminal
    np.testing.assert_allclose(est(np.arange(25))[nt], mu[nt], rtol=0, atol=1e-8)
    assert np.abs(mu[0]).sum() > 0.1  # not a vacuous comparison


@pytest.mark.parametrize("shared", [False, True], ids=["phi-separate", "phi-is-base"])
@pytest.mark.parametrize("kind", ["expert", "uniform"])
def test_gridworld_lstd_mu_q_and_lstd_q_equal_exact(grid, kind, shared):
    """``shared``: phi is the very object psi_sa.base (B then comes from the Gram matrix)."""
    table, policy = _grid_policies(grid)[kind]
    rng = np.random.default_rng(3)
    behaviour = rng.uniform(0.2, 1.0, size=(25, 4))
    behaviour /= behaviour.sum(axis=1, keepdims=True)
    d = exact.model_transitions(grid.p, grid.terminal, action_probs=behaviour)
    psi_sa = StateAction(Tabular(25), 4)
    phi = psi_sa.base if shared else Tabular(25)
    states = np.arange(25)
    nt = ~grid.terminal
    est = lstd_mu_q(d, policy, phi, psi_sa, gamma=0.9, ridge=EXACT_RIDGE)
    mu_sa = exact.state_action_feature_expectations(grid.p, table, np.eye(25), 0.9, grid.terminal)
    np.testing.assert_allclose(est.all_actions(states)[nt], mu_sa[nt], rtol=0, atol=1e-8)
    q = lstd_q(d, policy, grid.reward, psi_sa, gamma=0.9, ridge=EXACT_RIDGE)
    q_true = exact.q_values(grid.p, table, grid.rewards, 0.9, grid.terminal)
    np.testing.assert_allclose(q.q_values(states)[nt], q_true[nt], rtol=0, atol=1e-8)
    if kind == "expert":  # Q^pi* = Q*
        np.testing.assert_allclose(q.q_values(states)[nt], grid.q_star[nt], atol=1e-8)


# ------------------------------------------------- 3. estimators reduce to others
@pytest.fixture(scope="module")
def grid_random_data(grid):
    return lstdmu.collect(GRID_ID, "random", n_transitions=600, seed=11)


@pytest.fixture(scope="module")
def grid_expert_data(grid):
    return lstdmu.collect(GRID_ID, grid.expert, n_transitions=400, seed=5)


@pytest.mark.parametrize("truncation_as_terminal", [False, True])
def test_lstd_mu_with_reward_as_feature_equals_lstd(grid, grid_random_data, truncation_as_terminal):
    kw = dict(gamma=0.9, ridge=0.1, truncation_as_terminal=truncation_as_terminal)
    d = grid_random_data
    mu = lstd_mu(d, grid.reward, Tabular(25), **kw)
    v = lstd(d, grid.reward, Tabular(25), **kw)
    assert mu.weights.shape == (25, 1)
    np.testing.assert_allclose(mu.weights[:, 0], v.weights[:, 0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mu(np.arange(25))[:, 0], v(np.arange(25)), rtol=1e-12, atol=1e-14)
    psi_sa = StateAction(Tabular(25), 4)
    for policy in (grid.expert, UniformPolicy(4)):
        mq = lstd_mu_q(d, policy, grid.reward, psi_sa, **kw)
        q = lstd_q(d, policy, grid.reward, psi_sa, **kw)
        np.testing.assert_allclose(mq.weights[:, 0], q.weights[:, 0], rtol=1e-12, atol=1e-14)
    # and LSTD-mu with one-hot phi, dotted with the reward, is LSTD of that reward
    full = lstd_mu(d, Tabular(25), Tabular(25), **kw)
    np.testing.assert_allclose(full.weights @ grid.rewards, v.weights[:, 0], atol=1e-12)
    assert np.abs(v.weights).max() > 1e-3


def test_lstd_mu_with_reward_as_feature_equals_lstd_rbf():
    data = random_pendulum_data(0, 300, weighted=True)
    rbf = RBF(PENDULUM_CENTERS, 1.0)

    def reward(obs):
        return np.cos(obs[:, 0]) - 0.5 * obs[:, 1] ** 2

    mu = lstd_mu(data, reward, rbf, gamma=0.95, ridge=1e-3)
    v = lstd(data, reward, rbf, gamma=0.95, ridge=1e-3)
    rel_close(mu.weights[:, 0], v.weights[:, 0], 1e-12)
    psi_sa = StateAction(rbf, 3)
    for policy in (SignPolicy(), SignStochasticPolicy()):
        mq = lstd_mu_q(data, policy, reward, psi_sa, gamma=0.95, ridge=1e-3)
        q = lstd_q(data, policy, reward, psi_sa, gamma=0.95, ridge=1e-3)
        rel_close(mq.weights[:, 0], q.weights[:, 0], 1e-12)


@pytest.mark.parametrize("kind", ["expert", "uniform"])
def test_state_action_form_at_pi_equals_state_form_model_weighted(grid, kind):
    table, policy = _grid_policies(grid)[kind]
    d = exact.model_transitions(grid.p, grid.terminal, action_probs=table)
    states = np.arange(25)
    nt = ~grid.terminal
    state_form = lstd_mu(d, Tabular(25), Tabular(25), gamma=0.9, ridge=EXACT_RIDGE)
    sa_form = lstd_mu_q(
        d, policy, Tabular(25), StateAction(Tabular(25), 4), gamma=0.9, ridge=EXACT_RIDGE
    )
    np.testing.assert_allclose(sa_form(states)[nt], state_form(states)[nt], atol=1e-8)


@pytest.mark.parametrize("ridge", [0.1, 1e-3])
@pytest.mark.parametrize("truncation_as_terminal", [False, True])
def test_state_action_form_equals_state_form_tabular_deterministic_sampled(
    grid, grid_expert_data, ridge, truncation_as_terminal
):
    """Tabular psi, deterministic pi, data of pi: the state-action system is the state system
    on the visited pairs (s, pi(s)) plus a decoupled ridge-only block, for any ridge."""
    d = grid_expert_data
    cut = np.zeros(len(d), dtype=bool)
    cut[np.random.default_rng(0).choice(len(d), 30, replace=False)] = True
    d = d.replace(truncations=d.truncations | (cut & ~d.terminations))  # still pi's data
    assert np.all(d.actions == grid.pi_star[d.observations])
    assert d.terminations.sum() > 10 and d.truncations.sum() > 10
    kw = dict(gamma=0.9, ridge=ridge, truncation_as_terminal=truncation_as_terminal)
    states = np.arange(25)
    state_form = lstd_mu(d, Tabular(25), Tabular(25), **kw)
    sa_form = lstd_mu_q(d, grid.expert, Tabular(25), StateAction(Tabular(25), 4), **kw)
    np.testing.assert_allclose(sa_form(states), state_form(states), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sa_form.at_start(), state_form.at_start(), rtol=1e-10)


def test_state_action_form_equals_state_form_constant_policy_rbf():
    """Any psi, a constant policy, data of that policy: one block is the state system."""
    base = random_pendulum_data(1, 400, weighted=True)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    for action in (0, 2):
        d = base.replace(actions=np.full(len(base), action))
        for tat in (False, True):
            kw = dict(gamma=0.9, ridge=1e-2, truncation_as_terminal=tat)
            state_form = lstd_mu(d, rbf, rbf, **kw)
            sa_form = lstd_mu_q(d, ConstantPolicy(action), rbf, StateAction(rbf, 3), **kw)
            obs = base.observations[:50]
            rel_close(sa_form(obs), state_form(obs), 1e-9)


def test_state_action_form_differs_from_state_form_in_general():
    """With RBF features and a state-dependent policy the two are different estimators:
    the state form fits one value function to all actions' data, the state-action form one
    per action block. (Documents that the identity above is not a general one.)"""
    base = random_pendulum_data(2, 400, weighted=False)
    policy = SignPolicy()
    d = base.replace(actions=policy(base.observations))
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    state_form = lstd_mu(d, rbf, rbf, gamma=0.9, ridge=1e-2)
    sa_form = lstd_mu_q(d, policy, rbf, StateAction(rbf, 3), gamma=0.9, ridge=1e-2)
    diff = np.abs(sa_form(base.observations) - state_form(base.observations)).max()
    assert diff > 1e-3


# --------------------------------------------------- 4. estimators = textbook loop
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 40),
    weighted=st.booleans(),
    truncation_as_terminal=st.booleans(),
)
def test_lstd_mu_rbf_equals_textbook_loop(seed, n, weighted, truncation_as_terminal):
    data = random_pendulum_data(seed, n, weighted)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    kw = dict(gamma=0.9, ridge=0.5, truncation_as_terminal=truncation_as_terminal)
    obs, nxt = data.observations, data.next_observations
    ref = textbook(
        data, rbf_row, lambda t: rbf_row(obs[t]), lambda t: rbf_row(nxt[t]), 0.9, 0.5,
        truncation_as_terminal,
    )  # fmt: skip
    est = lstd_mu(data, rbf, rbf, **kw)
    rel_close(est.weights, ref, 1e-9)
    rel_close(est(obs), np.array([rbf_row(s) for s in obs]) @ ref, 1e-9)
    # a scalar reward through lstd is the same loop with phi = R
    reward = lambda o: np.sin(np.asarray(o)[:, 0])  # noqa: E731
    ref_v = textbook(
        data, lambda s: np.sin(s[0]), lambda t: rbf_row(obs[t]), lambda t: rbf_row(nxt[t]),
        0.9, 0.5, truncation_as_terminal,
    )  # fmt: skip
    rel_close(lstd(data, reward, rbf, **kw).weights, ref_v, 1e-9)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 40),
    weighted=st.booleans(),
    truncation_as_terminal=st.booleans(),
    kind=st.sampled_from(["deterministic", "stochastic", "greedy"]),
)
def test_lstd_mu_q_rbf_equals_textbook_loop(seed, n, weighted, truncation_as_terminal, kind):
    data = random_pendulum_data(seed, n, weighted)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    psi_sa = StateAction(rbf, 3)
    obs, nxt, act = data.observations, data.next_observations, data.actions
    if kind == "deterministic":
        policy = SignPolicy()
        next_probs = np.eye(3)[policy(nxt)]
    elif kind == "stochastic":
        policy = SignStochasticPolicy()
        next_probs = policy.probabilities(nxt)
    else:
        w = np.random.default_rng(seed).normal(size=30)
        policy = GreedyPolicy(w, psi_sa)
        q = np.array([[w[a * 10 : (a + 1) * 10] @ rbf_row(s) for a in range(3)] for s in nxt])
        next_probs = np.eye(3)[q.argmax(axis=1)]

    def next_row(t):
        return sum(next_probs[t, b] * sa_row(rbf_row(nxt[t]), b, 3) for b in range(3))

    ref = textbook(
        data, rbf_row, lambda t: sa_row(rbf_row(obs[t]), act[t], 3), next_row, 0.9, 0.5,
        truncation_as_terminal,
    )  # fmt: skip
    est = lstd_mu_q(
        data, policy, rbf, psi_sa, gamma=0.9, ridge=0.5,
        truncation_as_terminal=truncation_as_terminal,
    )  # fmt: skip
    rel_close(est.weights, ref, 1e-9)
    # evaluation at (s, a) and at pi(s)
    probs_obs = np.eye(3)[policy(obs)] if kind != "stochastic" else policy.probabilities(obs)
    at_pi = np.array(
        [sum(probs_obs[t, b] * sa_row(rbf_row(obs[t]), b, 3) for b in range(3)) for t in range(n)]
    )
    rel_close(est(obs), at_pi @ ref, 1e-9)
    at_a = np.array([sa_row(rbf_row(obs[t]), act[t], 3) for t in range(n)])
    rel_close(est(obs, act), at_a @ ref, 1e-9)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 60),
    weighted=st.booleans(),
    truncation_as_terminal=st.booleans(),
    stochastic=st.booleans(),
)
def test_tabular_estimators_equal_textbook_loop(
    seed, n, weighted, truncation_as_terminal, stochastic
):

    rng = np.random.default_rng(seed)
    n_s, n_a = 7, 3
    flag = rng.integers(0, 4, size=n)
    data = Transitions(
        observations=rng.integers(0, n_s, size=n),
        actions=rng.integers(0, n_a, size=n),
        next_observations=rng.integers(0, n_s, size=n),
        terminations=flag == 2,
        truncations=flag == 3,
        weights=rng.uniform(0, 3, size=n) if weighted else None,
    )
    phi_table = rng.uniform(-1, 1, size=(n_s, 2))
    if stochastic:
        table = rng.uniform(size=(n_s, n_a)) * (rng.random((n_s, n_a)) < 0.7)
        table[table.sum(axis=1) == 0, 0] = 1.0
        table /= table.sum(axis=1, keepdims=True)
        policy = StochasticTablePolicy(table)
    else:
        table = np.eye(n_a)[rng.integers(0, n_a, size=n_s)]
        policy = TabularPolicy(table.argmax(axis=1), n_a)
    obs, nxt, act = data.observations, data.next_observations, data.actions
    kw = dict(gamma=0.8, ridge=0.3, truncation_as_terminal=truncation_as_terminal)
    ref = textbook(
        data, lambda s: phi_table[s], lambda t: onehot(obs[t], n_s), lambda t: onehot(nxt[t], n_s),
        0.8, 0.3, truncation_as_terminal,
    )  # fmt: skip
    rel_close(lstd_mu(data, lambda s: phi_table[s], Tabular(n_s), **kw).weights, ref, 1e-10)
    ref_q = textbook(
        data, lambda s: phi_table[s], lambda t: sa_row(onehot(obs[t], n_s), act[t], n_a),
        lambda t: sum(table[nxt[t], b] * sa_row(onehot(nxt[t], n_s), b, n_a) for b in range(n_a)),
        0.8, 0.3, truncation_as_terminal,
    )  # fmt: skip
    est = lstd_mu_q(data, policy, lambda s: phi_table[s], StateAction(Tabular(n_s), n_a), **kw)
    rel_close(est.weights, ref_q, 1e-10)


def test_weights_equal_duplicated_transitions():
    """Integer weight k counts a transition k times."""
    data = random_pendulum_data(4, 50, weighted=False)
    k = np.random.default_rng(0).integers(0, 4, size=50)
    weighted = data.replace(weights=k.astype(float))
    repeated = data[np.repeat(np.arange(50), k)]
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    a = lstd_mu(weighted, rbf, rbf, gamma=0.9, ridge=0.1)
    b = lstd_mu(repeated, rbf, rbf, gamma=0.9, ridge=0.1)
    rel_close(a.weights, b.weights, 1e-10)
    psi_sa = StateAction(rbf, 3)
    a = lstd_mu_q(weighted, SignStochasticPolicy(), rbf, psi_sa, gamma=0.9, ridge=0.1)
    b = lstd_mu_q(repeated, SignStochasticPolicy(), rbf, psi_sa, gamma=0.9, ridge=0.1)
    rel_close(a.weights, b.weights, 1e-10)


def test_greedy_fast_path_equals_plain_callable():
    """LSTD-Q with a GreedyPolicy (cached next features) equals the same actions as a callable."""
    data = random_pendulum_data(5, 200, weighted=True)
    psi_sa = StateAction(RBF(PENDULUM_CENTERS, 1.0), 3)
    greedy = GreedyPolicy(np.random.default_rng(1).normal(size=30), psi_sa)
    prepared = lstdmu.prepare(data, psi_sa)
    reward = lambda o: -np.abs(o[:, 0])  # noqa: E731
    a = lstd_q(prepared, greedy, reward, psi_sa, gamma=0.95, ridge=1e-3)
    b = lstd_q(data, lambda o: greedy(o), reward, psi_sa, gamma=0.95, ridge=1e-3)
    rel_close(a.weights, b.weights, 1e-10)


# -------------------------------------------------------------- chunked = in memory
def test_chunked_equals_in_memory(grid_random_data):
    data = random_pendulum_data(6, 257, weighted=True)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    psi_sa = StateAction(rbf, 3)
    policy = SignStochasticPolicy()
    reward = lambda o: np.cos(o[:, 0])  # noqa: E731
    chunks = [data[:100], data[100:101], data[101:257]]
    cases = [
        lambda src: lstd_mu(src, rbf, rbf, gamma=0.9, ridge=1e-3).weights,
        lambda src: lstd(src, reward, rbf, gamma=0.9, ridge=1e-3).weights,
        lambda src: lstd_mu_q(src, policy, rbf, psi_sa, gamma=0.9, ridge=1e-3).weights,
        lambda src: lstd_q(src, SignPolicy(), reward, psi_sa, gamma=0.9, ridge=1e-3).weights,
        lambda src: (
            lstd_mu(src, rbf, rbf, gamma=0.9, ridge=1e-3, truncation_as_terminal=True).weights
        ),
    ]
    for fn in cases:
        whole = fn(data)
        rel_close(fn(iter(chunks)), whole, 1e-10)
        rel_close(fn(data.iter_chunks(16)), whole, 1e-10)
        rel_close(fn(chunks), whole, 1e-10)
    # tabular, with episode starts spread over chunks: same mu_hat(s0) from the data's starts
    g = grid_random_data
    whole = lstd_mu(g, Tabular(25), Tabular(25), gamma=0.9, ridge=0.1)
    chunked = lstd_mu(g.iter_chunks(37), Tabular(25), Tabular(25), gamma=0.9, ridge=0.1)
    rel_close(chunked.weights, whole.weights, 1e-10)
    np.testing.assert_array_equal(chunked.start_observations, whole.start_observations)
    rel_close(chunked.at_start(), whole.at_start(), 1e-10)
    assert chunked.n_transitions == whole.n_transitions == len(g)


# ------------------------------------------------------------ inputs not modified
def _snapshot(data: Transitions) -> dict:
    return {
        k: None if getattr(data, k) is None else getattr(data, k).copy()
        for k in ("observations", "actions", "next_observations", "terminations",
                  "truncations", "episode_starts", "rewards", "weights")
    }  # fmt: skip


def _assert_unchanged(data: Transitions, snap: dict) -> None:
    for k, v in snap.items():
        got = getattr(data, k)
        if v is None:
            assert got is None, k
        else:
            assert got.dtype == v.dtype, k
            np.testing.assert_array_equal(got, v, err_msg=k)


def test_estimators_do_not_modify_inputs():
    data = random_pendulum_data(7, 120, weighted=True)
    data = data.replace(rewards=np.random.default_rng(0).normal(size=120))
    snap = _snapshot(data)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    centers, sigma = rbf.centers.copy(), rbf.sigma.copy()
    psi_sa = StateAction(rbf, 3)
    w = np.random.default_rng(1).normal(size=30)
    greedy = GreedyPolicy(w, psi_sa)
    starts = data.observations[:5].copy()
    starts_copy = starts.copy()
    lstd_mu(data, rbf, rbf, gamma=0.9).at_start(starts)
    lstd(data, None, rbf, gamma=0.9).at_start(starts)
    lstd_mu_q(data, SignStochasticPolicy(), rbf, psi_sa, gamma=0.9).at_start(starts)
    lstd_q(data, greedy, None, psi_sa, gamma=0.9).q_values(starts)
    lstd_q(lstdmu.prepare(data, psi_sa), greedy, None, psi_sa, gamma=0.9)
    lstdmu.lspi(data, None, psi_sa, gamma=0.9, max_iter=3)
    lstdmu.lspi(next(data.iter_chunks(50)), None, psi_sa, gamma=0.9, max_iter=2)
    _assert_unchanged(data, snap)
    np.testing.assert_array_equal(w, greedy.weights)
    np.testing.assert_array_equal(starts, starts_copy)
    np.testing.assert_array_equal(rbf.centers, centers)
    np.testing.assert_array_equal(rbf.sigma, sigma)


def test_tabular_estimators_do_not_modify_inputs(grid, grid_random_data):
    data = grid_random_data
    snap = _snapshot(data)
    table = grid.pi_star.copy()
    policy = TabularPolicy(table, 4)
    lstd_mu(data, Tabular(25), Tabular(25), gamma=0.9)
    lstd_mu_q(data, policy, Tabular(25), StateAction(Tabular(25), 4), gamma=0.9)
    lstdmu.lspi(data, grid.reward, StateAction(Tabular(25), 4), gamma=0.9)
    _assert_unchanged(data, snap)
    np.testing.assert_array_equal(policy.table, table)


# ------------------------------------------- 2. sampled expert data: convergence
@pytest.fixture(scope="module")
def expert_runs(grid):
    """10 seeds x 10000 expert transitions; shorter data sets are prefixes (same seed).

    Episodes of the batched simulator with the registration's 20-step time limit (the
    same process as ``lstdmu.collect`` on the Gymnasium env, in lock-step: seconds less).
    """
    runs = [
        lstdmu.simulate(grid.env, grid.expert, n_episodes=1500, horizon=20, seed=s)
        for s in range(10)
    ]
    assert all(len(d) > 10_000 for d in runs)
    return [d[:10_000] for d in runs]


def test_lstd_mu_from_expert_episodes_converges_to_exact(grid, expert_runs):
    mu_true = exact.feature_expectations(grid.p, grid.pi_star, np.eye(25), 0.9, grid.terminal)[0]
    errors = {}
    for n in (100, 1000, 10_000):
        errs = [
            np.linalg.norm(
                lstd_mu(d[:n], Tabular(25), Tabular(25), gamma=0.9, ridge=1e-3).at_start() - mu_true
            )
            for d in expert_runs
        ]
        errors[n] = float(np.mean(errs))
    print(f"\nLSTD-mu mean error over 10 seeds vs n: {errors}")
    assert errors[100] > errors[1000] > errors[10_000]
    assert errors[10_000] < 0.05
    assert errors[100] / errors[10_000] > 5  # about 1/sqrt(n): a factor 10 expected
    # every run starts in s0 and the expert reaches the goal: the estimate is a real one
    assert all(np.all(d.start_observations == 0) for d in expert_runs)
    assert all(d.terminations.sum() > 900 for d in expert_runs)


# ------------------------------------------------------- linearity and statistics
@settings(max_examples=20, deadline=None)
@given(theta=st.lists(st.floats(-1, 1), min_size=10, max_size=10), seed=st.integers(0, 1000))
def test_lstd_of_a_linear_reward_is_lstd_mu_dotted_with_theta(theta, seed):
    """LSTD is linear in the reward: V_theta = Xi theta (the identity the IRL loop uses)."""
    data = random_pendulum_data(seed, 80, weighted=True)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    theta = np.array(theta)
    reward = lstdmu.LinearReward(theta, rbf)
    np.testing.assert_allclose(reward(data.observations), rbf(data.observations) @ theta)
    mu = lstd_mu(data, rbf, rbf, gamma=0.9, ridge=0.1)
    v = lstd(data, reward, rbf, gamma=0.9, ridge=0.1)
    rel_close(v.weights[:, 0], mu.weights @ theta, 1e-10)
    psi_sa = StateAction(rbf, 3)
    mq = lstd_mu_q(data, SignStochasticPolicy(), rbf, psi_sa, gamma=0.9, ridge=0.1)
    q = lstd_q(data, SignStochasticPolicy(), reward, psi_sa, gamma=0.9, ridge=0.1)
    rel_close(q.weights[:, 0], mq.weights @ theta, 1e-10)


def test_lstd_statistics_add_up_over_pieces():
    data = random_pendulum_data(8, 300, weighted=True)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    psi_sa = StateAction(rbf, 3)
    pieces = [data[:120], data[120:121], data[121:]]
    for psi, policy in ((rbf, None), (psi_sa, SignStochasticPolicy())):
        whole = lstdmu.td.statistics.lstd_statistics(data, rbf, psi, gamma=0.9, policy=policy)
        parts = [
            lstdmu.td.statistics.lstd_statistics(p, rbf, psi, gamma=0.9, policy=policy)
            for p in pieces
        ]
        total = lstdmu.td.statistics.LSTDStatistics.total(parts)
        rel_close(total.a, whole.a, 1e-12)
        rel_close(total.b, whole.b, 1e-12)
        rel_close((parts[0] + parts[1] + parts[2]).a, whole.a, 1e-12)
        assert total.n == whole.n == 300
        xi, _ = whole.solve(0.1)
        if policy is None:
            rel_close(xi, lstd_mu(data, rbf, rbf, gamma=0.9, ridge=0.1).weights, 1e-12)
        else:
            est = lstd_mu_q(data, policy, rbf, psi_sa, gamma=0.9, ridge=0.1)
            rel_close(xi, est.weights, 1e-12)
        no_b = lstdmu.td.statistics.lstd_statistics(
            data, rbf, psi, gamma=0.9, policy=policy, with_b=False
        )
        rel_close(no_b.a, whole.a, 1e-12)
        assert no_b.b.shape == (whole.a.shape[0], 0)


# ---------------------------------------------------- large batches = dense algebra
def _dense_reference(data, x, xn, phi_s, phi_next, gamma, ridge, tat=False):
    """``A``, ``B`` by dense matrix algebra over all rows at once (SPEC 2)."""
    w = data.sample_weights
    absorbing = data.terminations | (data.truncations if tat else False)
    xn = np.where(absorbing[:, None], 0.0, xn)
    target = phi_s + gamma * data.terminations[:, None] * phi_next
    a = (x * w[:, None]).T @ (x - gamma * xn) + ridge * np.eye(x.shape[1])
    b = (x * w[:, None]).T @ target
    return np.linalg.solve(a, b)


@pytest.mark.parametrize("weighted", [False, True])
def test_large_batch_equals_dense_algebra(weighted, monkeypatch):
    """Past the size at which in-memory batches are cut into row blocks (twice the block).

    The block is ``max(_BLOCK_ROWS, 8 q^2)`` rows; a smaller ``_BLOCK_ROWS`` crosses the
    same boundary with fewer rows (the ``8 q^2 = 7200`` of the 30 state-action features
    then sets the LSTD-mu-Q block).
    """
    from lstdmu.td import statistics

    monkeypatch.setattr(statistics, "_BLOCK_ROWS", 1024)
    n = 16_000
    data = random_pendulum_data(9, n, weighted)
    rbf = RBF(PENDULUM_CENTERS, 1.0)
    psi_sa = StateAction(rbf, 3)
    for psi, n_blocks in ((rbf, 16), (psi_sa, 3)):  # more than one block, the last one shorter
        blocks = [len(b) for b in statistics.row_blocks(data, psi)]
        assert len(blocks) == n_blocks and sum(blocks) == n and blocks[-1] < blocks[0]
    f, fn = rbf(data.observations), rbf(data.next_observations)
    for tat in (False, True):
        kw = dict(gamma=0.9, ridge=1e-3, truncation_as_terminal=tat)
        ref = _dense_reference(data, f, fn, f, fn, 0.9, 1e-3, tat)
        est = lstd_mu(data, rbf, rbf, **kw)
        rel_close(est.weights, ref, 1e-9)
        policy = SignStochasticPolicy()
        x = psi_sa(data.observations, data.actions)
        p = policy.probabilities(data.next_observations)
        xn = sum(p[:, [b]] * psi_sa(data.next_observations, np.full(n, b)) for b in range(3))
        ref_q = _dense_reference(data, x, xn, f, fn, 0.9, 1e-3, tat)
        rel_close(lstd_mu_q(data, policy, rbf, psi_sa, **kw).weights, ref_q, 1e-9)
    # the default start sample is every episode start, across the blocks
    np.testing.assert_array_equal(est.start_observations, data.start_observations)
    assert est.n_transitions == n


def test_large_tabular_batch_equals_dense_algebra(grid):
    n = 40_000
    rng = np.random.default_rng(0)
    s = rng.integers(0, 24, size=n)
    a = rng.integers(0, 4, size=n)
    s2, _, term = grid.env.step_batch(s, a, rng)
    data = Transitions(
        observations=s,
        actions=a,
        next_observations=s2,
        terminations=term,
        truncations=rng.random(n) < 0.05,
        weights=rng.uniform(0, 1, size=n),
    )
    eye = np.eye(25)
    ref = _dense_reference(data, eye[s], eye[s2], eye[s], eye[s2], 0.9, 1e-6)
    rel_close(lstd_mu(data, Tabular(25), Tabular(25), gamma=0.9, ridge=1e-6).weights, ref, 1e-9)
    psi_sa = StateAction(Tabular(25), 4)
    sa_eye = np.eye(100)
    x = sa_eye[a * 25 + s]
    xn = sa_eye[grid.pi_star[s2] * 25 + s2]
    ref_q = _dense_reference(data, x, xn, grid.rewards[s][:, None], grid.rewards[s2][:, None],
                             0.9, 1e-6)  # fmt: skip
    q = lstd_q(data, grid.expert, grid.reward, psi_sa, gamma=0.9, ridge=1e-6)
    rel_close(q.weights, ref_q, 1e-9)
