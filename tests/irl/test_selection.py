"""Selection rules on the GridWorld: hand-checkable picks, the learner records every rule's."""

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu.data import Transitions
from lstdmu.errors import DataError
from lstdmu.features import StateAction, Tabular
from lstdmu.irl import (
    DEFAULT_SELECT,
    SELECTION_RULES,
    AgreementRule,
    ApprenticeshipLearner,
    ApprenticeshipResult,
    AveragerEstimator,
    EstimateRule,
    FirstRule,
    IterationRecord,
    LSPISolver,
    LSTDEstimator,
    MixtureRule,
    OPERule,
    SelectionContext,
    action_agreement,
    get_rule,
)
from lstdmu.policies import ConstantPolicy, MixturePolicy
from lstdmu.td import exact
from tests.conftest import GRID_ID
from tests.helpers import grid_data, grid_problem


def _expert_data(grid, n_episodes=20, seed=0):
    """Episodes of the optimal policy from the start cell."""
    return lstdmu.collect(gym.make(GRID_ID), grid.expert, n_episodes=n_episodes, seed=seed)


@pytest.fixture(scope="module")
def case(grid):
    """Three candidates: pi^(0) = always N, pi^(1) = the expert, pi^(2) = always E.

    Hand-set estimates: pi^(2) has the lowest estimated error; mu_E is the exact mu of
    the expert, and mu^(2) is exactly mu_E (so the mixture puts all weight on pi^(2))."""
    phi = np.eye(25)
    mu_true = exact.feature_expectations(grid.p, grid.pi_star, phi, 0.9, grid.terminal)[0]
    records = [
        IterationRecord(0, ConstantPolicy(0), np.zeros(25), 3.0),
        IterationRecord(1, grid.expert, mu_true + 0.5, 2.0),
        IterationRecord(2, ConstantPolicy(2), mu_true.copy(), 1.0),
    ]
    result = ApprenticeshipResult(mu_true, records, converged=False, final_t=1.0)
    # model-weighted data: the tabular averager is exact on it
    batch = exact.model_transitions(grid.p, grid.terminal)
    est = AveragerEstimator(Tabular(25), gamma=0.9, data=batch, start_observations=np.array([0]))
    return result, SelectionContext(_expert_data(grid), est), mu_true


def test_first_and_estimate(case):
    result, ctx, _ = case
    assert FirstRule().pick(result, ctx) == 1
    assert EstimateRule().pick(result, ctx) == 2  # the hand-set lowest estimated error


def test_agreement_picks_the_expert(case, grid):
    result, ctx, _ = case
    scores = AgreementRule().scores(result, ctx)
    assert scores[1, 0] == 1.0  # the expert agrees with itself everywhere
    expert_actions = ctx.expert_data.actions
    assert scores[0, 0] == pytest.approx(np.mean(expert_actions == 0))
    assert scores[2, 0] == pytest.approx(np.mean(expert_actions == 2))
    assert AgreementRule().pick(result, ctx) == 1


class _Scored:
    """A policy with given Q rows per state (to check the log-likelihood tie-break)."""

    def __init__(self, q):
        self.q = np.asarray(q, dtype=float)

    def q_values(self, obs):
        return self.q[np.asarray(obs)]

    def __call__(self, obs):
        return np.argmax(self.q_values(obs), axis=1)


def test_agreement_tie_break_by_log_likelihood():
    data = Transitions(
        observations=np.array([0, 1]),
        actions=np.array([0, 1]),
        next_observations=np.array([1, 0]),
        terminations=np.array([False, False]),
        truncations=np.array([False, True]),
    )
    flat = _Scored([[1.0, 0.0], [0.0, 1.0]])  # agrees on both, softly
    sharp = _Scored([[5.0, 0.0], [0.0, 5.0]])  # agrees on both, confidently
    records = [
        IterationRecord(0, ConstantPolicy(0), np.zeros(1), 0.0),
        IterationRecord(1, flat, np.zeros(1), 0.0),
        IterationRecord(2, sharp, np.zeros(1), 0.0),
    ]
    result = ApprenticeshipResult(np.zeros(1), records, False, 0.0)
    ctx = SelectionContext(data)
    agree, ll = action_agreement(flat, data)
    assert agree == 1.0 and ll == pytest.approx(np.log(np.e / (np.e + 1)))
    assert action_agreement(ConstantPolicy(0), data) == (0.5, pytest.approx(np.nan, nan_ok=True))
    assert AgreementRule().pick(result, ctx) == 2
    # without the expert data the rule cannot run
    with pytest.raises(DataError, match="agreement: expected the expert's transitions"):
        AgreementRule().pick(result, SelectionContext(None))


