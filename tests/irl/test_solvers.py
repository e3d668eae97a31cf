"""The batch MDP solvers (FQI, kernel) against exact answers on finite MDPs, and by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import lstdmu
from lstdmu import DataError, exact, registry
from lstdmu.features import RBF, StateAction, Tabular
from lstdmu.irl import (
    SOLVERS,
    ApprenticeshipLearner,
    BatchProblem,
    FQISolver,
    KernelSolver,
    LSPISolver,
    ValueIterationSolver,
    make_solver,
)
from lstdmu.irl.solvers import transition_rewards
from lstdmu.policies.nonparametric import KernelQPolicy, TreeQPolicy
from lstdmu.policies.rewards import LinearReward
from lstdmu.policies.serialize import load_policy, save_policy
from lstdmu.td.lstd import prepare


def _sampled_batch(m, n_per_pair: int, rng: np.random.Generator) -> lstdmu.Transitions:
    """``n_per_pair`` sampled transitions from every non-terminal (s, a)."""
    s_list, a_list, s2_list = [], [], []
    for s in np.flatnonzero(~m.terminal):
        for a in range(m.n_actions):
            s2 = rng.choice(m.n_states, size=n_per_pair, p=m.p[s, a])
            s_list += [s] * n_per_pair
            a_list += [a] * n_per_pair
            s2_list += list(s2)
    s2 = np.array(s2_list, dtype=np.int64)
    return lstdmu.Transitions(
        observations=np.array(s_list, dtype=np.int64),
        actions=np.array(a_list, dtype=np.int64),
        next_observations=s2,
        terminations=m.terminal[s2],
        truncations=np.zeros(len(s2), dtype=bool),
    )


def _empirical_optimum(batch, n_states, n_actions, rewards, gamma, terminal):
    """Q* of the batch's empirical MDP by plain value iteration: ``P_hat`` from counts; a
    terminal state's value is its reward (counted once)."""
    p_hat = np.zeros((n_states, n_actions, n_states))
    for s, a, s2 in zip(batch.observations, batch.actions, batch.next_observations, strict=True):
        p_hat[s, a, s2] += 1.0
    totals = p_hat.sum(axis=2, keepdims=True)
    p_hat = np.divide(p_hat, totals, out=np.zeros_like(p_hat), where=totals > 0)
    v = np.where(terminal, rewards, 0.0)
    for _ in range(5000):
        q = np.zeros((n_states, n_actions))
        for s in range(n_states):
            for a in range(n_actions):
                q[s, a] = rewards[s] + gamma * sum(
                    p_hat[s, a, s2] * v[s2] for s2 in range(n_states)
                )
        v_new = np.where(terminal, rewards, q.max(axis=1))
        if np.max(np.abs(v_new - v)) < 1e-13:
            break
        v = v_new
    return q


def _gap(q: np.ndarray) -> np.ndarray:
    top = np.sort(q, axis=1)
    return top[:, -1] - top[:, -2]


