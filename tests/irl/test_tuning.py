"""``lstdmu.irl.tuning`` and ``lstdmu learn --auto``: folds by episode, a selection with a
known answer, determinism, the command end to end and its option errors."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError, exact
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.data import Transitions
from lstdmu.features import FeatureMap, Tabular
from lstdmu.irl.tuning import (
    ALGORITHMS,
    Candidate,
    episode_folds,
    fit_candidate,
    rbf_candidates,
    split_fold,
    tune,
)
from lstdmu.policies import TabularPolicy

runner = CliRunner()


def _episodes(lengths: list[int]) -> Transitions:
    n = sum(lengths)
    starts = np.zeros(n, dtype=bool)
    starts[np.cumsum([0, *lengths[:-1]])] = True
    obs = np.arange(n, dtype=np.float64)[:, None]
    return Transitions(
        observations=obs, actions=np.zeros(n, dtype=np.int64), next_observations=obs + 1,
        terminations=np.zeros(n, dtype=bool), truncations=np.zeros(n, dtype=bool),
        episode_starts=starts,
    )  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 6), min_size=2, max_size=12),
    n_folds=st.integers(2, 6),
    seed=st.integers(0, 2**16),
)
def test_folds_hold_every_episode_out_exactly_once(lengths, n_folds, seed):
    data = _episodes(lengths)
    folds = episode_folds(data, n_folds, np.random.default_rng(seed))
    assert len(folds) == min(n_folds, len(lengths))
    everything = np.sort(np.concatenate(folds))
    np.testing.assert_array_equal(everything, np.arange(len(lengths)))  # once each
    for fold in folds:
        ((train, held, _),) = split_fold(data, fold, n_folds)
        assert len(train) + len(held) == len(data)
        # whole episodes: the held-out rows are exactly the fold's episodes' rows
        ids = np.cumsum(data.episode_starts) - 1
        held_rows = set(data.observations[np.isin(ids, fold), 0])
        assert set(held.observations[:, 0]) == held_rows
        assert not held_rows & set(train.observations[:, 0])
        assert held.n_episodes == len(fold) and train.n_episodes == len(lengths) - len(fold)


def test_one_episode_is_split_into_its_two_contiguous_halves():
    data = _episodes([9])
    folds = episode_folds(data, 3, np.random.default_rng(0))
    pairs = split_fold(data, folds[0], 3)
    assert [lab for _, _, lab in pairs] == ["first half", "second half"]
    (t1, h1, _), (t2, h2, _) = pairs
    np.testing.assert_array_equal(h1.observations[:, 0], np.arange(4))
    np.testing.assert_array_equal(h2.observations[:, 0], np.arange(4, 9))
    np.testing.assert_array_equal(t1.observations, h2.observations)
    assert h2.episode_starts[0] and h2.n_episodes == 1  # a whole episode of its own


def test_fold_errors_name_what_was_expected():
    with pytest.raises(DataError, match="n_folds: expected an integer >= 2"):
        episode_folds(_episodes([2, 2]), 1, np.random.default_rng(0))
    with pytest.raises(DataError, match="at least 4 transitions"):
        split_fold(_episodes([3]), np.array([0]), 2)


@pytest.fixture(scope="module")
def grid():
    """GridWorld: 6 expert episodes (value iteration) and 60 random ones."""
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    best = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )[2]
    env = gym.make("lstdmu/GridWorld-v0")
    expert = lstdmu.collect(env, TabularPolicy(best, 4), n_episodes=6, seed=0)
    other = lstdmu.collect(env, "random", n_episodes=60, seed=1)
    return expert, other, best


class Constant(FeatureMap):
    """One constant feature: no reward can tell the states apart."""

    n_features = 1

    def _dense(self, observations):
        return np.ones((len(np.asarray(observations)), 1))


def test_the_features_that_can_express_the_expert_win(grid):
    expert, other, _ = grid
    res = tune(expert, other, {"constant": Constant(), "tabular": Tabular(25)}, 4,
               rng=np.random.default_rng(0), gammas=(0.9,), ridges=(0.1,))  # fmt: skip
    assert res.best["features"] == "tabular"
    constant = max(r["agreement"] for r in res.table if r["features"] == "constant")
    print(res.best["agreement"], constant)
    assert res.best["agreement"] > constant + 0.15
    assert len(res.folds) == 3 and "agreement" in res.why()


def test_the_search_is_deterministic_for_a_seed(grid):
    expert, other, _ = grid

    def table(seed):
        res = tune(expert, other, {"tabular": Tabular(25)}, 4, rng=np.random.default_rng(seed),
                   gammas=(0.5, 0.9), ridges=(0.1, 1.0), keep=1)  # fmt: skip
        return [{k: v for k, v in r.items() if k != "seconds"} for r in res.table], res.folds

    first = table(3)
    assert first == table(3)  # every algorithm's rows
    rows, folds = first
    assert {r["algorithm"] for r in rows} == set(ALGORITHMS)
    rows = [r for r in rows if r["algorithm"] == "abbeel-ng"]
    # stage 1: both discounts at ridge 0.1; stage 2: the other ridge for the better one;
    # tabular features: one row per loop, the estimate's (TABULAR_RULES)
    assert [(r["stage"], r["gamma"], r["ridge"]) for r in rows] == [
        (1, 0.5, 0.1), (1, 0.9, 0.1), (2, rows[-1]["gamma"], 1.0)
    ]  # fmt: skip
    assert {r["select"] for r in rows} == {"estimate"}
    assert sorted(int(i) for f in folds for i in f.split(",")) == list(range(6))


def test_algorithms_without_a_loop_are_scored_by_held_out_agreement(grid):
    from lstdmu.irl import BehaviourCloning
    from lstdmu.irl.selection import action_agreement

    expert, other, _ = grid
    res = tune(expert, other, {"tabular": Tabular(25)}, 4, rng=np.random.default_rng(0),
               gammas=(0.9,), ridges=(0.1,))  # fmt: skip
    assert {r["algorithm"] for r in res.table} == set(ALGORITHMS)
    (bc,) = [r for r in res.table if r["algorithm"] == "bc"]  # once: no discount
    assert bc["gamma"] is None and bc["ridge"] is None and bc["stage"] == 1
    # exactly: the mean over the folds of a clone fitted on the fold's training part
    want = []
    for fold in episode_folds(expert, 3, np.random.default_rng(0)):
        for train, held, _ in split_fold(expert, fold, 3):
            policy = BehaviourCloning(Tabular(25), n_actions=4).fit(train).policy_
            want.append(float(action_agreement(policy, held)[0]))
    assert bc["fold_agreement"] == want
    assert bc["agreement"] == pytest.approx(np.mean(want), abs=1e-15)
    for r in res.table:
        if r["algorithm"] != "abbeel-ng" and "failed" not in r:
            assert r["value_rank"] == 0.0 and r["score"] == r["agreement"]
    # tabular: the value rank first, so the loop whose reward ranks the unseen expert
    # first beats every algorithm that claims nothing there
    assert res.best["algorithm"] == "abbeel-ng" and res.best["value_rank"] > 0
    assert res.value_weight == 100.0
    # by agreement alone the highest held-out agreement wins, whatever its algorithm
    top = res.winner_by(0.0)
    assert top["agreement"] == max(r["agreement"] for r in res.table if np.isfinite(r["score"]))
    best = res.best_by_algorithm()
    assert set(best) <= set(ALGORITHMS) and best["abbeel-ng"] is res.best
    assert "the best held-out agreement of the others: " in res.why()


def test_only_the_algorithms_asked_are_tried_and_the_winner_is_refitted(grid):
    from lstdmu.irl import CSI, BehaviourCloning
    from lstdmu.policies.cloned import ClonedPolicy

    expert, other, _ = grid
    res = tune(expert, other, {"tabular": Tabular(25)}, 4, rng=np.random.default_rng(1),
               gammas=(0.5, 0.9), algorithms=("csi-classifier", "bc"))  # fmt: skip
    assert [r["algorithm"] for r in res.table] == ["csi-classifier"] * 2 + ["bc"]
    assert all(r["stage"] == 1 for r in res.table)  # no loop: no stage 2
    for name, cls in (("csi-classifier", CSI), ("bc", BehaviourCloning)):
        (row,) = [r for r in res.table if r["algorithm"] == name][:1]
        c = Candidate(**{k: row[k] for k in Candidate.__dataclass_fields__})
        fitted = fit_candidate(c, expert, other, Tabular(25), 4)
        assert type(fitted) is cls and isinstance(fitted.policy_, ClonedPolicy)
    assert res.candidate.options == ALGORITHMS[res.candidate.algorithm][1]
    with pytest.raises(DataError, match=r"algorithms: expected names among \['abbeel-ng'"):
        tune(expert, other, {"tabular": Tabular(25)}, 4, rng=np.random.default_rng(0),
             algorithms=("mwal",))  # fmt: skip


def test_rbf_candidates_have_the_grid_spacing_and_a_tenth_of_the_range():
    lo, hi = np.array([-1.2, -0.07]), np.array([0.6, 0.07])
    found = rbf_candidates(None, lo, hi, 3)
    assert list(found) == ["rbf:5", "rbf:5@0.1", "rbf:7", "rbf:7@0.1"]
    np.testing.assert_allclose(found["rbf:7"].sigma, (hi - lo) / 6)
    np.testing.assert_allclose(found["rbf:7@0.1"].sigma, (hi - lo) / 10)
    assert found["rbf:7"].n_features == 50


# ------------------------------------------------------------------ the command
@pytest.fixture(scope="module")
def grid_files(grid, tmp_path_factory):
    expert, other, _ = grid
    folder = tmp_path_factory.mktemp("auto")
    return lio.save(expert, folder / "expert.npz"), lio.save(other, folder / "random.npz")


def test_learn_auto_saves_its_table_and_uses_the_winner(grid_files, tmp_path):
    expert, other = grid_files
    out = tmp_path / "out"
    res = runner.invoke(app, ["learn", str(expert), "--other", str(other), "--env",
                              "lstdmu/GridWorld-v0", "--auto", "--max-iter", "4",
                              "--no-progress", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "--auto chose abbeel-ng on tabular" in res.output
    summary = json.loads((out / "summary.json").read_text())
    search = summary["auto_search"]
    assert len(search["table"]) >= 3 and len(search["folds"]) == 3
    best = search["best"]
    assert best in search["table"]
    assert best["score"] == max(r["score"] for r in search["table"])
    for key in ("gamma", "ridge", "estimator"):
        assert summary[key] == best[key]
    assert summary["chosen_by"] == best["select"]
    assert {"agreement", "value_rank", "fold_agreement", "seconds"} <= set(best)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--algorithm", "mwal"], "--auto: expected --algorithm abbeel-ng, scirl, csi or bc"),
        (["--option", "n_iter=3"], "--option n_iter: expected --algorithm NAME with --option"),
        (["--select", "first"], "--auto: chooses the estimator and the rule"),
        (["--estimator", "lstd"], "--auto: chooses the estimator and the rule"),
    ],
)
def test_learn_auto_option_errors(grid_files, tmp_path, extra, words):
    expert, _ = grid_files
    out = tmp_path / "out"
    res = runner.invoke(app, ["learn", str(expert), "--auto", "--out", str(out), *extra])
    assert res.exit_code == 2
    assert words in res.output
    assert "Traceback" not in res.output
    assert not out.exists()


def test_tabular_features_default_to_lstd_and_the_estimate_rule(grid):
    from lstdmu.features import StateAction
    from lstdmu.irl import ApprenticeshipLearner, BatchProblem

    expert, other, _ = grid
    phi = Tabular(25)
    problem = BatchProblem(expert=expert, data=lstdmu.concatenate([expert, other]), phi=phi,
                           psi_sa=StateAction(phi, 4), gamma=0.9)  # fmt: skip
    learner = ApprenticeshipLearner.from_problem(problem, max_iter=3).fit(expert)
    assert learner.result_.selected == "estimate"
    assert type(learner.estimator).__name__ == "LSTDEstimator"
    assert learner.method == "max_margin"  # TABULAR_METHOD, below 20 iterations


def _threshold_walks(n_episodes: int, length: int, seed: int, constant: bool = False):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n_episodes * length, 2))
    act = np.zeros(len(obs), np.int64) if constant else (obs[:, 0] > 0).astype(np.int64)
    n = len(obs)
    starts, cut = np.zeros(n, bool), np.zeros(n, bool)
    starts[::length], cut[length - 1 :: length] = True, True
    return Transitions(observations=obs, actions=act, next_observations=obs[::-1].copy(),
                       terminations=np.zeros(n, bool), truncations=cut,
                       episode_starts=starts)  # fmt: skip


def test_cloning_check_measures_bc_held_out_against_the_policy_in_sample():
    from lstdmu.features.spec import parse_features
    from lstdmu.irl.selection import action_agreement
    from lstdmu.irl.tuning import cloning_check

    expert = _threshold_walks(6, 20, 0)
    phi = parse_features("rbf:3", expert.observations)
    always_one = lambda obs: np.ones(len(obs), np.int64)  # noqa: E731
    found = cloning_check(expert, None, phi, 2, always_one, rng=np.random.default_rng(0))
    assert found["policy_agreement"] == pytest.approx(action_agreement(always_one, expert)[0])
    assert found["policy_agreement"] == pytest.approx(np.mean(expert.actions == 1))
    assert found["margin"] == pytest.approx(found["bc_agreement"] - found["policy_agreement"])
    assert found["bc_agreement"] == pytest.approx(np.mean(found["bc_fold_agreement"]))
    assert len(found["folds"]) == 3 and found["failed"] is None
    assert found["bc_agreement"] > 0.8  # a threshold on x: cloning learns it
    again = cloning_check(expert, None, phi, 2, always_one, rng=np.random.default_rng(0))
    assert again["bc_fold_agreement"] == found["bc_fold_agreement"]  # seeded folds


def test_cloning_check_says_why_it_cannot_score_a_single_action_expert():
    from lstdmu.features.spec import parse_features
    from lstdmu.irl.tuning import cloning_check

    expert = _threshold_walks(4, 10, 1, constant=True)
    phi = parse_features("rbf:2", expert.observations)
    found = cloning_check(expert, None, phi, 2, lambda o: np.zeros(len(o), np.int64),
                          rng=np.random.default_rng(0))  # fmt: skip
    assert np.isnan(found["bc_agreement"]) and "distinct actions" in found["failed"]
    assert found["policy_agreement"] == 1.0