def test_ope_with_the_exact_averager(case, grid):
    """On model-weighted data the averager is exact: the expert's distance is 0."""
    result, ctx, mu_true = case
    d = OPERule().scores(result, ctx)
    assert d[1] == pytest.approx(0.0, abs=1e-10)
    for j, policy in ((0, ConstantPolicy(0)), (2, ConstantPolicy(2))):
        mu = exact.feature_expectations(grid.p, policy(np.arange(25)), np.eye(25), 0.9,
                                        grid.terminal)[0]  # fmt: skip
        assert d[j] == pytest.approx(np.linalg.norm(mu - mu_true), rel=1e-10)
    assert OPERule().pick(result, ctx) == 1
    with pytest.raises(DataError, match="ope: expected the loop's estimator to hold a batch"):
        OPERule().pick(result, SelectionContext(ctx.expert_data, object()))


def test_ope_builds_an_averager_from_an_lstd_estimator(case, grid):
    result, ctx, _ = case
    t = Tabular(25)
    lstd = LSTDEstimator(t, t, StateAction(t, 4), gamma=0.9, data=ctx.estimator.data,
                         start_observations=np.array([0]))  # fmt: skip
    avg = OPERule().averager(SelectionContext(ctx.expert_data, lstd))
    assert isinstance(avg, AveragerEstimator) and avg.n_actions == 4
    np.testing.assert_allclose(OPERule().scores(result, SelectionContext(None, lstd)),
                               OPERule().scores(result, ctx), atol=1e-10)  # fmt: skip


def test_ope_reads_the_batch_behind_prepared_data(case):
    """from_problem's LSTD-mu shares the solver's prepared batch: ope evaluates on its rows."""
    from lstdmu.td.statistics import prepare

    result, ctx, _ = case
    t = Tabular(25)
    sa = StateAction(t, 4)
    prepared = prepare(ctx.estimator.data, sa)
    assert prepared.source is ctx.estimator.data
    lstd = LSTDEstimator(t, t, sa, gamma=0.9, data=prepared, start_observations=np.array([0]))
    np.testing.assert_allclose(OPERule().scores(result, SelectionContext(None, lstd)),
                               OPERule().scores(result, ctx), atol=1e-10)  # fmt: skip
    # a streamed source keeps no rows: refused by name, as before
    streamed = prepare(iter([ctx.estimator.data]), sa)
    assert streamed.source is None
    lstd = LSTDEstimator(t, t, sa, gamma=0.9, data=streamed, start_observations=np.array([0]))
    with pytest.raises(DataError, match="got PreparedData"):
        OPERule().scores(result, SelectionContext(None, lstd))


def test_from_problem_with_lstd_and_ope_fits(grid):
    problem = grid_problem(grid, 60, 600)
    learner = ApprenticeshipLearner.from_problem(
        problem, estimator="lstd", select="ope", max_iter=3
    ).fit(problem.expert)
    res = learner.result_
    assert res.selected == "ope" and "ope" not in res.pick_errors
    assert learner.policy_ is res.records[res.picks["ope"]].policy


def test_mixture(case):
    result, ctx, _ = case
    rule = MixtureRule()
    np.testing.assert_allclose(rule.weights(result), [0, 0, 1], atol=1e-3)  # cone solver
    assert rule.pick(result, ctx) == 2
    assert isinstance(rule.policy(result, ctx), MixturePolicy)


def test_registry_and_unknown_names():
    assert list(SELECTION_RULES) == ["first", "estimate", "agreement", "ope", "mixture"]
    for name, cls in SELECTION_RULES.items():
        assert cls().name == name and isinstance(get_rule(name), cls)
    rule = AgreementRule(temperature=2.0)
    assert get_rule(rule) is rule
    with pytest.raises(DataError, match=r"expected one of \['agreement', 'estimate', 'first'"):
        get_rule("best")
    with pytest.raises(DataError, match="or an object with name and pick"):
        get_rule(3)


@pytest.mark.parametrize("select", ["first", "estimate", "agreement", "ope", "mixture"])
def test_learner_records_every_pick_and_follows_select(grid, select):
    expert_data = _expert_data(grid, n_episodes=10)
    batch = lstdmu.concatenate([expert_data, grid_data(2000, seed=1)])
    t = Tabular(25)
    sa = StateAction(t, 4)
    learner = ApprenticeshipLearner(
        AveragerEstimator(t, gamma=0.9, data=batch),
        LSPISolver(batch, sa, gamma=0.9),
        t,
        max_iter=4,
        select=select,
    ).fit(expert_data)
    res = learner.result_
    assert set(res.picks) == set(SELECTION_RULES) and res.pick_errors == {}
    assert res.selected == select
    if select == "mixture":
        assert isinstance(learner.policy_, MixturePolicy)
    else:
        assert learner.policy_ is res.records[res.picks[select]].policy
    assert res.picks["first"] == 1
    assert res.picks["estimate"] == res.best_by_estimate.iteration
    # the averager is the loop's estimator, so ope repeats the estimate
    assert res.picks["ope"] == res.picks["estimate"]