@settings(max_examples=30, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_kernel_solver_is_the_empirical_mdps_optimal_policy(data, seed, draw_mdp):
    m = draw_mdp(data)
    batch = _sampled_batch(m, 4, np.random.default_rng(seed))
    r_s = m.phi[:, 0]
    reward = LinearReward(r_s, Tabular(m.n_states))  # R(s) = r_s[s]
    q = _empirical_optimum(batch, m.n_states, m.n_actions, r_s, m.gamma, m.terminal)
    live = ~m.terminal
    assume(np.all(_gap(q[live]) > 1e-6))
    pol = KernelSolver(batch, m.n_actions, gamma=m.gamma, n_states=m.n_states).solve(reward)
    np.testing.assert_array_equal(pol.table[live], q[live].argmax(axis=1))


@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_kernel_solver_on_the_model_batch_is_value_iteration(data, draw_mdp):
    # the model written as a weighted batch: its empirical MDP is the MDP itself
    m = draw_mdp(data)
    batch = exact.model_transitions(m.p, m.terminal)
    r_s = m.phi[:, 0]
    _, q, best = exact.value_iteration(m.p, r_s, m.gamma, m.terminal)
    live = ~m.terminal
    assume(np.all(_gap(q[live]) > 1e-6))
    pol = KernelSolver(batch, m.n_actions, gamma=m.gamma, n_states=m.n_states).solve(
        LinearReward(r_s, Tabular(m.n_states))
    )
    np.testing.assert_array_equal(pol.table[live], best[live])


@settings(max_examples=3, deadline=None)
@given(
    data=st.data(),
    model=st.sampled_from(["per_action", "joint"]),
    structure=st.sampled_from(["frozen", "regrown"]),
)
def test_fqi_recovers_the_optimal_policy_where_the_gaps_are_clear(data, model, structure, draw_mdp):
    # tabular states: each fully grown tree's leaf is one state, so each regression (or
    # refresh of a frozen structure's leaves) is the exact Bellman backup of the model
    # batch; 40 iterations at gamma 0.4 converge
    m = draw_mdp(data)
    batch = exact.model_transitions(m.p, m.terminal)
    r_s = m.phi[:, 0]
    _, q, best = exact.value_iteration(m.p, r_s, 0.4, m.terminal)
    live = ~m.terminal
    assume(np.all(_gap(q[live]) > 1e-3))
    solver = FQISolver(
        batch, m.n_actions, gamma=0.4, n_estimators=1, early_estimators=1, max_iter=40,
        tol=0.0, min_samples_leaf=1, model=model, rng=1, structure=structure,
    )  # fmt: skip
    pol = solver.solve(LinearReward(r_s, Tabular(m.n_states)))
    states = np.flatnonzero(live)
    np.testing.assert_array_equal(pol(states.astype(np.float64)[:, None]), best[live])
    np.testing.assert_allclose(pol.q_values(states[:, None].astype(float)), q[live], atol=1e-9)


def _continuous_batch(n: int, seed: int) -> lstdmu.Transitions:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, size=(n, 2))
    a = rng.integers(0, 2, size=n)
    x2 = np.clip(x + np.where(a[:, None] == 1, 0.1, -0.1) + rng.normal(0, 0.02, (n, 2)), -1, 1)
    term = np.abs(x2[:, 0]) > 0.95
    return lstdmu.Transitions(
        observations=x, actions=a, next_observations=x2, terminations=term,
        truncations=np.zeros(n, dtype=bool),
    )  # fmt: skip


def _reward(obs: np.ndarray) -> np.ndarray:
    return -np.abs(np.atleast_2d(obs)[:, 0])


def test_tree_policy_predicts_as_scikit_learn():
    from sklearn.ensemble import ExtraTreesRegressor

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(300, 3)), rng.normal(size=300)
    model = ExtraTreesRegressor(7, min_samples_leaf=3, random_state=0).fit(x, y)
    pol = TreeQPolicy.from_sklearn([model, model], n_actions=2, n_inputs=3, mode="per_action")
    xt = rng.normal(size=(50, 3))
    np.testing.assert_allclose(pol.q_values(xt)[:, 1], model.predict(xt), rtol=1e-12)


@pytest.mark.parametrize("name", ["fqi", "kernel"])
def test_batch_solvers_are_deterministic_and_save(name, tmp_path):
    batch = _continuous_batch(400, 1)
    sa = StateAction(RBF.from_data(batch.observations, 3), 2)
    opts = {"n_estimators": 5, "max_iter": 10, "rng": 3} if name == "fqi" else {"k": [3, 8]}
    a = make_solver(name, batch, psi_sa=sa, gamma=0.8, **opts).solve(_reward)
    b = make_solver(name, batch, psi_sa=sa, gamma=0.8, **opts).solve(_reward)
    probe = np.random.default_rng(2).uniform(-1, 1, size=(200, 2))
    np.testing.assert_array_equal(a.q_values(probe), b.q_values(probe))
    save_policy(a, tmp_path / "p")
    back = load_policy(tmp_path / "p")
    assert type(back) is type(a)
    np.testing.assert_array_equal(back(probe), a(probe))
    np.testing.assert_allclose(back.q_values(probe), a.q_values(probe), rtol=1e-12)


def test_kernel_validation_table_and_choice():
    batch = _continuous_batch(300, 4)
    solver = KernelSolver(batch, 2, gamma=0.8, k=[2, 6], bandwidth=[None, 0.5])
    pol = solver.solve(_reward)
    assert isinstance(pol, KernelQPolicy)
    assert len(solver.validation_) == 4
    best = min(solver.validation_, key=lambda r: r["bellman_mse"])
    assert (solver.k_, solver.bandwidth_) == (best["k"], best["bandwidth"])
    assert (pol.k, pol.bandwidth) == (best["k"], best["bandwidth"])


