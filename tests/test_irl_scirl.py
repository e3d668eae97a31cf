"""SCIRL: its LSTD-mu and Monte-Carlo mu_E, the structured classifier, and its guarantee."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lstdmu import Transitions, exact, lstd_mu_q
from lstdmu.errors import DataError
from lstdmu.features import StateAction, Tabular
from lstdmu.irl import ALGORITHMS, SCIRL, Algorithm, LSPISolver, ValueIterationSolver
from lstdmu.irl.scirl import (
    expert_sa_feature_expectations,
    montecarlo_sa_feature_expectations,
    recorded_next_actions,
    scirl_features,
    solve_self_loop,
    structured_margin,
)
from lstdmu.policies import TabularPolicy, greedy_actions
from lstdmu.policies.rewards import LinearReward


def episodes(p, terminal, table, n_episodes, horizon, rng, start=0):
    """Whole episodes of a tabular policy, ended at a terminal state or cut at ``horizon``."""
    rows = []
    for _ in range(n_episodes):
        s = start
        for t in range(horizon):
            a = int(table[s])
            s2 = int(rng.choice(p.shape[0], p=p[s, a]))
            done = bool(terminal[s2])
            rows.append((s, a, s2, done, (t == horizon - 1) and not done))
            s = s2
            if done:
                break
    s, a, s2, term, trunc = (np.array(c) for c in zip(*rows, strict=True))
    return Transitions(
        observations=s, actions=a, next_observations=s2, terminations=term, truncations=trunc
    )


def _phi(n):
    return Tabular(n), StateAction(Tabular(n), 4)


def self_loop(p, terminal):
    """The model whose terminal states repeat forever (and no state ends the episode)."""
    p = p.copy()
    idx = np.flatnonzero(terminal)
    p[idx] = 0.0
    p[idx, :, idx] = 1.0
    return p, np.zeros(len(terminal), dtype=bool)


def convention(p, terminal, name):
    """``(P, terminal)`` of the MDP in which terminal convention ``name`` is exact."""
    return self_loop(p, terminal) if name == "self_loop" else (p, terminal)


def test_registered_and_satisfies_the_contract(grid):
    phi, sa = _phi(25)
    est = SCIRL(phi, psi_sa=sa, gamma=0.9, solver=None)
    assert ALGORITHMS["scirl"] is SCIRL
    assert isinstance(est, Algorithm)
    assert est.__dict__.keys() >= {"phi", "psi_sa", "gamma", "solver"}  # stored, no work


def test_recorded_next_actions_equal_lstd_mu_q_with_the_expert(grid):
    """Deterministic expert, consecutive episodes: the recorded next action is pi_E(s'),
    so the system equals state-action LSTD-mu with the expert as target policy."""
    rng = np.random.default_rng(0)
    data = episodes(grid.p, grid.terminal, grid.pi_star, 30, 8, rng)
    assert data.truncations.any() and data.terminations.any()
    phi, sa = _phi(25)
    nxt, missing = recorded_next_actions(data, truncation_as_terminal=True)
    assert not missing.any()
    alive = ~(data.terminations | data.truncations)
    np.testing.assert_array_equal(nxt[alive], grid.pi_star[data.next_observations[alive]])
    got = expert_sa_feature_expectations(data, nxt, phi, sa, gamma=0.9, ridge=0.1, absorbing=~alive)
    want = lstd_mu_q(data, grid.expert, phi, sa, gamma=0.9, ridge=0.1, truncation_as_terminal=True)
    np.testing.assert_allclose(got.weights, want.weights, rtol=0, atol=1e-12)


@pytest.mark.parametrize("terminal", ["absorbing", "self_loop"])
def test_lstd_mu_on_model_weighted_expert_data_is_exact(grid, terminal):
    """Every (s, pi_E(s), s') weighted by P: mu_E(s, pi_E(s)) is exact (ridge -> 0), the
    terminal state counted once or repeated forever (the exact mu of the self-loop MDP)."""
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    phi, sa = _phi(25)
    nxt = grid.pi_star[data.next_observations]
    est = expert_sa_feature_expectations(
        data, nxt, phi, sa, gamma=0.9, ridge=1e-10, terminal=terminal
    )
    p, term = convention(grid.p, grid.terminal, terminal)
    want = exact.state_action_feature_expectations(p, grid.pi_star, np.eye(25), 0.9, term)
    s = np.flatnonzero(~grid.terminal)
    got = est(s, grid.pi_star[s])
    np.testing.assert_allclose(got, want[s, grid.pi_star[s]], rtol=0, atol=1e-7)
    # the expert as target policy instead of recorded next actions: the same system
    by_policy = expert_sa_feature_expectations(
        data, None, phi, sa, gamma=0.9, ridge=1e-10, terminal=terminal, policy=grid.expert
    )
    np.testing.assert_allclose(by_policy.weights, est.weights, rtol=0, atol=1e-10)
    if terminal == "absorbing":
        ref = lstd_mu_q(data, grid.expert, phi, sa, gamma=0.9, ridge=1e-10)
        np.testing.assert_allclose(by_policy.weights, ref.weights, rtol=0, atol=1e-10)


@pytest.mark.parametrize("terminal", ["absorbing", "self_loop"])
def test_montecarlo_mu_equals_a_plain_loop(grid, terminal):
    rng = np.random.default_rng(1)
    data = episodes(grid.p, grid.terminal, grid.pi_star, 12, 10, rng)
    phi = np.eye(25)
    forever = terminal == "self_loop"
    got = montecarlo_sa_feature_expectations(data, Tabular(25), gamma=0.9, terminal=terminal)
    want = np.zeros_like(got)
    ends = np.flatnonzero(data.terminations | data.truncations)
    for t in range(len(data)):
        end = ends[ends >= t][0]
        for k in range(t, end + 1):
            want[t] += 0.9 ** (k - t) * phi[data.observations[k]]
        if data.terminations[end]:
            stays = range(end + 1, end + 2000) if forever else [end + 1]
            for k in stays:  # the terminal state, once or (to 1e-90) forever
                want[t] += 0.9 ** (k - t) * phi[data.next_observations[end]]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def _margin_loop(mus, actions, weights, l2, n_iter, step):
    """SCIRL's classifier written sample by sample, action by action."""
    n, n_a, p = mus.shape
    w = weights / weights.sum()
    theta = np.zeros(p)
    best, best_norm = theta.copy(), np.inf
    for t in range(n_iter):
        g = l2 * theta
        for i in range(n):
            scores = [theta @ mus[i, a] + (a != actions[i]) for a in range(n_a)]
            top = max(scores)
            a_star = min(a for a in range(n_a) if scores[a] >= top - 1e-9 * max(1, abs(top)))
            g = g + w[i] * (mus[i, a_star] - mus[i, actions[i]])
        norm = np.sqrt(sum(x * x for x in g))
        if norm < best_norm:
            best, best_norm = theta.copy(), norm
        if norm == 0:
            break
        theta = theta - step / (t + 1) * g / norm
    return best


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 0.5))
def test_structured_margin_equals_a_plain_loop(seed, l2):
    rng = np.random.default_rng(seed)
    n, n_a, p = rng.integers(1, 12), rng.integers(2, 5), rng.integers(1, 6)
    mus = rng.normal(size=(n, n_a, p))
    actions = rng.integers(n_a, size=n)
    weights = rng.uniform(0.1, 2.0, n)
    got = structured_margin(mus, actions, weights, l2=l2, n_iter=15)
    want = _margin_loop(mus, actions, weights, l2, 15, 3.0)
    np.testing.assert_allclose(got.theta, want, rtol=1e-12, atol=1e-12)
    assert got.gradient_norms[got.best_iteration] == got.gradient_norms.min()


