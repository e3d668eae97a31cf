"""The averager (kNN fitted-Q evaluation of phi): exact on tabular data, bounded, a plain loop."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from lstdmu.data import Transitions
from lstdmu.errors import DataError
from lstdmu.features import RBF, StateAction, Tabular, grid, pendulum_features
from lstdmu.irl import (
    ESTIMATORS,
    AveragerEstimator,
    LSTDEstimator,
    UnboundedEstimateWarning,
    make_estimator,
)
from lstdmu.policies import ConstantPolicy, GreedyPolicy, TabularPolicy, UniformPolicy
from lstdmu.td import exact
from lstdmu.td.averagers import (
    averager_fixed_point,
    averager_start_value,
    averager_targets,
    exact_averages,
    feature_bounds,
    knn_averages,
    policy_operator,
    standardise,
)
from tests.helpers import CountingRBF, assert_close, grid_data, pendulum_data


class _Stochastic:
    def __init__(self, table: np.ndarray) -> None:
        self.table = table

    def probabilities(self, obs: np.ndarray) -> np.ndarray:
        return self.table[np.asarray(obs)]


def _policy(mdp):
    if np.asarray(mdp.policy).ndim == 1:
        return TabularPolicy(mdp.policy, mdp.n_actions)
    return _Stochastic(mdp.probs)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_exact_on_the_empirical_model_of_finite_mdps(draw_mdp, data):
    """Model-weighted data (every (s, a, s') weighted by d(s) b(a|s) P): the tabular
    averager is the exact feature expectation, from every non-terminal start."""
    mdp = draw_mdp(data)
    batch = exact.model_transitions(
        mdp.p, mdp.terminal, state_weights=mdp.state_weights, action_probs=mdp.behaviour
    )
    starts = np.flatnonzero(~mdp.terminal)
    want = exact.feature_expectations(mdp.p, mdp.policy, mdp.phi, mdp.gamma, mdp.terminal)
    for basis in (None, Tabular(mdp.n_states)):
        est = AveragerEstimator(
            lambda s, m=mdp: m.phi[np.asarray(s)],
            gamma=mdp.gamma,
            data=batch,
            n_actions=mdp.n_actions,
            basis=basis,
            start_observations=starts,
        )
        got = est.policy(_policy(mdp))
        np.testing.assert_allclose(got, want[starts].mean(axis=0), rtol=1e-9, atol=1e-11)


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_state_form_is_exact_for_the_behaviour(draw_mdp, data):
    """expert(): on data of the behaviour itself, the state form gives its exact mu."""
    mdp = draw_mdp(data, deterministic=False)
    batch = exact.model_transitions(
        mdp.p, mdp.terminal, state_weights=mdp.state_weights, action_probs=mdp.probs
    )
    starts = np.flatnonzero(~mdp.terminal)
    want = exact.feature_expectations(mdp.p, mdp.probs, mdp.phi, mdp.gamma, mdp.terminal)
    est = AveragerEstimator(
        lambda s, m=mdp: m.phi[np.asarray(s)], gamma=mdp.gamma, start_observations=starts
    )
    got = est.expert(batch)
    np.testing.assert_allclose(got, want[starts].mean(axis=0), rtol=1e-9, atol=1e-11)


def test_gridworld_random_walks_match_the_empirical_model(grid):
    """Sampled grid data: the averager equals the exact mu of the maximum-likelihood model."""
    data = grid_data(4000, 0, truncation_rate=0.0)
    s, a, s2 = data.observations, data.actions, data.next_observations
    counts = np.zeros((25, 4, 25))
    np.add.at(counts, (s, a, s2), 1.0)
    p_hat = counts / np.maximum(counts.sum(axis=2, keepdims=True), 1)
    p_hat[24] = np.eye(25)[24]  # the goal: never left (terminal)
    phi = np.eye(25)
    want = exact.feature_expectations(p_hat, grid.pi_star, phi, 0.9, grid.terminal)[0]
    est = AveragerEstimator(Tabular(25), gamma=0.9, data=data, start_observations=np.array([0]))
    assert_close(est.policy(grid.expert), want, rtol=1e-10)


def _loop_fqe(obs, act, nxt, term, alive, phi, policy, gamma, k, n_actions, starts):
    """Eq. (1) by a plain loop: neighbours by sorting distances, then value iteration."""
    ref = obs
    z, zn, z0 = standardise(obs, ref), standardise(nxt, ref), standardise(starts, ref)

    def nbrs(x, a):
        members = np.flatnonzero(act == a)
        d = np.sqrt(((z[members] - x) ** 2).sum(axis=1))
        return members[np.argsort(d, kind="stable")[:k]]

    targets = phi(obs) + gamma * term[:, None] * phi(nxt)
    cells = [nbrs(zn[t], policy(nxt[t : t + 1])[0]) for t in range(len(obs))]
    # row t averages its cell: the same sums as mu[cells[t]].mean(axis=0), all rows at once
    average = np.zeros((len(obs), len(obs)))
    for t, c in enumerate(cells):
        average[t, c] = 1.0 / len(c)
    mu = np.zeros_like(targets)
    for _ in range(2000):
        mu = targets + gamma * alive[:, None] * (average @ mu)
    start_cells = [nbrs(z0[i], policy(starts[i : i + 1])[0]) for i in range(len(starts))]
    return np.mean([mu[c].mean(axis=0) for c in start_cells], axis=0)


def test_knn_equals_a_plain_loop():
    data = pendulum_data(150, seed=3)
    phi = pendulum_features()[0]
    starts = np.random.default_rng(1).uniform(-0.1, 0.1, size=(7, 2))
    w = np.random.default_rng(2).normal(size=30)
    policy = _Greedy(StateAction(phi, 3), w)
    est = AveragerEstimator(phi, gamma=0.9, data=data, k=4, start_observations=starts)
    got = est.policy(policy)
    alive = ~data.terminations
    want = _loop_fqe(
        data.observations,
        data.actions,
        data.next_observations,
        data.terminations,
        alive,
        phi,
        policy,
        0.9,
        4,
        3,
        starts,
    )
    assert_close(got, want, rtol=1e-9)


class _Greedy:
    def __init__(self, sa, w):
        from lstdmu.policies import GreedyPolicy

        self.p = GreedyPolicy(w, sa)

    def __call__(self, obs):
        return self.p(obs)


def test_lu_and_iteration_agree():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 2))
    a = rng.integers(3, size=400)
    cells = knn_averages(x, a, x + 0.05, n_actions=3, k=5)
    probs = rng.dirichlet(np.ones(3), size=400)
    alive = rng.random(400) > 0.05
    u = policy_operator(cells, probs, alive)
    t = rng.normal(size=(400, 3))
    mu_lu, q_lu = averager_fixed_point(t, u, cells.matrix, 0.9, solver="lu")
    mu_it, q_it = averager_fixed_point(t, u, cells.matrix, 0.9, solver="iterate", tol=1e-12)
    np.testing.assert_allclose(mu_it, mu_lu, atol=1e-11)
    np.testing.assert_allclose(q_it, q_lu, atol=1e-11)
    # the fixed point: mu = T + gamma U M mu
    np.testing.assert_allclose(mu_lu, t + 0.9 * (u @ (cells.matrix @ mu_lu)), atol=1e-12)
    # the adjoint solve of a linear functional w^T mu, by both solvers
    w = rng.random(400)
    for solver in ("lu", "iterate"):
        got = averager_start_value(t, u, cells.matrix, w, 0.9, solver=solver, tol=1e-12)
        np.testing.assert_allclose(got, w @ mu_lu, rtol=1e-10, atol=1e-10)


def test_adjoint_on_the_cells_system():
    """Exact cells (fewer cells than transitions): the reduced system, both ways round."""
    rng = np.random.default_rng(3)
    s = rng.integers(6, size=300)
    a = rng.integers(2, size=300)
    s2 = rng.integers(6, size=300)
    cells = exact_averages(s, a, s2, n_actions=2, weights=rng.uniform(0.5, 1.5, 300))
    u = policy_operator(cells, rng.dirichlet(np.ones(2), size=300), rng.random(300) > 0.1)
    t = rng.normal(size=(300, 2))
    mu, _ = averager_fixed_point(t, u, cells.matrix, 0.8, solver="lu")
    mu_it, _ = averager_fixed_point(t, u, cells.matrix, 0.8, solver="iterate", tol=1e-13)
    np.testing.assert_allclose(mu, mu_it, atol=1e-11)
    w = rng.random(300)
    got = averager_start_value(t, u, cells.matrix, w, 0.8, solver="lu")
    np.testing.assert_allclose(got, w @ mu, rtol=1e-10)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6), st.floats(0.0, 0.99))
def test_estimates_stay_inside_the_feature_bounds(seed, k, gamma):
    """A gamma-contraction of averages: every component inside feature_bounds, for any
    policy (here random stochastic ones) and any data."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 120))
    obs = rng.normal(size=(n, 2))
    act = rng.integers(2, size=n)
    assume(min(np.sum(act == 0), np.sum(act == 1)) >= k)
    term = rng.random(n) < 0.1
    data = Transitions(
        observations=obs,
        actions=act,
        next_observations=obs + rng.normal(scale=0.3, size=(n, 2)),
        terminations=term,
        truncations=~term & (rng.random(n) < 0.1),
        weights=rng.uniform(0.1, 2.0, n),
    )
    centres = rng.normal(size=(3, 2))

    def phi(s):
        return np.column_stack([np.ones(len(s)), np.tanh(s @ centres.T)])

    table = rng.dirichlet(np.ones(2))
    pol = _Const(table)
    starts = rng.normal(size=(5, 2))
    mu = AveragerEstimator(phi, gamma=gamma, data=data, k=k, start_observations=starts).policy(pol)
    lo, hi = feature_bounds(np.concatenate([phi(obs), phi(data.next_observations)]), gamma)
    assert np.all(mu >= lo - 1e-9) and np.all(mu <= hi + 1e-9)


class _Const:
    def __init__(self, p):
        self.p = p

    def probabilities(self, obs):
        return np.tile(self.p, (len(obs), 1))


def test_terminal_counted_once_and_truncation_bootstraps():
    """Two one-step chains by hand: s=0 -> terminal 1 (mu = phi0 + g phi1) and 2 -> 3
    truncated, bootstrapping from 3's own transition 3 -> terminal 4."""
    phi = np.array([[1.0], [10.0], [100.0], [1000.0], [10000.0]])
    data = Transitions(
        observations=np.array([0, 2, 3]),
        actions=np.array([0, 0, 0]),
        next_observations=np.array([1, 3, 4]),
        terminations=np.array([True, False, True]),
        truncations=np.array([False, True, False]),
        episode_starts=np.array([True, True, True]),
    )
    g = 0.5

    def f(s):
        return phi[np.asarray(s)]

    est = AveragerEstimator(f, gamma=g, data=data, start_observations=np.array([0]))
    assert est.policy(ConstantPolicy(0))[0] == pytest.approx(1 + g * 10)
    est2 = replace_starts(est, np.array([2]))
    assert est2.policy(ConstantPolicy(0))[0] == pytest.approx(100 + g * (1000 + g * 10000))
    cut = AveragerEstimator(
        f, gamma=g, data=data, start_observations=np.array([2]), truncation_as_terminal=True
    )
    assert cut.policy(ConstantPolicy(0))[0] == pytest.approx(100)


def replace_starts(est, starts):
    from dataclasses import replace

    return replace(est, start_observations=starts)


def test_targets_and_exact_cells_by_hand():
    t = averager_targets(np.ones((3, 1)), np.array([[5.0]]), np.array([False, True, False]), 0.5)
    np.testing.assert_array_equal(t[:, 0], [1.0, 3.5, 1.0])
    cells = exact_averages(
        np.array([0, 0, 1]),
        np.array([1, 1, 0]),
        np.array([0, 1, 2]),
        n_actions=2,
        weights=np.array([1.0, 3.0, 2.0]),
    )
    np.testing.assert_array_equal(cells.index, [[-1, 0], [1, -1], [-1, -1]])
    dense = cells.matrix.toarray()
    np.testing.assert_allclose(dense, [[0.25, 0.75, 0], [0, 0, 1]])
    assert sp.issparse(cells.matrix)


def test_too_few_neighbours_of_an_action_is_an_error():
    data = pendulum_data(60, seed=0)
    data = data.replace(actions=np.where(np.arange(60) < 3, 2, data.actions % 2))
    phi = RBF(grid([0.0], [0.0]), sigma=1.0)
    est = AveragerEstimator(
        phi, gamma=0.9, data=data, k=5, start_observations=data.observations[:2]
    )
    with pytest.raises(DataError, match="action 2 has 3 transitions in the data, fewer than"):
        est.policy(ConstantPolicy(2))
    est.policy(ConstantPolicy(0))  # actions with enough data are fine
    with pytest.raises(DataError, match="at least k = 5 expert transitions .* got 4"):
        est.expert(data[:4])


def test_unseen_state_action_pair_is_an_error():
    data = Transitions(
        observations=np.array([0, 1]),
        actions=np.array([0, 0]),
        next_observations=np.array([1, 0]),
        terminations=np.array([False, False]),
        truncations=np.array([False, False]),
    )
    est = AveragerEstimator(Tabular(2), gamma=0.9, data=data, n_actions=2, start_observations=[0])
    with pytest.raises(DataError, match="action 1 is never taken"):
        est.policy(ConstantPolicy(1))


def test_mixture_and_stochastic_policies():
    data = pendulum_data(300, seed=1)
    phi = pendulum_features()[0]
    est = AveragerEstimator(phi, gamma=0.9, data=data, start_observations=data.observations[:5])
    from lstdmu.policies import MixturePolicy

    mix = MixturePolicy([ConstantPolicy(0), ConstantPolicy(2)], np.array([0.3, 0.7]))
    want = 0.3 * est.policy(ConstantPolicy(0)) + 0.7 * est.policy(ConstantPolicy(2))
    np.testing.assert_allclose(est.policy(mix), want)
    u = est.policy(UniformPolicy(3))
    assert u.shape == (10,) and np.all(np.isfinite(u))


def test_registry_and_names():
    data = pendulum_data(200, seed=2)
    phi, sa = pendulum_features()
    assert set(ESTIMATORS) == {"lstd", "averager"}
    avg = make_estimator("averager", phi=phi, psi_sa=sa, gamma=0.9, data=data, k=3)
    assert isinstance(avg, AveragerEstimator) and avg.k == 3 and avg.n_actions == 3
    assert isinstance(make_estimator("lstd", phi=phi, psi_sa=sa, gamma=0.9, data=data),
                      LSTDEstimator)  # fmt: skip
    known = r"expected an estimator type in \['averager', 'lstd'\], got 'knn'"
    with pytest.raises(DataError, match=known):
        make_estimator("knn", phi=phi, psi_sa=sa, gamma=0.9, data=data)


# ------------------------------------------------------------- LSTD's bound check
@pytest.fixture(scope="module")
def pendulum_case():
    from lstdmu import lspi
    from lstdmu.data import concatenate
    from lstdmu.envs.pendulum import InvertedPendulumEnv
    from lstdmu.interaction.rollouts import simulate

    env = InvertedPendulumEnv()
    phi, sa = pendulum_features()
    rng = np.random.default_rng(5)
    walks = simulate(env, UniformPolicy(3), n_episodes=300, horizon=3000, seed=rng)
    expert = lspi(walks, env.state_rewards, sa, gamma=0.95, ridge=1e-6, eps=0.01).policy
    d_e = simulate(env, expert, n_episodes=1, horizon=100, seed=rng)
    return phi, sa, d_e, concatenate([d_e, walks[:3000]]), expert, env.reset_batch(50, rng)


def test_bound_check_fires_off_policy_not_on_policy(pendulum_case):
    phi, sa, d_e, data, expert, starts = pendulum_case
    est = LSTDEstimator(phi, phi, sa, gamma=0.9, data=data, ridge=0.1, start_observations=starts)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnboundedEstimateWarning)
        mu_e = est.expert(d_e)  # on-policy LSTD-mu on D_E: inside the bounds
    assert mu_e[0] <= 10.0
    with pytest.warns(UnboundedEstimateWarning, match="averager") as rec:
        mu = est.policy(expert)  # off-policy on random walks: the bias feature overshoots
    assert mu[0] > 10.0
    assert "component 0" in str(rec[0].message)
    quiet = LSTDEstimator(
        phi, phi, sa, gamma=0.9, data=data, start_observations=starts, bound_check=False
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnboundedEstimateWarning)
        quiet.policy(expert)
    # the averager on the same data stays inside
    avg = AveragerEstimator(phi, gamma=0.9, data=data, start_observations=starts).policy(expert)
    assert avg[0] <= 10.0 + 1e-9


def test_greedy_policies_reuse_the_query_states_features():
    """Many greedy policies on one basis (the loop's): the basis is evaluated at the next
    and start states once, and each estimate equals, bit for bit, that of the same policy
    called as a plain callable (features evaluated at every call)."""
    data = pendulum_data(300, seed=5)
    phi = pendulum_features()[0]
    base = CountingRBF(phi.centers, sigma=1.0)
    sa = StateAction(base, 3)
    starts = np.random.default_rng(1).uniform(-0.1, 0.1, size=(7, 2))
    est = AveragerEstimator(phi, gamma=0.9, data=data, k=4, start_observations=starts)
    rng = np.random.default_rng(4)
    policies = [GreedyPolicy(rng.normal(size=30), sa) for _ in range(4)]
    CountingRBF.rows = 0
    fast = [est.policy(p) for p in policies]
    assert CountingRBF.rows == len(data) + len(starts)  # once, for all four
    plain = [est.policy(lambda o, p=p: p(o)) for p in policies]
    for a, b in zip(fast, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def _adjoint_case(seed: int, n: int = 400, gamma_alive: float = 0.95):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 2))
    a = rng.integers(3, size=n)
    cells = knn_averages(x, a, x + 0.05 * rng.normal(size=(n, 2)), n_actions=3, k=5)
    probs = np.eye(3)[rng.integers(3, size=n)]
    alive = rng.random(n) < gamma_alive
    u = policy_operator(cells, probs, alive)
    t = rng.normal(size=(n, 4))
    w = rng.dirichlet(np.ones(n))
    return t, u, cells.matrix, w


