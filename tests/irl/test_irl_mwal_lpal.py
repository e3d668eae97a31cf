"""MWAL and LPAL: the game value by linear programming, bracketed by multiplicative weights."""

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from lstdmu import Transitions, exact, lstd_mu_q
from lstdmu.errors import DataError
from lstdmu.features import RBF, StateAction, Tabular
from lstdmu.irl import (
    ALGORITHMS,
    LPAL,
    MWAL,
    Algorithm,
    ExactEstimator,
    LSPISolver,
    LSTDEstimator,
    ScaledFeatures,
    ValueIterationSolver,
)
from lstdmu.irl.lpal import count_model, lpal_lp
from lstdmu.irl.mwal import (
    mwal_beta,
    mwal_bound,
    mwal_losses,
    run_mwal,
    self_loop_model,
    self_loop_transitions,
)
from lstdmu.policies import TabularPolicy
from tests.helpers import grid_data, pendulum_data


def _unit(phi):
    """Features mapped into [0, 1]."""
    return (phi + 1.0) / 2.0


def _start(mdp):
    return mdp.state_weights / mdp.state_weights.sum()


def _game_value_by_enumeration(mdp, phi, alpha, mu_e):
    """v* = max over mixtures of deterministic policies of min_i (mu_i - mu_E,i): an LP over
    the mixture weights (scipy), every deterministic policy enumerated."""
    n_s, n_a = mdp.n_states, mdp.n_actions
    mus = np.array(
        [
            alpha @ exact.feature_expectations(mdp.p, np.array(t), phi, mdp.gamma, mdp.terminal)
            for t in itertools.product(range(n_a), repeat=n_s)
        ]
    )
    m, k = mus.shape
    # variables (lambda_1..m, B): max B s.t. B <= sum_j lambda_j (mu_j - mu_E)_i, sum lambda = 1
    c = np.zeros(m + 1)
    c[-1] = -1.0
    a_ub = np.hstack([-(mus - mu_e).T, np.ones((k, 1))])
    a_eq = np.hstack([np.ones((1, m)), np.zeros((1, 1))])
    res = linprog(
        c, A_ub=a_ub, b_ub=np.zeros(k), A_eq=a_eq, b_eq=[1.0],
        bounds=[(0, None)] * m + [(None, None)], method="highs",
    )  # fmt: skip
    assert res.status == 0
    return -res.fun


def test_registered_and_satisfy_the_contract():
    assert ALGORITHMS["mwal"] is MWAL and ALGORITHMS["lpal"] is LPAL
    assert isinstance(MWAL(None, None, Tabular(2), gamma=0.9), Algorithm)
    assert isinstance(LPAL(Tabular(2), gamma=0.9), Algorithm)