def test_heuristic_features():
    mu = np.array([[1.0, 2.0], [3.0, 4.0]])
    out = scirl_features(mu, np.array([1, 0]), 3, gamma=0.5)
    np.testing.assert_array_equal(out[0], [[0.5, 1.0], [1.0, 2.0], [0.5, 1.0]])
    np.testing.assert_array_equal(out[1], [[3.0, 4.0], [1.5, 2.0], [1.5, 2.0]])


def _vi(grid):
    return ValueIterationSolver(grid.p, grid.terminal, np.eye(25), gamma=0.9)


@pytest.mark.parametrize("terminal", ["absorbing", "self_loop"])
def test_exact_mu_gives_a_reward_for_which_the_expert_is_optimal(grid, terminal):
    """SCIRL's guarantee: with the exact mu_E and a classifier whose rule is the expert's,
    pi_E is greedy in its own Q for R_theta, hence optimal; value iteration returns it.
    In either terminal convention, mu_E and the solve being in the same MDP."""
    p, term = convention(grid.p, grid.terminal, terminal)
    mu_all = exact.state_action_feature_expectations(p, grid.pi_star, np.eye(25), 0.9, term)
    data = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    phi, sa = _phi(25)
    model = SCIRL(
        phi,
        psi_sa=sa,
        gamma=0.9,
        solver=_vi(grid),
        mu=lambda s: mu_all[s],
        n_iter=400,
        terminal=terminal,
    ).fit(data)
    assert model.training_error_ == 0.0
    r = model.reward_(np.arange(25))
    v_star, _, _ = exact.value_iteration(p, r, 0.9, term)
    v_e = exact.values(p, grid.pi_star, r, 0.9, term)
    np.testing.assert_allclose(v_e, v_star, rtol=0, atol=1e-9)
    nt = ~grid.terminal
    np.testing.assert_array_equal(model.policy_(np.arange(25))[nt], grid.pi_star[nt])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.data())
