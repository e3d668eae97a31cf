"""Every learner a scikit-learn citizen: parameters, clone, the estimator checks that apply
to learners fitted on ``Transitions``, a one-line repr, save and load, a progress bar."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.base import clone

from lstdmu.errors import DataError
from lstdmu.features import Tabular
from lstdmu.irl import CSI, LPAL, MWAL, SCIRL, ApprenticeshipLearner, BatchProblem
from lstdmu.irl.bc import BehaviourCloning
from lstdmu.irl.learner import shows_progress
from tests.helpers import grid_problem

LEARNERS = ["abbeel-ng", "scirl", "csi", "mwal", "lpal", "bc"]


@pytest.fixture(scope="module")
def problem(grid):
    return grid_problem(grid, 300, 2000)


def make(name: str, problem: BatchProblem):
    if name == "abbeel-ng":
        return ApprenticeshipLearner.from_problem(problem, max_iter=3)
    if name == "scirl":
        return SCIRL.from_problem(problem, n_iter=5)
    if name == "csi":
        return CSI.from_problem(problem)
    if name == "mwal":
        return MWAL.from_problem(problem, n_iter=3)
    if name == "lpal":
        return LPAL.from_problem(problem)
    return BehaviourCloning(Tabular(25), n_actions=4, Cs=3)


@pytest.fixture(scope="module")
def fitted(problem):
    return {name: make(name, problem).fit(problem.expert) for name in LEARNERS}


@pytest.mark.parametrize("name", LEARNERS)
def test_clone_gives_an_unfitted_learner_with_the_same_params(problem, name):
    learner = make(name, problem)
    params = learner.get_params(deep=False)
    copy = clone(learner)
    assert type(copy) is type(learner) and not hasattr(copy, "policy_")
    assert set(copy.get_params(deep=False)) == set(params)
    for k, v in copy.get_params(deep=False).items():
        if isinstance(v, int | float | str | bool) or v is None:
            assert v == params[k]
    assert learner.set_params(verbose=True) is learner and learner.verbose is True
    with pytest.raises(ValueError, match="expected a parameter among"):
        learner.set_params(no_such_parameter=1)


def test_nested_params_reach_a_scikit_learn_model(problem):
    from sklearn.linear_model import LogisticRegression

    csi = CSI.from_problem(problem, classifier=LogisticRegression(C=2.0))
    assert csi.get_params()["classifier__C"] == 2.0
    csi.set_params(classifier__C=0.5)
    assert csi.classifier.C == 0.5 and clone(csi).classifier.C == 0.5


# the checks of sklearn.utils.estimator_checks that do not fit on X, y arrays
# (the others fit on arrays X, y: they do not apply to learners of Transitions)
CHECKS = ["check_get_params_invariance", "check_set_params", "check_no_attributes_set_in_init",
          "check_do_not_raise_errors_in_init_or_set_params", "check_estimator_cloneable",
          "check_estimator_repr", "check_parameters_default_constructible",
          "check_estimator_tags_renamed", "check_mixin_order", "check_valid_tag_types"]  # fmt: skip


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("check", CHECKS)
@pytest.mark.parametrize("name", LEARNERS)
def test_estimator_checks_that_apply(problem, name, check):
    from sklearn.utils import estimator_checks

    fn = getattr(estimator_checks, check, None)
    if fn is None:  # an older scikit-learn
        pytest.skip(f"{check} is not in this scikit-learn")
    learner = make(name, problem)
    fn(type(learner).__name__, learner)


@pytest.mark.parametrize("name", LEARNERS)
def test_repr_is_one_short_line(problem, fitted, name):
    for learner in (make(name, problem), fitted[name]):
        text = repr(learner)
        assert "\n" not in text and len(text) < 300 and text.startswith(type(learner).__name__)
        assert "object at 0x" not in text
    assert repr(fitted[name]).endswith("(fitted)")


def test_result_estimate_and_policy_reprs_are_one_line(problem, fitted):
    from lstdmu import lspi, lstd_mu, lstd_mu_q
    from lstdmu.policies import GreedyBank
    from lstdmu.policies.rewards import LinearReward

    result = lspi(problem.data, LinearReward(np.ones(25), Tabular(25)), problem.psi_sa,
                  gamma=0.9)  # fmt: skip
    abbeel = fitted["abbeel-ng"]
    estimate = lstd_mu(problem.data, Tabular(25), Tabular(25), gamma=0.9)
    q = lstd_mu_q(problem.data, result.policy, Tabular(25), problem.psi_sa, gamma=0.9)
    objects = [result, result.policy, abbeel.result_, abbeel.result_.records[1], abbeel.solver,
               abbeel.estimator, fitted["mwal"].result_, fitted["mwal"].policy_,
               fitted["lpal"].result_, fitted["lpal"].policy_, fitted["scirl"].classifier_,
               fitted["bc"].policy_, fitted["bc"].policy_.model, problem, estimate,
               fitted["csi"].reward_, q, fitted["csi"].classifier_policy_,
               fitted["bc"].policy_.stochastic(),
               GreedyBank([result.policy, result.policy])]  # fmt: skip
    for obj in objects:
        text = repr(obj)
        assert "\n" not in text and len(text) < 400, (type(obj).__name__, text[:500])
        assert "object at 0x" not in text, text


@pytest.mark.parametrize("name", LEARNERS)
def test_save_and_load_a_fitted_learner(tmp_path, fitted, name):
    learner = fitted[name]
    folder = learner.save(tmp_path / name)
    doc = json.loads((folder / "params.json").read_text())
    assert doc["class"] == type(learner).__name__
    back = type(learner).load(folder)
    states = np.arange(25)
    policy, again = learner.policy_, back.policy_
    if hasattr(policy, "probabilities"):
        np.testing.assert_array_equal(again.probabilities(states), policy.probabilities(states))
    elif hasattr(policy, "weights") and hasattr(policy, "components"):
        np.testing.assert_array_equal(again.weights, policy.weights)
    else:
        np.testing.assert_array_equal(again(states), policy(states))
    if getattr(learner, "reward_", None) is not None and name != "bc":
        np.testing.assert_array_equal(back.reward_.theta, learner.reward_.theta)
    for key, value in learner.get_params(deep=False).items():
        got = back.get_params(deep=False)[key]
        if isinstance(value, int | float | str | bool) or value is None:
            assert got == value, key
        elif isinstance(value, Tabular):
            assert got.describe() == value.describe()
    assert not list(folder.glob("*.pkl"))


def test_load_refuses_another_learner(tmp_path, fitted):
    folder = fitted["bc"].save(tmp_path / "bc")
    with pytest.raises(DataError, match="expected a saved SCIRL, got 'BehaviourCloning'"):
        SCIRL.load(folder)
    with pytest.raises(DataError, match="expected a fitted learner"):
        BehaviourCloning(Tabular(25)).save(tmp_path / "x")


@pytest.mark.parametrize("name", ["abbeel-ng", "mwal", "scirl"])
def test_verbose_shows_a_bar_on_a_terminal_only(problem, name, capsys, monkeypatch):
    learner = make(name, problem).set_params(verbose=True)
    learner.fit(problem.expert)
    assert capsys.readouterr().err == ""  # not a terminal: nothing
    monkeypatch.setenv("FORCE_COLOR", "1")
    monkeypatch.setenv("TTY_COMPATIBLE", "1")
    learner.fit(problem.expert)
    assert type(learner).__name__.split("Learner")[0][:4] in capsys.readouterr().err


def _terminal(monkeypatch):
    monkeypatch.setenv("FORCE_COLOR", "1")
    monkeypatch.setenv("TTY_COMPATIBLE", "1")


def test_verbose_none_shows_the_bar_unless_something_else_follows_the_loop(
    problem, capsys, monkeypatch
):
    import sys
    import threading

    from rich.file_proxy import FileProxy

    learner = ApprenticeshipLearner.from_problem(problem, max_iter=2)
    assert learner.verbose is None
    learner.fit(problem.expert)
    assert capsys.readouterr().err == ""  # not a terminal
    _terminal(monkeypatch)
    learner.fit(problem.expert)
    assert "ApprenticeshipLearner" in capsys.readouterr().err
    records = []
    learner.fit(problem.expert, callback=records.append)  # the caller's own bar
    assert records and capsys.readouterr().err == ""
    learner.set_params(verbose=True).fit(problem.expert, callback=records.append)
    assert "ApprenticeshipLearner" in capsys.readouterr().err  # asked for: shown
    learner.set_params(verbose=False).fit(problem.expert)
    assert capsys.readouterr().err == ""
    learner.set_params(verbose=None)
    thread = threading.Thread(target=learner.fit, args=(problem.expert,))
    thread.start()
    thread.join()
    assert capsys.readouterr().err == ""  # a worker thread
    from rich.console import Console

    assert shows_progress(None)
    monkeypatch.setattr(sys, "stderr", FileProxy(Console(), sys.stderr))  # another live display
    assert not shows_progress(None) and shows_progress(True)
    learner.fit(problem.expert)
    monkeypatch.undo()
    assert "ApprenticeshipLearner" not in "".join(capsys.readouterr())