def test_transition_rewards_count_the_terminal_reward_once():
    batch = _continuous_batch(50, 5)
    assert batch.terminations.any()
    r = transition_rewards(batch, _reward, 0.8)
    want = _reward(batch.observations) + 0.8 * batch.terminations * _reward(batch.next_observations)
    np.testing.assert_allclose(r, want)


def test_kernel_q_is_the_fixed_point_on_the_batch():
    # q_t = r_t + gamma alive_t max_a Q(s'_t, a), Q read through the saved policy
    batch = _continuous_batch(200, 6)
    solver = KernelSolver(batch, 2, gamma=0.7, k=4, bandwidth=0.7, tol=1e-13)
    pol = solver.solve(_reward)
    r = transition_rewards(batch, _reward, 0.7)
    v = pol.q_values(batch.next_observations).max(axis=1)
    np.testing.assert_allclose(pol.q, r + 0.7 * ~batch.terminations * v, atol=1e-9)


def test_make_solver_names_the_choices():
    batch = _continuous_batch(50, 7)
    sa = StateAction(RBF.from_data(batch.observations, 2), 2)
    # the built-ins (a test module may have registered its own: test_plugins' "mine")
    assert {"lspi", "fqi", "kernel", "value-iteration"} <= set(SOLVERS)
    assert all(
        SOLVERS[n].__module__ != "lstdmu.irl.solvers"
        for n in set(SOLVERS) - {"lspi", "fqi", "kernel", "value-iteration"}
    )
    registry.register("solver", "later")(LSPISolver)  # a live view: what registers later shows
    try:
        assert SOLVERS["later"] is LSPISolver
        assert isinstance(make_solver("later", batch, psi_sa=sa, gamma=0.9), LSPISolver)
    finally:
        registry.unregister("solver", "later")
    assert "later" not in SOLVERS
    assert SOLVERS["value-iteration"] is ValueIterationSolver
    known = r"expected one of \['fqi', 'kernel', 'lspi'[^]]*\], got 'dqn'"  # + test_plugins' 'mine'
    with pytest.raises(DataError, match=known):
        make_solver("dqn", batch, psi_sa=sa, gamma=0.9)
    with pytest.raises(DataError, match=r"got 'value-iteration' \(value iteration needs a finite"):
        make_solver("value-iteration", batch, psi_sa=sa, gamma=0.9)  # no batch solver
    with pytest.raises(DataError, match=r"solver 'fqi': expected Transitions, got a PreparedData"):
        make_solver("fqi", prepare(batch, sa), psi_sa=sa, gamma=0.9)
    with pytest.raises(DataError, match=r"solver 'fqi': expected options among .*got 'k'"):
        make_solver("fqi", batch, psi_sa=sa, gamma=0.9, k=3)
    with pytest.raises(DataError, match=r"FQISolver.model: expected one of"):
        make_solver("fqi", batch, psi_sa=sa, gamma=0.9, model="forest")
    with pytest.raises(DataError, match=r"KernelSolver.k: expected an integer >= 1"):
        make_solver("kernel", batch, psi_sa=sa, gamma=0.9, k=0)
    assert isinstance(make_solver("lspi", batch, psi_sa=sa, gamma=0.9, eps=0.1), LSPISolver)
    with pytest.raises(DataError, match="expected one of"):
        BatchProblem(expert=batch, data=batch, phi=sa.base, psi_sa=sa, gamma=0.9, solver="x")


@pytest.mark.filterwarnings("ignore::lstdmu.irl.UnboundedEstimateWarning")
@pytest.mark.parametrize("name", ["lspi", "fqi", "kernel"])
def test_algorithms_take_the_problems_solver(name):
    batch = _continuous_batch(300, 8)
    phi = RBF.from_data(batch.observations, 2)
    sa = StateAction(phi, 2)
    options = {"n_estimators": 3, "max_iter": 5} if name == "fqi" else None
    problem = BatchProblem(
        expert=batch[:60], data=batch, phi=phi, psi_sa=sa, gamma=0.8, solver=name,
        solver_options=options,
    )  # fmt: skip
    learner = ApprenticeshipLearner.from_problem(problem, max_iter=2, estimator="lstd")
    want = {"lspi": LSPISolver, "fqi": FQISolver, "kernel": KernelSolver}[name]
    assert isinstance(learner.solver, want)
    learner.fit(batch[:60])
    assert learner.policy_(batch.observations[:5]).shape == (5,)