def test_guarantee_on_random_mdps(draw_mdp, data):
    """For every finite MDP (tabular reward features, the expert optimal for a random
    reward): exact mu_E and a classifier rule equal to pi_E (the premise) => pi_E is
    optimal for the learnt R_theta."""
    mdp = draw_mdp(data, deterministic=True)
    terminal = data.draw(st.sampled_from(["absorbing", "self_loop"]), label="terminal")
    n_s, n_a = mdp.n_states, mdp.n_actions
    nt = ~mdp.terminal
    phi = np.eye(n_s)
    p, term = convention(mdp.p, mdp.terminal, terminal)
    r_true = data.draw(hnp.arrays(np.float64, n_s, elements=st.floats(-1, 1)), label="reward")
    _, _, pi_e = exact.value_iteration(p, r_true, mdp.gamma, term)
    mu_all = exact.state_action_feature_expectations(p, pi_e, phi, mdp.gamma, term)
    batch = exact.model_transitions(
        mdp.p, mdp.terminal, state_weights=mdp.state_weights, action_probs=pi_e
    )
    model = SCIRL(
        Tabular(n_s),
        psi_sa=StateAction(Tabular(n_s), n_a),
        gamma=mdp.gamma,
        solver=ValueIterationSolver(mdp.p, mdp.terminal, phi, gamma=mdp.gamma),
        mu=lambda s: mu_all[s],
        n_iter=200,
        terminal=terminal,
    ).fit(batch)
    q = mu_all @ model.theta_
    gaps = np.sort(q[nt], axis=1)
    assume(np.all(greedy_actions(q)[nt] == pi_e[nt]) and np.all(gaps[:, -1] - gaps[:, -2] > 1e-6))
    r = model.reward_(np.arange(n_s))
    v_star, _, _ = exact.value_iteration(p, r, mdp.gamma, term)
    v_e = exact.values(p, pi_e, r, mdp.gamma, term)
    np.testing.assert_allclose(v_e, v_star, rtol=0, atol=1e-8 * max(1.0, np.abs(v_star).max()))
    np.testing.assert_array_equal(model.policy_(np.arange(n_s))[nt], pi_e[nt])


