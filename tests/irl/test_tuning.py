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


def _half_one_action(seed: int = 0) -> Transitions:
    """One episode: its first half all action 0 (x < 0), its second both (x > 0 pushes 1)."""
    rng = np.random.default_rng(seed)
    obs = np.concatenate([rng.uniform([-1, -1], [0, 1], (20, 2)), rng.uniform(-1, 1, (20, 2))])
    act = (obs[:, 0] > 0).astype(np.int64)
    n = len(obs)
    starts, cut = np.zeros(n, bool), np.zeros(n, bool)
    starts[0], cut[-1] = True, True
    return Transitions(observations=obs, actions=act, next_observations=obs[::-1].copy(),
                       terminations=np.zeros(n, bool), truncations=cut,
                       episode_starts=starts)  # fmt: skip


def test_a_classifier_on_a_one_action_fold_is_that_constant_policy():
    from lstdmu.features.spec import parse_features

    expert = _half_one_action()
    # action 1 only in the first 6 of 40: no halves nor thirds train every part on both
    x = np.where(np.arange(40) < 6, 0.5, -0.5)
    expert = expert.replace(actions=(x > 0).astype(np.int64),
                            observations=np.c_[x, expert.observations[:, 1]])  # fmt: skip
    assert [lab for _, _, lab in split_fold(expert, np.array([0]), 3)][0] == "first half"
    other = _threshold_walks(5, 20, 3)
    phi = parse_features("rbf:2", np.concatenate([expert.observations, other.observations]))
    res = tune(expert, other, {"rbf:2": phi}, 2, rng=np.random.default_rng(0), gammas=(0.9,),
               algorithms=("bc", "csi", "csi-classifier"), choose="best")  # fmt: skip
    first = expert[:20].actions  # held out when the second half (all action 0) trains
    assert len(res.table) == 3
    for row in res.table:
        assert "failed" not in row, row  # was: no classifier for one class
        assert row["constant_folds"] == ["first half"]
        assert row["fold_agreement"][0] == pytest.approx(np.mean(first == 0), abs=1e-15)
        assert np.isfinite(row["agreement"]) and np.isfinite(row["se_to_top"])
    # an expert of one action still fails: the refit on all of it could not be done
    constant = _threshold_walks(2, 10, 1, constant=True)
    res = tune(constant, other, {"rbf:2": phi}, 2, rng=np.random.default_rng(0), gammas=(0.9,),
               algorithms=("bc",))  # fmt: skip
    assert "distinct actions" in res.table[0]["failed"]


def test_paired_se_by_hand():
    from lstdmu.irl.tuning import paired_se

    a = [np.array([1.0, 1, 0, 1]), np.array([1.0, 0])]
    b = [np.array([1.0, 0, 0, 0]), np.array([0.0, 0])]
    w = [np.ones(4), np.array([1.0, 3.0])]
    # fold 1: d = (0, 1, 0, 1), sample variance 1/3, / 4; fold 2: d = (1, 0) weighted
    # (1, 3): mean 1/4, variance (1 * 9/16 + 3 * 1/16) / 4 * 2 = 3/8, times 10 / 16
    want = np.sqrt(1 / 3 / 4 + 3 / 8 * 10 / 16) / 2
    assert paired_se(a, b, w) == pytest.approx(want, rel=1e-12)
    assert paired_se(a, a, w) == 0.0


def _table(rows):
    from lstdmu.irl.tuning import SIMPLEST_FIRST, TuningResult

    table = [{"algorithm": a, "agreement": s, "value_rank": 0.0, "score": s, "se_to_top": e}
             for a, s, e in rows]  # fmt: skip
    top = table[max(range(len(table)), key=lambda i: (table[i]["score"], -i))]
    top["se_to_top"] = 0.0  # its own difference
    return TuningResult(table=table, best=top, folds=[], value_weight=0.0, seconds=0.0,
                        choose="one-se", prefer=SIMPLEST_FIRST, top=top)  # fmt: skip