def test_run_mwal_equals_a_plain_loop():
    """The loop against the paper's Algorithm 1 written with the products W^(t) kept."""
    rng = np.random.default_rng(0)
    k, t_max, gamma = 4, 12, 0.8
    table = rng.uniform(0, 1 / (1 - gamma), size=(t_max, k))  # mu of the t-th policy
    mu_e = rng.uniform(0, 1 / (1 - gamma), size=k)
    calls = iter(range(t_max))
    res = run_mwal(
        mu_e, lambda t: table[t], lambda reward: next(calls), Tabular(k), gamma=gamma, n_iter=t_max
    )
    beta = 1 / (1 + np.sqrt(2 * np.log(k) / t_max))
    w_big = np.ones(k)
    for t in range(t_max):
        w = w_big / w_big.sum()
        np.testing.assert_allclose(res.weights[t], w, rtol=1e-12)
        for i in range(k):
            g = ((1 - gamma) * (table[t, i] - mu_e[i]) + 2) / 4
            w_big[i] *= beta**g
    assert res.beta == pytest.approx(beta) == mwal_beta(k, t_max)
    np.testing.assert_allclose(
        mwal_losses(table[0], mu_e, gamma), (0.2 * (table[0] - mu_e) + 2) / 4
    )


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_lpal_lp_is_the_game_value_and_mwal_brackets_it(draw_mdp, data):
    """On every small finite MDP with features in [0, 1], exact estimates and exact best
    responses: LPAL's optimum is v* (by enumeration), its policy attains it, it is
    optimal for the dual reward, and MWAL's margin and average payoff bracket v* within
    4 Delta_T / (1 - gamma) (Syed & Schapire's Theorem 2)."""
    mdp = draw_mdp(data)
    phi = _unit(mdp.phi)
    alpha = _start(mdp)
    expert_table = exact.policy_probabilities(mdp.policy, mdp.n_states, mdp.n_actions)
    mu_e = alpha @ exact.feature_expectations(mdp.p, expert_table, phi, mdp.gamma, mdp.terminal)
    v_enum = _game_value_by_enumeration(mdp, phi, alpha, mu_e)

    lp = lpal_lp(mdp.p, mdp.terminal, phi, alpha, mu_e, mdp.gamma)
    assert lp.value == pytest.approx(v_enum, abs=1e-7)
    assert v_enum >= -1e-9  # the expert is a candidate
    mu_lp = alpha @ exact.feature_expectations(mdp.p, lp.policy.table, phi, mdp.gamma, mdp.terminal)
    assert np.min(mu_lp - mu_e) == pytest.approx(v_enum, abs=1e-7)
    np.testing.assert_allclose(lp.mu, mu_lp, atol=1e-7)
    assert lp.weights.min() >= 0 and lp.weights.sum() == pytest.approx(1.0)
    r = phi @ lp.weights
    v_star, _, _ = exact.value_iteration(mdp.p, r, mdp.gamma, mdp.terminal)
    v_lp = exact.values(mdp.p, lp.policy.table, r, mdp.gamma, mdp.terminal)
    assert alpha @ v_lp == pytest.approx(alpha @ v_star, abs=1e-7)

    t_max = 30
    est = ExactEstimator(mdp.p, mdp.terminal, phi, gamma=mdp.gamma, start_distribution=alpha)
    solver = ValueIterationSolver(mdp.p, mdp.terminal, phi, gamma=mdp.gamma)
    expert = _Probs(expert_table)
    model = MWAL(est, solver, lambda s: phi[s], gamma=mdp.gamma, n_iter=t_max).fit(
        None, expert_policy=expert
    )
    low, high = model.game_value_bounds_
    bound = mwal_bound(phi.shape[1], t_max, mdp.gamma)
    assert model.bound_ == bound
    assert low <= v_enum + 1e-8
    assert high >= v_enum - 1e-8
    assert high - low <= bound + 1e-9
    assert v_enum - low <= bound + 1e-9  # the mixture is within the bound of the game value


class _Probs:
    """A stochastic tabular policy given by its (S, A) table."""

    def __init__(self, table):
        self.table = table

    def probabilities(self, s):
        return self.table[np.asarray(s)]


def test_lpal_matches_mwal_on_the_grid(grid):
    d0 = grid.env.start_distribution()
    phi = np.eye(25)
    est = ExactEstimator(grid.p, grid.terminal, phi, gamma=0.9, start_distribution=d0)
    vi = ValueIterationSolver(grid.p, grid.terminal, phi, gamma=0.9)
    mw = MWAL(est, vi, Tabular(25), gamma=0.9, n_iter=100).fit(None, expert_policy=grid.expert)
    lp = LPAL(
        Tabular(25), gamma=0.9, transition_matrix=grid.p, terminal=grid.terminal,
        start_distribution=d0,
    ).fit(None, expert_policy=grid.expert)  # fmt: skip
    low, high = mw.game_value_bounds_
    assert low - 1e-9 <= lp.value_ <= high + 1e-9
    assert lp.value_ == pytest.approx(0.0, abs=1e-8)  # tabular features: only the expert's mu
    mu = d0 @ exact.feature_expectations(grid.p, lp.policy_.table, phi, 0.9, grid.terminal)
    np.testing.assert_allclose(mu, lp.mu_expert_, atol=1e-7)