@pytest.mark.parametrize("mu", ["lstd", "montecarlo"])
def test_heuristic_from_expert_episodes_reaches_the_goal(grid, mu):
    """The batch setting on the GridWorld as it is (entering the goal ends the episode):
    100 expert episodes of 20 steps, LSTD-mu (ridge 0.1) or Monte-Carlo mu_E, the
    heuristic. The heuristic's reward is positive along the expert's path; with the goal a
    rewarding self-loop (the default) the policy is the expert's (99% of V*(s0) under the
    true reward), where the goal counts once and ends the episode (SPEC's convention
    inside SCIRL) its optimal policy avoids the goal (about 20% of V*)."""
    data = episodes(grid.p, grid.terminal, grid.pi_star, 100, 20, np.random.default_rng(3))
    phi, sa = _phi(25)

    def value(terminal):
        model = SCIRL(
            phi,
            psi_sa=sa,
            gamma=0.9,
            solver=_vi(grid),
            mu=mu,
            missing_next="absorbing",
            terminal=terminal,
        ).fit(data)
        assert model.training_error_ == 0.0
        assert model.reward_(data.observations).min() > 0  # positive along the path
        return exact.values(grid.p, model.policy_(np.arange(25)), grid.rewards, 0.9, grid.terminal)

    assert value("self_loop")[0] >= 0.99 * grid.v_star[0]
    assert value("absorbing")[0] < 0.5 * grid.v_star[0]


def test_lspi_solver_from_a_batch_reaches_the_goal(grid):
    """SCIRL's reward solved by LSPI on expert and uniformly random transitions of the
    GridWorld (the ``lstdmu learn --other random`` setting): the self-loop solve reaches
    the expert's value."""
    rng = np.random.default_rng(7)
    expert = episodes(grid.p, grid.terminal, grid.pi_star, 50, 20, rng)
    rand = exact.model_transitions(grid.p, grid.terminal)  # every (s, a, s'), weighted
    phi, sa = _phi(25)
    from lstdmu import concatenate

    solver = LSPISolver(
        concatenate([expert, rand]), sa, gamma=0.9, ridge=0.1, eps=1e-6, max_iter=50
    )

    def value(terminal):
        model = SCIRL(
            phi, psi_sa=sa, gamma=0.9, solver=solver, missing_next="absorbing", terminal=terminal
        ).fit(expert)
        return exact.values(grid.p, model.policy_(np.arange(25)), grid.rewards, 0.9, grid.terminal)

    assert value("self_loop")[0] >= 0.98 * grid.v_star[0]
    assert value("absorbing")[0] < 0.5 * grid.v_star[0]


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_self_loop_lspi_is_value_iteration_on_the_self_loop_mdp(draw_mdp, data):
    """On model-weighted data with tabular features, the self-loop solve by LSPI is policy
    iteration in the MDP whose terminal states repeat forever: its policy's value there
    is V* (compared by value, ties between actions allowed)."""
    mdp = draw_mdp(data)
    n_s, n_a = mdp.n_states, mdp.n_actions
    theta = data.draw(hnp.arrays(np.float64, n_s, elements=st.floats(-1, 1)), label="theta")
    reward = LinearReward(theta, Tabular(n_s))
    batch = exact.model_transitions(mdp.p, mdp.terminal, action_probs=mdp.behaviour)
    sa = StateAction(Tabular(n_s), n_a)
    solver = LSPISolver(batch, sa, gamma=mdp.gamma, ridge=1e-10, eps=1e-10, max_iter=100)
    p, term = self_loop(mdp.p, mdp.terminal)
    v_star, _, _ = exact.value_iteration(p, theta, mdp.gamma, term)
    pi = solve_self_loop(solver, reward)(np.arange(n_s))
    v = exact.values(p, pi, theta, mdp.gamma, term)
    nt = ~mdp.terminal  # a terminal state's action does not matter
    np.testing.assert_allclose(v[nt], v_star[nt], rtol=0, atol=1e-6 * max(1, abs(v_star).max()))
    vi = solve_self_loop(
        ValueIterationSolver(mdp.p, mdp.terminal, np.eye(n_s), gamma=mdp.gamma), reward
    )
    v_vi = exact.values(p, vi(np.arange(n_s)), theta, mdp.gamma, term)
    np.testing.assert_allclose(v_vi, v_star, rtol=0, atol=1e-8 * max(1, abs(v_star).max()))