@settings(max_examples=20, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_kernel_solver_self_loop_and_state_action_forms_are_exact(data, seed, draw_mdp):
    # SCIRL's and MWAL's self-loop goal, and CSI's R(s, a), against value iteration
    from lstdmu.irl import ValueIterationSolver
    from lstdmu.irl.csi import value_iteration_sa
    from lstdmu.irl.scirl import solve_self_loop

    m = draw_mdp(data)
    batch = exact.model_transitions(m.p, m.terminal)
    live = ~m.terminal
    solver = KernelSolver(batch, m.n_actions, gamma=m.gamma, n_states=m.n_states)
    reward = LinearReward(m.phi[:, 0], Tabular(m.n_states))
    model = ValueIterationSolver(m.p, m.terminal, np.eye(m.n_states), gamma=m.gamma)
    p = m.p.copy()
    idx = np.flatnonzero(m.terminal)
    p[idx] = 0.0
    p[idx, :, idx] = 1.0
    _, q_loop, _ = exact.value_iteration(p, m.phi[:, 0], m.gamma, np.zeros(m.n_states, bool))
    r_sa = np.random.default_rng(seed).uniform(-1, 1, size=(m.n_states, m.n_actions))
    _, q_sa, best_sa = value_iteration_sa(m.p, r_sa, m.gamma, m.terminal)
    assume(np.all(_gap(q_loop[live]) > 1e-6) and np.all(_gap(q_sa[live]) > 1e-6))
    want = solve_self_loop(model, reward)
    np.testing.assert_array_equal(solver.solve_self_loop(reward).table[live], want.table[live])
    got = solver.solve_state_action(lambda s, a: r_sa[np.asarray(s), np.asarray(a)])
    np.testing.assert_array_equal(got.table[live], best_sa[live])


@settings(max_examples=5, deadline=None)
@given(data=st.data(), model=st.sampled_from(["per_action", "joint"]))
def test_fqi_frozen_structure_reaches_q_star_at_a_long_horizon(data, model, draw_mdp):
    # gamma 0.9: the horizon's 66 backups, 6 of them regressions and the rest refreshes
    # of the leaves, give Q* itself once the last grown trees separate every pair
    m = draw_mdp(data)
    batch = exact.model_transitions(m.p, m.terminal)
    r_s = m.phi[:, 0]
    _, q, best = exact.value_iteration(m.p, r_s, 0.9, m.terminal)
    live = ~m.terminal
    assume(np.all(_gap(q[live]) > 1e-3))
    solver = FQISolver(batch, m.n_actions, gamma=0.9, n_estimators=2, tol=0.0,
                       min_samples_leaf=1, model=model, rng=2, max_iter=400)  # fmt: skip
    pol = solver.solve(LinearReward(r_s, Tabular(m.n_states)))
    assert 1 <= solver.n_grown_ <= 6
    states = np.flatnonzero(live)
    np.testing.assert_array_equal(pol(states.astype(np.float64)[:, None]), best[live])
    np.testing.assert_allclose(pol.q_values(states[:, None].astype(float)), q[live], atol=1e-9)


def test_fqi_leaf_refresh_is_the_forests_own_fit():
    # the leaves' weighted means of the targets the trees were grown on are their values
    from sklearn.ensemble import ExtraTreesRegressor

    from lstdmu.irl.solvers import _Leaves

    rng = np.random.default_rng(3)
    x, y, w = rng.normal(size=(400, 3)), rng.normal(size=400), rng.uniform(0.5, 2, 400)
    model = ExtraTreesRegressor(6, min_samples_leaf=4, random_state=0).fit(x, y, sample_weight=w)
    probe = rng.normal(size=(50, 3))
    leaves = _Leaves(model, x, w, [probe])
    want = model.predict(probe)
    leaves.values[:] = 0.0
    leaves.refresh(y)
    np.testing.assert_allclose(leaves.predict(0), want, rtol=1e-10)
    # new targets: the refreshed trees predict the leaf means of the new targets
    y2 = y**2
    leaves.refresh(y2)
    leaves.write_back()
    idx = model.apply(x)
    for t, est in enumerate(model.estimators_):
        leaf = idx[:, t] == idx[0, t]
        got = est.predict(x[:1])[0]
        assert got == pytest.approx(np.sum(w[leaf] * y2[leaf]) / np.sum(w[leaf]), rel=1e-10)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(5, 300), trees=st.integers(1, 8),
       leaf=st.integers(1, 6))  # fmt: skip