def test_learner_unknown_rule_and_missing_data(grid):
    t = Tabular(25)
    batch = exact.model_transitions(grid.p, grid.terminal)
    learner = ApprenticeshipLearner(
        AveragerEstimator(t, gamma=0.9, data=batch, start_observations=np.array([0])),
        LSPISolver(batch, StateAction(t, 4), gamma=0.9),
        t,
        max_iter=1,
        select="nope",
    )
    with pytest.raises(DataError, match="select: expected one of"):
        learner.fit(_expert_data(grid, 2))
    # the chosen rule lacking its data is an error; another rule lacking it is recorded
    from lstdmu.irl import ExactEstimator, ValueIterationSolver

    ex = ExactEstimator(
        grid.p, grid.terminal, np.eye(25), gamma=0.9, start_distribution=np.eye(25)[0]
    )
    vi = ValueIterationSolver(grid.p, grid.terminal, np.eye(25), gamma=0.9)
    with pytest.raises(DataError, match="agreement: expected the expert's transitions"):
        ApprenticeshipLearner(ex, vi, t, max_iter=1, select="agreement").fit(
            None, expert_policy=grid.expert
        )
    res = (
        ApprenticeshipLearner(ex, vi, t, max_iter=1, select="estimate")
        .fit(None, expert_policy=grid.expert)
        .result_
    )
    assert "agreement" in res.pick_errors and "ope" in res.pick_errors
    assert {"first", "estimate", "mixture"} <= set(res.picks)
    # the default rule: agreement with expert transitions, the estimate without them
    assert DEFAULT_SELECT == "agreement"
    res = ApprenticeshipLearner(ex, vi, t, max_iter=1).fit(None, expert_policy=grid.expert)
    assert res.result_.selected == "estimate"
    data = _expert_data(grid, 3)
    res = ApprenticeshipLearner(ex, vi, t, max_iter=1).fit(data, expert_policy=grid.expert)
    assert res.result_.selected == "agreement"
    assert res.policy_ is res.result_.records[res.result_.picks["agreement"]].policy


def test_ope_uses_a_wrapped_loop_averager_itself(case):
    """A wrapper around the loop's averager (as learn's checkpoint replay, which holds it as
    ``estimator``): the rule evaluates on that averager itself, so its neighbour cells are
    built once per fit, not again for a copy."""
    result, ctx, _ = case

    class Wrapper:
        def __init__(self, estimator):
            self.estimator = estimator

        def __getattr__(self, name):
            return getattr(self.estimator, name)

    avg = ctx.estimator
    assert isinstance(avg, AveragerEstimator)
    assert OPERule().averager(SelectionContext(ctx.expert_data, Wrapper(avg))) is avg
    np.testing.assert_array_equal(
        OPERule().scores(result, SelectionContext(None, Wrapper(avg))),
        OPERule().scores(result, ctx),
    )


def test_ope_takes_the_loops_own_estimates(case, grid):
    """When the records' mu were made by the context's averager (the learner's loop) the
    rule takes them as they are: the same scores, bit for bit, as evaluating every record
    again, and no evaluation; without that flag it evaluates (the hand-set mu of ``case``
    are not the averager's)."""
    from lstdmu.irl import ValueIterationSolver

    result, ctx, _ = case
    calls = []

    class Counting(AveragerEstimator):
        def policy(self, policy):
            calls.append(policy)
            return super().policy(policy)

    avg = Counting(Tabular(25), gamma=0.9, data=ctx.estimator.data,
                   start_observations=np.array([0]))  # fmt: skip
    recomputed = OPERule().scores(result, SelectionContext(ctx.expert_data, avg))
    assert len(calls) == 3
    calls.clear()
    given = OPERule().scores(
        result, SelectionContext(ctx.expert_data, avg, records_from_estimator=True)
    )
    assert calls == []
    np.testing.assert_array_equal(given, [np.linalg.norm(r.mu - result.mu_expert)
                                          for r in result.records])  # fmt: skip
    assert not np.array_equal(given, recomputed)
    # through the learner: its ope pick from the loop's estimates equals a fresh evaluation
    vi = ValueIterationSolver(grid.p, grid.terminal, np.eye(25), gamma=0.9)
    calls.clear()
    learner = ApprenticeshipLearner(avg, vi, Tabular(25), eps=0.0, max_iter=4, select="ope",
                                    record_picks=False).fit(ctx.expert_data)  # fmt: skip
    res = learner.result_
    assert len(calls) == len(res.records)  # the loop's evaluations only
    calls.clear()
    fresh = OPERule().scores(res, SelectionContext(ctx.expert_data, avg))
    assert len(calls) == len(res.records)
    assert res.picks["ope"] == res.records[int(np.argmin(fresh))].iteration
    np.testing.assert_array_equal(
        fresh, [np.linalg.norm(r.mu - res.mu_expert) for r in res.records]
    )
