"""``benchmarks.mcar21b``: a loop cut after n policies is the shorter loop (the rules'
picks at ``max_iter=10`` are read off a 20-policy run), and the rules' values are the
picked policies' returns."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from benchmarks.auto import control_cases

from benchmarks import mcar21b


@pytest.fixture(scope="module")
def case():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return next(control_cases("mountaincar", 0, (1,)))


def test_truncated_loop_is_the_shorter_loop(case):
    problem = mcar21b.problem_for(case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        long = mcar21b.fit_loop(problem, "lstd", case, 4).result_
        short = mcar21b.fit_loop(problem, "lstd", case, 2).result_
    cut = mcar21b.truncated(long, 2)
    assert len(cut.records) == len(short.records) == 3
    for a, b in zip(cut.records, short.records, strict=True):
        np.testing.assert_allclose(a.mu, b.mu)
        assert a.estimated_error == pytest.approx(b.estimated_error)
    np.testing.assert_allclose(cut.mixture_weights(), short.mixture_weights(), atol=1e-9)


def test_rule_values_are_the_picked_policies_returns(case):
    from lstdmu.irl import SelectionContext, resolve_estimator

    problem = mcar21b.problem_for(case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learner = mcar21b.fit_loop(problem, "averager", case, 2)
    res = learner.result_
    fake = {id(r.policy): float(-100 - r.iteration) for r in res.records}
    ret = mcar21b.Returns(lambda p: fake[id(p)])
    context = SelectionContext(case["d_e"], resolve_estimator(learner.estimator, case["d_e"]),
                               records_from_estimator=True)  # fmt: skip
    values = mcar21b.rule_values(res, context, ret)
    assert values["first"] == (-101.0, "iter 1")
    w = res.mixture_weights()
    assert values["mixture"][0] == pytest.approx(float(w @ [-100 - j for j in range(len(w))]))
    j = int(values["agreement"][1].split()[1])
    assert values["agreement"][0] == -100 - j


def test_ci_is_the_t_interval():
    mean, half = mcar21b.ci([1.0, 2.0, 3.0, float("nan")])
    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(4.302652729911275 * 1.0 / np.sqrt(3))