def test_fqi_unweighted_refresh_equals_the_bincount_sums_bit_for_bit(seed, n, trees, leaf):
    # the sparse product adds each leaf's targets in the bincount's order: the same bits
    from sklearn.ensemble import ExtraTreesRegressor

    from lstdmu.irl.solvers import _Leaves

    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(n, 3)), rng.normal(size=n)
    model = ExtraTreesRegressor(trees, min_samples_leaf=leaf, random_state=seed).fit(x, y)
    leaves = _Leaves(model, x, None, [x[:3]])
    assert leaves.sums is not None
    for targets in (y, rng.normal(scale=1e3, size=n), np.exp(rng.normal(size=n) * 5)):
        leaves.refresh(targets)
        num = np.bincount(leaves.index, weights=np.ones(n * trees) * np.repeat(targets, trees),
                          minlength=leaves.n_nodes)  # fmt: skip
        want = leaves.values.copy()
        want[leaves.leaf] = num[leaves.leaf] / leaves.den[leaves.leaf]
        np.testing.assert_array_equal(leaves.values, want)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(5, 300), trees=st.integers(1, 40))
def test_fqi_leaf_predictions_equal_the_forests_leaf_means_bit_for_bit(seed, n, trees):
    # the mean over the leaves scikit-learn's apply gives ((queries, trees), F-ordered)
    from sklearn.ensemble import ExtraTreesRegressor

    from lstdmu.irl.solvers import _Leaves

    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(n, 3)), rng.normal(size=n)
    model = ExtraTreesRegressor(trees, min_samples_leaf=2, random_state=seed).fit(x, y)
    probe = rng.normal(size=(57, 3))
    leaves = _Leaves(model, x, None, [probe])
    leaves.refresh(np.exp(rng.normal(size=n) * 4))
    want = leaves.values[model.apply(probe) + leaves.offsets].mean(axis=1)
    np.testing.assert_array_equal(leaves.predict(0), want)


def test_fqi_grows_at_most_grows_times_and_settles():
    batch = _continuous_batch(300, 9)
    solver = FQISolver(batch, 2, gamma=0.8, n_estimators=4, grows=3, rng=0)
    solver.solve(_reward)
    assert solver.n_grown_ == 3
    assert solver.n_iterations_ <= math.ceil(math.log(1e-3) / math.log(0.8))
    regrown = FQISolver(batch, 2, gamma=0.8, n_estimators=4, structure="regrown", max_iter=7)
    regrown.solve(_reward)
    assert regrown.n_grown_ == 7
    with pytest.raises(DataError, match=r"FQISolver.structure: expected one of"):
        FQISolver(batch, 2, gamma=0.8, structure="fixed")


@pytest.mark.filterwarnings("ignore::lstdmu.irl.UnboundedEstimateWarning")
def test_final_solver_re_solves_the_picked_reward():
    # the policy handed over is the final solver's for the loop's picked reward
    batch = _continuous_batch(300, 10)
    phi = RBF.from_data(batch.observations, 2)
    sa = StateAction(phi, 2)
    problem = BatchProblem(expert=batch[:80], data=batch, phi=phi, psi_sa=sa, gamma=0.8)
    plain = ApprenticeshipLearner.from_problem(problem, max_iter=3).fit(batch[:80])
    assert plain.final_solver is None and plain.policy_ is plain.loop_policy_
    final = ApprenticeshipLearner.from_problem(
        problem,
        max_iter=3,
        final_solver="kernel",
        final_solver_options={"k": 5},
        final_rule="always",
    ).fit(batch[:80])
    assert final.final_ == {"kept": "final", "rule": "always", "solver": "KernelSolver"}
    assert isinstance(final.final_solver, KernelSolver) and final.final_solver.k == 5
    np.testing.assert_array_equal(final.reward_.theta, plain.reward_.theta)
    want = KernelSolver(batch, 2, gamma=0.8, k=5).solve(final.reward_)
    probe = np.random.default_rng(0).uniform(-1, 1, size=(100, 2))
    np.testing.assert_array_equal(final.policy_(probe), want(probe))
    np.testing.assert_array_equal(final.loop_policy_(probe), plain.policy_(probe))


