"""The apprenticeship loop: projection and max-margin steps, mixture, guarantees on the grid."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

import lstdmu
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
from lstdmu.td import exact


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


def _wolfe(points: np.ndarray, max_iter: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Wolfe's (1976) minimum-norm point of conv(points): (weights, point).

    Written here as an independent check (plain loops, no code shared with lstdmu).
    """
    k = len(points)
    norms = [float(p @ p) for p in points]
    j = int(np.argmin(norms))
    s, w = [j], [1.0]
    tol = 1e-13 * max(max(norms), 1e-300)
    for _ in range(max_iter):
        x = sum(wi * points[i] for i, wi in zip(s, w, strict=True))
        scores = points @ x
        j = int(np.argmin(scores))
        if scores[j] >= x @ x - tol or j in s:
            break
        s.append(j)
        w.append(0.0)
        while True:  # minor cycle: affine minimiser of s, kept in the simplex
            g = np.array([[points[a] @ points[b] for b in s] for a in s])
            kkt = np.block([[g, np.ones((len(s), 1))], [np.ones((1, len(s))), np.zeros((1, 1))]])
            rhs = np.zeros(len(s) + 1)
            rhs[-1] = 1.0
            v = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:-1]
            if all(vi > 1e-14 for vi in v):
                w = list(v)
                break
            theta = min(wi / (wi - vi) for wi, vi in zip(w, v, strict=True) if vi <= 1e-14)
            w = [(1 - theta) * wi + theta * vi for wi, vi in zip(w, v, strict=True)]
            keep = [i for i, wi in enumerate(w) if wi > 1e-14]
            s, w = [s[i] for i in keep], [w[i] for i in keep]
    lam = np.zeros(k)
    lam[s] = w
    lam /= lam.sum()
    return lam, lam @ points


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5), st.integers(2, 4))
def test_max_margin_t_is_distance_to_hull(seed, k, p):
    rng = np.random.default_rng(seed)
    mus = rng.normal(size=(k, p))
    mu_e = rng.normal(size=p) * 3 + 4
    _, nearest = _wolfe(mus - mu_e)
    distance = float(np.linalg.norm(nearest))
    # the premise: mu_E well outside the hull (else t <= 0 and theta need not be unit)
    assume(distance > 0.1)
    theta, t = max_margin_step(mus, mu_e)
    assert t == pytest.approx(distance, abs=1e-5)
    assert np.linalg.norm(theta) == pytest.approx(1.0, abs=1e-6)
    # theta separates: every margin is at least t
    assert np.all((mu_e - mus) @ theta >= t - 1e-6)


def test_max_margin_t_is_not_positive_inside_the_hull():
    """The case the property test leaves out: mu_E inside the hull gives t <= 0."""
    mus = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    _, t = max_margin_step(mus, np.array([1.0, 1.0]))
    assert t <= 1e-7


def test_mixture_weights_match_hull_projection():
    rng = np.random.default_rng(3)
    mus = rng.normal(size=(4, 3))
    mu_e = rng.normal(size=3) + 2
    lam = mixture_weights(mus, mu_e)
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0)
    assert np.linalg.norm(lam @ mus - mu_e) == pytest.approx(_hull_distance(mus, mu_e), abs=1e-5)


def test_mixture_weights_exact_at_a_vertex():
    """The issue's case: mu_E is one of the mu_j (the loop found the expert)."""
    m = np.random.default_rng(0).uniform(0, 10, (13, 5))
    lam = mixture_weights(m, m[0])
    assert np.linalg.norm(lam @ m - m[0]) <= 1e-8
    assert abs(lam[0] - 1.0) <= 1e-8 and np.abs(lam[1:]).max() <= 1e-8


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6), st.integers(0, 3))
def test_mixture_weights_exact_in_the_interior(seed, k, extra):
    """mu_E = w @ mus with w inside the simplex and affinely independent points: w is the
    unique answer."""
    rng = np.random.default_rng(seed)
    p = k - 1 + extra
    mus = rng.normal(size=(k, p)) * rng.uniform(0.1, 10)
    w = rng.dirichlet(np.ones(k))
    edges = mus[1:] - mus[0]
    sv = np.linalg.svd(edges, compute_uv=False)
    assume(w.min() > 1e-3 and sv.min() > 1e-3 * sv.max())  # a well-posed interior point
    lam = mixture_weights(mus, w @ mus)
    assert np.linalg.norm(lam @ mus - w @ mus) <= 1e-8 * max(1.0, np.abs(mus).max())
    assert np.abs(lam - w).max() <= 1e-8 / min(1.0, sv.min() / np.abs(mus).max())


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12), st.integers(1, 6), st.booleans())
def test_mixture_weights_agree_with_wolfe(seed, k, p, duplicate):
    rng = np.random.default_rng(seed)
    mus = rng.normal(size=(k, p))
    if duplicate and k > 1:  # the loop often returns the same policy twice
        mus[-1] = mus[0]
    mu_e = rng.normal(size=p) * rng.uniform(0, 3)
    lam = mixture_weights(mus, mu_e)
    _, nearest = _wolfe(mus - mu_e)
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0, abs=1e-12)
    # the nearest point of the hull is unique (the weights need not be)
    np.testing.assert_allclose(lam @ mus - mu_e, nearest, atol=1e-8)