def test_lpal_from_counts_equals_the_exact_model(grid):
    """Model-weighted data over every action: the counted model is the exact one, and
    tabular LSTD-mu (ridge -> 0) on the expert's model-weighted data is the exact mu_E."""
    everything = exact.model_transitions(grid.p, grid.terminal)
    p_hat, term_hat, allowed, n_unvisited = count_model(everything, 25, 4)
    nt = ~grid.terminal
    np.testing.assert_allclose(p_hat[nt], grid.p[nt], atol=1e-12)
    np.testing.assert_array_equal(term_hat, grid.terminal)
    assert allowed[nt].all() and n_unvisited == 0
    d0 = grid.env.start_distribution()
    expert = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    common = dict(gamma=0.9, start_distribution=d0, n_states=25, n_actions=4)
    counted = LPAL(Tabular(25), data=everything, ridge=1e-10, **common).fit(expert)
    exact_lp = LPAL(Tabular(25), transition_matrix=grid.p, terminal=grid.terminal, **common).fit(
        None, expert_policy=grid.expert
    )
    np.testing.assert_allclose(counted.mu_expert_, exact_lp.mu_expert_, atol=1e-7)
    assert counted.value_ == pytest.approx(exact_lp.value_, abs=1e-7)


def test_lpal_counts_unvisited_states():
    """A state reached but never acted in is absorbing, and counted."""
    data = Transitions(
        observations=np.array([0, 1, 0]),
        actions=np.array([0, 0, 1]),
        next_observations=np.array([1, 2, 0]),
        terminations=np.zeros(3, bool),
        truncations=np.array([False, True, False]),
        episode_starts=np.array([True, False, True]),
    )
    model = LPAL(Tabular(3), gamma=0.9).fit(data)
    assert model.n_unvisited_states_ == 1
    assert np.isclose(model.policy_.probabilities(np.array([0, 1, 2])).sum(axis=1), 1).all()


def test_lpal_refuses_a_continuous_space():
    data = pendulum_data(50, seed=0)
    with pytest.raises(
        DataError, match=r"LPAL needs a finite MDP; expected integer states.*float64"
    ):
        LPAL(RBF(np.zeros((1, 2))), gamma=0.9).fit(data)
    with pytest.raises(DataError, match="expected a transition_matrix or data to count"):
        LPAL(Tabular(3), gamma=0.9, start_distribution=np.ones(3) / 3).fit(None)


def test_mwal_refuses_features_outside_the_unit_interval(grid):
    d0 = grid.env.start_distribution()
    phi = 2.0 * np.eye(25) - 0.5  # in [-0.5, 1.5]
    est = ExactEstimator(grid.p, grid.terminal, phi, gamma=0.9, start_distribution=d0)
    vi = ValueIterationSolver(grid.p, grid.terminal, phi, gamma=0.9)
    fmap = lambda s: phi[np.asarray(s)]  # noqa: E731
    with pytest.raises(
        DataError, match=r"expected features in \[0, 1\].*got values in \[-0.5, 1.5\]"
    ):
        MWAL(est, vi, fmap, gamma=0.9, n_iter=5).fit(None, expert_policy=grid.expert)
    scaled = MWAL(est, vi, fmap, gamma=0.9, n_iter=5, scaling="data").fit(
        None, expert_policy=grid.expert
    )
    assert isinstance(scaled.features_, ScaledFeatures)
    np.testing.assert_allclose(scaled.features_(np.arange(25)), np.eye(25))
    # the scaled game on phi is the tabular game: same as running on np.eye directly
    plain = MWAL(
        ExactEstimator(grid.p, grid.terminal, np.eye(25), gamma=0.9, start_distribution=d0),
        ValueIterationSolver(grid.p, grid.terminal, np.eye(25), gamma=0.9),
        Tabular(25), gamma=0.9, n_iter=5,
    ).fit(None, expert_policy=grid.expert)  # fmt: skip
    np.testing.assert_allclose(scaled.result_.mus, plain.result_.mus, atol=1e-12)
    with pytest.raises(DataError, match="expected \\(low, high\\) to contain the features"):
        MWAL(est, vi, fmap, gamma=0.9, scaling=(0.0, 1.0)).fit(None, expert_policy=grid.expert)
    with pytest.raises(DataError, match="scaling: expected None, 'data' or"):
        MWAL(est, vi, fmap, gamma=0.9, scaling="minmax").fit(None, expert_policy=grid.expert)