def test_final_solver_names_and_defaults():
    from lstdmu.irl.final import (
        DEFAULT_FINAL_SOLVER,
        default_final_solver,
        make_final_solver,
        resolve_final_solver,
    )

    batch = _continuous_batch(60, 11)
    phi = RBF.from_data(batch.observations, 2)
    problem = BatchProblem(expert=batch, data=batch, phi=phi, psi_sa=StateAction(phi, 2),
                           gamma=0.8, ridge=0.5)  # fmt: skip
    assert default_final_solver(phi) == "fqi" and default_final_solver(Tabular(4)) is None
    assert resolve_final_solver("auto", phi) == "fqi"
    assert resolve_final_solver("auto", Tabular(4)) is None
    assert resolve_final_solver("none", phi) is None and make_final_solver(problem, None) is None
    assert make_final_solver(problem, DEFAULT_FINAL_SOLVER) is None  # QUALITY21.md: no re-solve
    assert isinstance(make_final_solver(problem, "auto"), FQISolver)
    lspi_final = make_final_solver(problem, "lspi")
    assert isinstance(lspi_final, LSPISolver) and lspi_final.ridge == 0.5
    with pytest.raises(DataError, match=r"final_solver: expected one of .*got 'dqn'"):
        make_final_solver(problem, "dqn")
    with pytest.raises(DataError, match=r"final_solver_options: expected none"):
        make_final_solver(problem, "none", {"k": 3})
    with pytest.raises(DataError, match=r"solver 'fqi': expected options among .*got 'k'"):
        ApprenticeshipLearner.from_problem(problem, final_solver="fqi",
                                           final_solver_options={"k": 3})  # fmt: skip


def test_keep_final_keeps_the_policy_that_agrees_more_with_the_expert():
    from lstdmu.irl.final import keep_final
    from lstdmu.policies import ConstantPolicy

    batch = _continuous_batch(100, 12)
    expert = batch.replace(actions=(batch.observations[:, 0] > 0.3).astype(np.int64))
    ones, zeros = ConstantPolicy(1, n_actions=2), ConstantPolicy(0, n_actions=2)
    share_one = float(np.mean(expert.actions == 1))
    assert share_one < 0.5  # so the constant 0 agrees more often
    got = keep_final(zeros, ones, expert, "agreement")
    assert got["kept"] == "loop"
    assert got["agreement_loop"] == pytest.approx(1 - share_one)
    assert got["agreement_final"] == pytest.approx(share_one)
    assert keep_final(ones, zeros, expert, "agreement")["kept"] == "final"
    assert keep_final(ones, ones, expert, "agreement")["kept"] == "final"  # a tie: the final one
    assert keep_final(zeros, ones, expert, "always")["kept"] == "final"
    assert keep_final(zeros, ones, None, "agreement")["kept"] == "final"
    with pytest.raises(DataError, match=r"final_rule: expected one of"):
        keep_final(zeros, ones, expert, "best")


def test_keep_final_by_estimate_keeps_the_policy_nearer_mu_expert():
    from lstdmu.irl.final import keep_final

    class Estimates:  # mu of each policy by name
        def policy(self, policy):
            return {"near": np.array([1.0, 0.9]), "far": np.array([0.0, 0.0])}[policy]

    mu_e = np.array([1.0, 1.0])
    got = keep_final("far", "near", None, "estimate", estimator=Estimates(), mu_expert=mu_e)
    assert got["kept"] == "final"
    assert got["error_final"] == pytest.approx(0.1)
    assert got["error_loop"] == pytest.approx(np.sqrt(2))
    got = keep_final("near", "far", None, "estimate", estimator=Estimates(), mu_expert=mu_e)
    assert got["kept"] == "loop"
    with pytest.raises(DataError, match=r"final_rule 'estimate': expected the loop's estimator"):
        keep_final("near", "far", None, "estimate")