def test_episode_ends_without_next_action(grid):
    rng = np.random.default_rng(4)
    data = episodes(grid.p, grid.terminal, grid.pi_star, 20, 5, rng)
    n_cut = int(data.truncations.sum())
    assert n_cut > 0
    phi, sa = _phi(25)
    make = lambda **kw: SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), **kw)  # noqa: E731
    with pytest.raises(DataError, match=r"expected a next action.*got \d+ without one"):
        make().fit(data)
    dropped = make(missing_next="drop").fit(data)
    assert dropped.n_missing_next_ == n_cut
    assert dropped.mu_estimate_.n_transitions == len(data) - n_cut
    assert dropped.mu_expert_.shape == (len(data), 4, 25)  # every sample still classified
    absorbing = make(missing_next="absorbing").fit(data)
    assert absorbing.mu_estimate_.n_transitions == len(data)
    # the expert policy gives every next action: nothing missing
    assert make().fit(data, expert_policy=grid.expert).n_missing_next_ == 0


def test_bad_inputs(grid):
    rng = np.random.default_rng(5)
    data = episodes(grid.p, grid.terminal, grid.pi_star, 10, 30, rng)
    phi, sa = _phi(25)
    shuffled = data[rng.permutation(len(data))].replace(
        episode_starts=np.zeros(len(data), dtype=bool)
    )
    with pytest.raises(DataError, match=r"expected consecutive transitions.*got a mismatch"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid)).fit(shuffled)
    with pytest.raises(DataError, match="expected True with mu='montecarlo'"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), mu="montecarlo", heuristic=False).fit(
            data
        )
    with pytest.raises(DataError, match="solver: expected an MDP solver"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=None).fit(data)
    with pytest.raises(DataError, match="mu: expected 'lstd', 'montecarlo' or a callable"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), mu="exact").fit(data)
    with pytest.raises(DataError, match=r"mu\(observations\): expected shape"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), mu=lambda s: np.zeros((1, 2))).fit(data)
    with pytest.raises(DataError, match="terminal: expected one of"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), terminal="loop").fit(data)

    class Solver:  # solves a reward, but knows no self-loop
        def solve(self, reward):
            return grid.expert

    with pytest.raises(DataError, match="solve_self_loop.*got Solver"):
        SCIRL(phi, psi_sa=sa, gamma=0.9, solver=Solver(), missing_next="drop").fit(data)
    model = SCIRL(
        phi, psi_sa=sa, gamma=0.9, solver=Solver(), missing_next="drop", terminal="absorbing"
    ).fit(data)
    assert isinstance(model.policy_, TabularPolicy)  # the solver's own solve


def test_montecarlo_variant_runs_and_is_deterministic(grid):
    rng = np.random.default_rng(6)
    data = episodes(grid.p, grid.terminal, grid.pi_star, 50, 20, rng)
    phi, sa = _phi(25)
    a = SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), mu="montecarlo").fit(data)
    b = SCIRL(phi, psi_sa=sa, gamma=0.9, solver=_vi(grid), mu="montecarlo").fit(data)
    np.testing.assert_array_equal(a.theta_, b.theta_)
    assert a.mu_estimate_ is None and isinstance(a.policy_, TabularPolicy)