def _qp_mixture(mus, mu_e):
    """The simplex QP by cvxpy (Clarabel): the reference the numpy solver replaced."""
    import cvxpy as cp

    lam = cp.Variable(len(mus), nonneg=True)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(mus.T @ lam - mu_e)), [cp.sum(lam) == 1])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return np.asarray(lam.value)


def _assert_kkt(lam, mus, mu_e):
    """Optimality on the simplex: with x = lam @ mus - mu_E, every (mu_j - mu_E) . x is at
    least x . x, with equality on the support."""
    x = lam @ mus - mu_e
    g = (mus - mu_e) @ x
    scale = max(1.0, float(np.max(np.sum((mus - mu_e) ** 2, axis=1))))
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(g >= x @ x - 1e-9 * scale)
    assert np.all(np.abs(g[lam > 1e-9] - x @ x) <= 1e-9 * scale)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(2, 41),
    st.integers(1, 25),
    st.sampled_from(["normal", "duplicates", "collinear", "scaled"]),
)
def test_mixture_weights_match_the_cvxpy_qp(seed, k, p, kind):
    """The numpy solver against the QP it replaced: same objective (to the QP's tolerance)
    on any instance, same weights where the minimiser is unique, and the KKT conditions."""
    rng = np.random.default_rng(seed)
    mus = rng.normal(size=(k, p))
    if kind == "duplicates":  # the loop often returns the same policy again
        mus[k // 2 :] = mus[: k - k // 2]
    elif kind == "collinear":
        mus = rng.normal(size=(k, 1)) * rng.normal(size=p)
    elif kind == "scaled":  # feature expectations of 1 / (1 - gamma)
        mus = mus * 100 + 50
    mu_e = mus.mean(axis=0) + rng.normal(size=p) * rng.uniform(0, 3) * mus.std()
    lam = mixture_weights(mus, mu_e)
    _assert_kkt(lam, mus, mu_e)
    ref = _qp_mixture(mus, mu_e)
    scale = max(1.0, float(np.abs(mus).max()))
    got_obj, ref_obj = np.linalg.norm(lam @ mus - mu_e), np.linalg.norm(ref @ mus - mu_e)
    assert got_obj <= ref_obj + 1e-6 * scale
    assert ref_obj <= got_obj + 1e-4 * scale
    if kind == "normal" and k <= p:  # affinely independent points: unique weights
        sv = np.linalg.svd(mus[1:] - mus[0], compute_uv=False)
        assume(sv.min() > 1e-2 * sv.max())
        np.testing.assert_allclose(lam, ref, atol=1e-4)


def test_mixture_weights_hand_made():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    # inside the hull: objective 0
    lam = mixture_weights(square, np.array([0.5, 1.5]))
    assert np.linalg.norm(lam @ square - [0.5, 1.5]) <= 1e-12
    # outside, nearest an edge: the foot of the perpendicular, weights on that edge only
    lam = mixture_weights(square, np.array([3.0, 0.5]))
    np.testing.assert_allclose(lam, [0.0, 0.75, 0.25, 0.0], atol=1e-12)
    # outside, nearest a vertex: that vertex alone
    lam = mixture_weights(square, np.array([5.0, 6.0]))
    np.testing.assert_allclose(lam, [0.0, 0.0, 1.0, 0.0], atol=1e-12)
    # at a vertex given twice: the weights on the copies sum to 1
    twice = np.vstack([square, square[1]])
    lam = mixture_weights(twice, square[1])
    assert lam[1] + lam[4] == pytest.approx(1.0, abs=1e-12)


def test_mixture_weights_reject_nan():
    with pytest.raises(DataError, match="finite"):
        mixture_weights(np.array([[0.0, np.nan], [1.0, 1.0]]), np.zeros(2))


def test_mixture_weights_need_no_cvxpy():
    """The mixture is numpy: cvxpy (seconds to import) stays for the max-margin SOCP."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from lstdmu.irl import mixture_weights\n"
        "mixture_weights(np.eye(3), np.ones(3))\n"
        "assert 'cvxpy' not in sys.modules, 'cvxpy imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_result_solves_the_mixture_once(monkeypatch):
    from lstdmu.irl import abbeel_ng

    calls = []
    real = abbeel_ng.mixture_weights
    monkeypatch.setattr(abbeel_ng, "mixture_weights", lambda *a: calls.append(1) or real(*a))
    mus = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    records = [abbeel_ng.IterationRecord(i, ConstantPolicy(0), m, 0.0) for i, m in enumerate(mus)]
    result = abbeel_ng.ApprenticeshipResult(np.array([3.0, 3.0]), records, False, 1.0)
    assert calls == []  # nothing until asked
    first = result.mixture_weights()
    np.testing.assert_allclose(result.mixture().weights, first)
    assert len(calls) == 1
    records[0].mu = np.array([3.0, 3.0])  # the records changed: solved again
    np.testing.assert_allclose(result.mixture_weights(), [1.0, 0.0, 0.0], atol=1e-12)
    assert len(calls) == 2


@pytest.mark.parametrize("method", ["projection", "max_margin"])
def test_exact_loop_reaches_small_true_error(grid, method):
    """Abbeel & Ng's guarantee: exact mu and exact solver drive the error below 0.1 in 40."""
    eye = np.eye(25)
    est = ExactEstimator(grid["P"], grid["term"], eye, gamma=0.9, start_distribution=grid["d0"])
    solver = ValueIterationSolver(grid["P"], grid["term"], eye, gamma=0.9)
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
    d_e = lstdmu.interaction.rollouts.simulate(
        grid["env"], grid["expert"], n_episodes=100, horizon=20, seed=rng
    )
    phi = Tabular(25)
    sa = StateAction(phi, 4)
    truth = ExactEstimator(
        grid["P"], grid["term"], np.eye(25), gamma=0.9, start_distribution=grid["d0"], horizon=20
    )
    learner = ApprenticeshipLearner(
        LSTDEstimator(phi, phi, sa, gamma=0.9, data=d_e),
        LSPISolver(d_e, sa, gamma=0.9),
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
    mc = MonteCarloEstimator(grid["env"], phi, gamma=0.9, n_rollouts=3000, horizon=20, seed=rng)
    exact_h = ExactEstimator(
        grid["P"], grid["term"], np.eye(25), gamma=0.9, start_distribution=grid["d0"], horizon=20
    )
    target = exact_h.policy(grid["expert"])
    assert np.linalg.norm(mc.expert(None, grid["expert"]) - target) < 0.05
    d_e = lstdmu.interaction.rollouts.simulate(
        grid["env"], grid["expert"], n_episodes=3000, horizon=20, seed=rng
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
    d = lstdmu.interaction.rollouts.simulate(
        grid["env"], mix, n_episodes=2000, horizon=5, seed=np.random.default_rng(0)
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


def _quality_grid_batch(grid, seed: int, n_episodes: int):
    """The quality benchmark's GridWorld batch (``benchmarks/quality/gridworld.py``):
    ``n_episodes`` expert episodes of 20 steps and 200 uniform walks of 10 steps from
    random non-goal cells, from one seeded Generator."""
    from lstdmu.data import concatenate
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.interaction.rollouts import simulate
    from lstdmu.irl import BatchProblem
    from lstdmu.policies import UniformPolicy

    rng = np.random.default_rng(derive_seed(seed, "quality-gridworld-data"))
    expert = simulate(grid["env"], grid["expert"], n_episodes=n_episodes, horizon=20, seed=rng)
    walks = simulate(grid["env"], UniformPolicy(4), n_episodes=200, horizon=10, seed=rng,
                     start_observations=np.flatnonzero(~grid["term"]))  # fmt: skip
    return BatchProblem(expert=expert, data=concatenate([expert, walks]), phi=Tabular(25),
                        psi_sa=StateAction(Tabular(25), 4), gamma=0.9, ridge=0.1,
                        lspi_eps=0.01, lspi_max_iter=20)  # fmt: skip


def test_tabular_default_step_survives_the_ten_iteration_cap(grid):
    """Issue 21's GridWorld regression (seed 7, 10 expert episodes, 10 iterations): the
    projection loop's policies all stay short of the goal but one (exact value <= 0.07,
    the expert's 0.40), so its pick fails; the tabular default below 20 iterations,
    max-margin, gets the expert's value (benchmarks/GRID21.md)."""
    problem = _quality_grid_batch(grid, 7, 10)
    truth = ExactEstimator(grid["P"], grid["term"], np.eye(25), gamma=0.9,
                           start_distribution=grid["d0"], horizon=20)  # fmt: skip

    def value(policy):
        return float(grid["R"] @ truth.policy(policy))

    expert = value(grid["expert"])
    default = ApprenticeshipLearner.from_problem(problem, eps=0.01, max_iter=10,
                                                 record_picks=False)  # fmt: skip
    assert default.method == "max_margin"
    many = ApprenticeshipLearner.from_problem(problem, max_iter=40)  # learn's default
    assert many.method == "projection"
    assert value(default.fit(problem.expert).policy_) >= expert - 0.01
    proj = ApprenticeshipLearner.from_problem(problem, method="projection", eps=0.01,
                                              max_iter=10, record_picks=False)  # fmt: skip
    proj.fit(problem.expert)
    assert max(value(r.policy) for r in proj.result_.records) < 0.1 < expert


def test_vector_states_keep_the_projection_step():
    from lstdmu.features import RBF
    from lstdmu.irl import BatchProblem
    from lstdmu.testing import pendulum_transitions

    data = pendulum_transitions(300, 0)
    rbf = RBF.from_bounds(np.array([-1.5, -3.0]), np.array([1.5, 3.0]), 2)
    problem = BatchProblem(expert=data[:50], data=data, phi=rbf, psi_sa=StateAction(rbf, 3),
                           gamma=0.9)  # fmt: skip
    assert ApprenticeshipLearner.from_problem(problem).method == "projection"
    given = ApprenticeshipLearner.from_problem(problem, method="max_margin")
    assert given.method == "max_margin"