def _plain_adjoint_iteration(t, u, m, w, gamma, tol):
    """The adjoint iteration as first written: P^T in CSR, fresh arrays."""
    p_t = (u @ m).T.tocsr()
    z = w.copy()
    stop = tol * (1.0 - gamma) / (gamma * np.abs(t).max())
    for _ in range(100_000):
        new = w + gamma * (p_t @ z)
        delta = float(np.abs(new - z).sum())
        z = new
        if delta <= stop:
            break
    return z @ t


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_adjoint_iteration_equals_the_plain_loop_bit_for_bit(gamma):
    """P^T as the CSC view of P and reused buffers: the same numbers as the plain loop."""
    t, u, m, w = _adjoint_case(1)
    got = averager_start_value(t, u, m, w, gamma, solver="iterate", tol=1e-10)
    np.testing.assert_array_equal(got, _plain_adjoint_iteration(t, u, m, w, gamma, 1e-10))


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 10_000),
    st.sampled_from([0.0, 0.5, 0.9, 0.99, 0.999]),
    st.sampled_from([1.0, 0.99, 0.7]),
    st.sampled_from([1e-6, 1e-10]),
)
def test_krylov_meets_the_iterations_error_bound(seed, gamma, alive, tol):
    """BiCGSTAB's answer is within tol (times max|T|, as the iteration's stop) of the LU's,
    with and without terminations, up to gamma 0.999."""
    t, u, m, w = _adjoint_case(seed, n=300, gamma_alive=alive)
    exact_value = averager_start_value(t, u, m, w, gamma, solver="lu")
    got = averager_start_value(t, u, m, w, gamma, solver="krylov", tol=tol)
    # the LU's own rounding on top of the certified bound
    assert np.abs(got - exact_value).max() <= tol * np.abs(t).max() + 1e-12