def _chain_problem(gamma: float):
    """A deterministic 6-state chain (action 1 right, 0 left; the right end absorbing), its
    model as a weighted batch, and an expert that always goes right (3 episodes from 0)."""
    n = 6
    p = np.zeros((n, 2, n))
    for s in range(n):
        p[s, 0, max(s - 1, 0)] = p[s, 1, min(s + 1, n - 1)] = 1.0
    terminal = np.arange(n) == n - 1
    s = np.arange(n - 1)
    one = lstdmu.Transitions(observations=s, actions=np.ones(n - 1, dtype=np.int64),
                             next_observations=s + 1, terminations=s + 1 == n - 1,
                             truncations=np.zeros(n - 1, dtype=bool))  # fmt: skip
    expert = lstdmu.concatenate([one] * 3)
    phi = Tabular(n)
    problem = BatchProblem(expert=expert, data=exact.model_transitions(p, terminal), phi=phi,
                           psi_sa=StateAction(phi, 2), gamma=gamma)  # fmt: skip
    return problem, p, terminal


def _chain_learner(gamma: float, max_iter: int, rule: str | None = "agreement"):
    problem, p, terminal = _chain_problem(gamma)
    learner = ApprenticeshipLearner.from_problem(  # the cases below are projection's loops
        problem, method="projection", max_iter=max_iter, final_solver="kernel",
        final_solver_options={"n_states": 6}, **({} if rule is None else {"final_rule": rule}),
    ).fit(problem.expert)  # fmt: skip
    # the learnt reward's own optimum (the kernel solver on the model batch is exact)
    _, _, best = exact.value_iteration(p, learner.reward_.theta, gamma, terminal)
    return learner, problem.expert, best


@pytest.mark.filterwarnings("ignore::lstdmu.RidgeDominatesWarning")
def test_final_re_solve_that_disagrees_with_the_expert_is_refused():
    # gamma 0.9: the learnt reward's exact optimum turns back at cell 2 (2 of the 5 expert
    # actions) where the loop's LSPI pick goes right everywhere: the loop's is kept
    learner, expert, best = _chain_learner(0.9, 5)
    states = expert.observations[:5]
    want_final = float(np.mean(best[states] == 1))
    assert want_final == pytest.approx(0.4)
    np.testing.assert_array_equal(learner.loop_policy_(states), np.ones(5))
    assert learner.final_ == {"kept": "loop", "rule": "agreement", "agreement_loop": 1.0,
                              "agreement_final": want_final, "solver": "KernelSolver"}  # fmt: skip
    assert learner.policy_ is learner.loop_policy_


@pytest.mark.filterwarnings("ignore::lstdmu.RidgeDominatesWarning")
def test_final_re_solve_that_agrees_with_the_expert_is_kept():
    # gamma 0.8, 3 iterations: the exact optimum and the loop's pick both go right on
    # cells 0-3 and turn at 4; a tie hands over the re-solve, the optimum itself
    learner, expert, best = _chain_learner(0.8, 3)
    states = expert.observations[:5]
    share = float(np.mean(best[states] == 1))
    assert share == pytest.approx(0.8)
    assert learner.final_ == {"kept": "final", "rule": "agreement", "agreement_loop": share,
                              "agreement_final": share, "solver": "KernelSolver"}  # fmt: skip
    assert learner.policy_ is not learner.loop_policy_
    np.testing.assert_array_equal(learner.policy_.table[:5], best[:5])


@pytest.mark.filterwarnings("ignore::lstdmu.RidgeDominatesWarning")
def test_final_rule_estimate_compares_by_the_loops_own_estimate():
    learner, expert, best = _chain_learner(0.9, 5, None)  # the default rule
    assert learner.final_rule == "estimate" and learner.final_["rule"] == "estimate"
    est = learner.estimator.for_expert(expert)
    mu_e = est.expert(expert)
    picked = learner.result_.records[learner.result_.picks[learner.result_.selected]]
    final = learner.final_solver.solve(learner.reward_)
    assert learner.final_["error_loop"] == pytest.approx(picked.estimated_error)
    assert learner.final_["error_final"] == pytest.approx(np.linalg.norm(mu_e - est.policy(final)))
    assert learner.final_["error_final"] > learner.final_["error_loop"]
    assert learner.final_["kept"] == "loop" and learner.policy_ is learner.loop_policy_