def test_batch_mwal_runs_on_lstd_estimates(grid):
    """Batch MWAL: LSTD-mu for every mu, LSPI for every policy; seeded data, same result."""
    batch = grid_data(3000, seed=3)
    expert = exact.model_transitions(grid.p, grid.terminal, action_probs=grid.pi_star)
    expert = expert.replace(episode_starts=expert.observations == 0)
    phi, sa = Tabular(25), StateAction(Tabular(25), 4)

    def fit():
        est = LSTDEstimator(phi, phi, sa, gamma=0.9, data=batch)
        return MWAL(est, LSPISolver(batch, sa, gamma=0.9), phi, gamma=0.9, n_iter=20).fit(expert)

    a, b = fit(), fit()
    np.testing.assert_array_equal(a.result_.weights, b.result_.weights)
    assert len(a.policy_.components) == 20
    np.testing.assert_allclose(a.policy_.weights, 1 / 20)
    assert a.reward_.theta.sum() == pytest.approx(1.0)


def test_lpal_policy_is_a_valid_stochastic_policy(grid):
    d0 = grid.env.start_distribution()
    lp = LPAL(
        Tabular(25), gamma=0.9, transition_matrix=grid.p, terminal=grid.terminal,
        start_distribution=d0,
    ).fit(None, expert_policy=TabularPolicy(grid.pi_star, 4))  # fmt: skip
    rng = np.random.default_rng(0)
    acts = lp.policy_.sample(np.zeros(1000, dtype=np.int64), rng)
    probs = lp.policy_.probabilities(np.array([0]))[0]
    np.testing.assert_allclose(np.bincount(acts, minlength=4) / 1000, probs, atol=0.05)


def _mixture_value(grid, model):
    """The mixture's exact value at s0 under the true reward, in the real (terminal) grid:
    one component per episode, so the mean of the components' values."""
    values = [
        exact.values(grid.p, c(np.arange(25)), grid.rewards, 0.9, grid.terminal)[0]
        for c in model.policy_.components
    ]
    return float(np.mean(values))


def test_self_loop_transitions_are_the_self_loop_mdp(grid):
    """Tabular state-action LSTD-mu on the rewritten model-weighted batch is the exact mu of
    the MDP whose terminal state repeats forever."""
    data = exact.model_transitions(grid.p, grid.terminal)
    loop = self_loop_transitions(data, 4)
    n_term = int(data.terminations.sum())
    assert len(loop) == len(data) + 4 * n_term and not loop.terminations.any()
    assert loop.episode_starts.sum() == data.episode_starts.sum()
    added = np.flatnonzero(loop.observations == loop.next_observations)
    added = added[np.isin(loop.observations[added], np.flatnonzero(grid.terminal))]
    assert added.size == 4 * n_term  # (s_T, b, s_T) for every b, right after (s, a, s_T)
    np.testing.assert_array_equal(loop.next_observations[added - 1], loop.observations[added])
    phi, sa = Tabular(25), StateAction(Tabular(25), 4)
    p, term = self_loop_model(grid.p, grid.terminal)
    est = lstd_mu_q(loop, grid.expert, phi, sa, gamma=0.9, ridge=1e-10)
    want = exact.state_action_feature_expectations(p, grid.pi_star, np.eye(25), 0.9, term)
    s = np.repeat(np.arange(25), 4)
    a = np.tile(np.arange(4), 25)
    np.testing.assert_allclose(est(s, a), want[s, a], rtol=0, atol=1e-6)