def test_one_se_prefers_the_simplest_algorithm_within_one_standard_error():
    from lstdmu.irl.tuning import _one_se

    res = _table([("abbeel-ng", 0.82, 0.0), ("csi", 0.81, 0.02), ("bc", 0.80, 0.03)])
    res.se_factor = 1.0
    assert _one_se(res)["algorithm"] == "bc"  # 0.80 >= 0.82 - 0.03
    res.best = _one_se(res)
    assert "chosen over the highest score (abbeel-ng, 0.820)" in res.why()
    assert "within 1 standard error (0.030)" in res.why()
    res.se_factor = 0.5  # 0.80 < 0.82 - 0.015; csi: 0.81 >= 0.82 - 0.01
    assert _one_se(res)["algorithm"] == "csi"
    res.se_factor = 0.0
    assert _one_se(res) is res.top
    res.se_factor, res.prefer = 1.0, ("scirl",)  # none of its rows: the top
    assert _one_se(res) is res.top
    res.prefer = ("csi",)  # an algorithm not named is never preferred to the top
    res.se_factor = 0.4
    assert _one_se(res) is res.top


@settings(max_examples=80, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.sampled_from(sorted(ALGORITHMS)), st.floats(0, 1), st.floats(0, 0.2)),
        min_size=1, max_size=12,
    ),
    factor=st.floats(0, 3),
)  # fmt: skip
def test_one_se_winner_is_within_and_no_preferred_algorithm_is(rows, factor):
    from lstdmu.irl.tuning import SIMPLEST_FIRST, _one_se

    res = _table(rows)
    res.se_factor = factor
    won = _one_se(res)
    top = res.top
    assert won["score"] >= top["score"] - factor * won["se_to_top"] - 1e-12
    best = res.best_by_algorithm()
    assert won is best[won["algorithm"]]  # an algorithm's best row
    for name in SIMPLEST_FIRST[: SIMPLEST_FIRST.index(won["algorithm"])]:
        if name in best:  # every algorithm preferred to the winner is outside
            r = best[name]
            assert r["score"] < top["score"] - factor * r["se_to_top"] - 1e-12


def test_vector_states_choose_by_one_se_and_tabular_by_the_best_score(grid):
    from lstdmu.features.spec import parse_features

    expert, other = _threshold_walks(6, 15, 0), _threshold_walks(4, 20, 2)
    phi = parse_features("rbf:2", np.concatenate([expert.observations, other.observations]))
    res = tune(expert, other, {"rbf:2": phi}, 2, rng=np.random.default_rng(0), gammas=(0.9,),
               ridges=(0.1,), algorithms=("abbeel-ng", "bc"))  # fmt: skip
    assert res.choose == "one-se" and res.top is max(
        res.table, key=lambda r: np.nan_to_num(r["score"], nan=-np.inf))  # fmt: skip
    assert res.prefer == ("bc",) and res.se_factor == 3.0
    assert res.best["score"] >= res.top["score"] - 3.0 * res.best["se_to_top"] - 1e-12
    assert res.top["se_to_top"] == 0.0
    bc = res.best_by_algorithm()["bc"]  # bc wins whenever it is within 3 SEs
    within = bc["score"] >= res.top["score"] - 3.0 * bc["se_to_top"] - 1e-12
    assert (res.best is bc) == within
    g_expert, g_other, _ = grid
    tab = tune(g_expert, g_other, {"tabular": Tabular(25)}, 4, rng=np.random.default_rng(0),
               gammas=(0.9,), ridges=(0.1,), algorithms=("abbeel-ng", "bc"))  # fmt: skip
    assert tab.choose == "best" and tab.best is tab.top
    with pytest.raises(DataError, match=r"choose: expected one of \['best', 'one-se'\]"):
        tune(expert, other, {"rbf:2": phi}, 2, rng=np.random.default_rng(0), choose="min")


def test_one_episode_whose_half_is_one_action_is_split_into_thirds():
    expert = _half_one_action()[::-1]  # its second half all action 0
    expert = expert.replace(episode_starts=np.eye(1, len(expert), 0, dtype=bool)[0])
    pairs = split_fold(expert, np.array([0]), 3)
    assert [lab for _, _, lab in pairs] == ["part 1 of 3", "part 2 of 3", "part 3 of 3"]
    held = np.concatenate([h.observations for _, h, _ in pairs])
    np.testing.assert_array_equal(held, expert.observations)  # each transition once
    for train, h, _ in pairs:
        assert len(train) + len(h) == len(expert) and len(np.unique(train.actions)) == 2
    np.testing.assert_array_equal(pairs[1][0].observations,
                                  np.concatenate([pairs[0][1].observations,
                                                  pairs[2][1].observations]))  # fmt: skip
    assert pairs[1][0].n_episodes == 2  # the two pieces, each a whole episode
    # two folds only (n_folds 2): still thirds, the fewest parts that train on two actions
    assert len(split_fold(expert, np.array([0]), 2)) == 3