def test_krylov_without_a_certificate_is_finished_by_the_iteration(monkeypatch):
    """When BiCGSTAB cannot certify its residual, the iteration finishes from its answer."""
    from lstdmu.td import averagers

    t, u, m, w = _adjoint_case(2)
    real = averagers._bicgstab
    calls = []

    def broken(p_t, b, gamma, stop, budget):
        calls.append(stop)
        return b * 3.0, False  # a poor start, not certified

    monkeypatch.setattr(averagers, "_bicgstab", broken)
    got = averager_start_value(t, u, m, w, 0.99, solver="krylov", tol=1e-10)
    want = averager_start_value(t, u, m, w, 0.99, solver="lu")
    assert calls
    assert np.abs(got - want).max() <= 1e-10 * np.abs(t).max() + 1e-12
    # an exhausted budget is reported as not certified
    p_t = (u @ m).tocsr().T
    _, certified = real(p_t, w, 0.99, 1e-14, max_products=3)
    assert not certified


def test_auto_chooses_by_the_expected_number_of_iterations(monkeypatch):
    """Above LU_MAX_ROWS: the iteration when few products are expected (small gamma, many
    terminations), BiCGSTAB when many (gamma near 1, few terminations)."""
    from lstdmu.td import averagers

    assert averagers.expected_iterations(0.5, 1.0) < averagers.ITERATE_MAX_EXPECTED
    assert averagers.expected_iterations(0.99, 1.0) > 2000
    assert averagers.expected_iterations(0.99, 0.5) < averagers.ITERATE_MAX_EXPECTED
    assert averagers.expected_iterations(0.0, 1.0) == 1.0
    monkeypatch.setattr(averagers, "LU_MAX_ROWS", 10)
    used = []
    real = averagers._bicgstab
    monkeypatch.setattr(
        averagers, "_bicgstab", lambda *a, **k: used.append("krylov") or real(*a, **k)
    )
    t, u, m, w = _adjoint_case(3, gamma_alive=1.0)
    for gamma, want in ((0.5, []), (0.99, ["krylov"])):
        used.clear()
        got = averager_start_value(t, u, m, w, gamma, tol=1e-10)
        assert used == want
        lu = averager_start_value(t, u, m, w, gamma, solver="lu")
        assert np.abs(got - lu).max() <= 1e-10 * np.abs(t).max() + 1e-12
    with pytest.raises(DataError, match="'krylov'.*got 'cg'"):
        averager_start_value(t, u, m, w, 0.9, solver="cg")