def test_mwal_self_loop_reaches_the_goal(grid):
    """Exact MWAL (T = 100) on the GridWorld: nature's rewards are non-negative, so where the
    goal ends the episode with nothing after it the best responses avoid it (the mixture
    gets about 2% of V*(s0)); in the self-loop MDP the mixture is the expert's (99%)."""
    d0 = grid.env.start_distribution()
    phi = np.eye(25)

    def fit(terminal):
        est = ExactEstimator(grid.p, grid.terminal, phi, gamma=0.9, start_distribution=d0)
        sol = ValueIterationSolver(grid.p, grid.terminal, phi, gamma=0.9)
        return MWAL(est, sol, Tabular(25), gamma=0.9, n_iter=100, terminal=terminal).fit(
            None, expert_policy=TabularPolicy(grid.pi_star, 4)
        )

    assert _mixture_value(grid, fit("self_loop")) >= 0.98 * grid.v_star[0]
    assert _mixture_value(grid, fit("absorbing")) < 0.1 * grid.v_star[0]


def test_batch_mwal_from_problem_reaches_the_goal(grid):
    """Batch MWAL as ``lstdmu learn`` builds it (LSTD-mu and LSPI on expert and random
    transitions, features scaled over the data, the self-loop game): 98% of V*(s0)."""
    rng = np.random.default_rng(0)
    rows, s = [], 0
    for _ in range(400):  # expert steps from s0, 20 per episode at most
        a = int(grid.pi_star[s])
        s2 = int(rng.choice(25, p=grid.p[s, a]))
        rows.append((s, a, s2, bool(grid.terminal[s2])))
        s = 0 if grid.terminal[s2] else s2
    o, a, o2, t = (np.array(c) for c in zip(*rows, strict=True))
    expert = Transitions(
        observations=o, actions=a, next_observations=o2, terminations=t,
        truncations=np.zeros(len(o), dtype=bool),
    )  # fmt: skip
    batch = grid_data(3000, seed=4).replace(rewards=None)
    from lstdmu import concatenate
    from lstdmu.irl import BatchProblem

    sa = StateAction(Tabular(25), 4)
    problem = BatchProblem(
        expert=expert, data=concatenate([expert, batch]), phi=Tabular(25), psi_sa=sa, gamma=0.9,
    )  # fmt: skip
    model = MWAL.from_problem(problem).fit(expert)
    assert model.terminal == "self_loop"
    assert _mixture_value(grid, model) >= 0.98 * grid.v_star[0]
    absorbing = MWAL.from_problem(problem, terminal="absorbing").fit(expert)
    assert _mixture_value(grid, absorbing) < 0.5 * grid.v_star[0]


def test_mwal_terminal_bad_inputs(grid):
    phi = np.eye(25)
    est = ExactEstimator(
        grid.p, grid.terminal, phi, gamma=0.9, start_distribution=grid.env.start_distribution()
    )
    sol = ValueIterationSolver(grid.p, grid.terminal, phi, gamma=0.9)
    with pytest.raises(DataError, match="terminal: expected one of"):
        MWAL(est, sol, Tabular(25), gamma=0.9, terminal="loop").fit(
            None, expert_policy=TabularPolicy(grid.pi_star, 4)
        )

    class Solver:
        def solve(self, reward):
            return TabularPolicy(grid.pi_star, 4)

    with pytest.raises(DataError, match="expected the solver as a dataclass.*got Solver"):
        MWAL(est, Solver(), Tabular(25), gamma=0.9, terminal="self_loop").fit(
            None, expert_policy=TabularPolicy(grid.pi_star, 4)
        )
