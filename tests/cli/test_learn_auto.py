"""``lstdmu learn --auto`` choosing the algorithm (issue 21): the table of every
algorithm's candidates printed and saved, the winner's policy handed over (loadable),
its reward or a note saying which, the same choice for the same seed."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.irl.tuning import ALGORITHMS, VECTOR_SE_FACTOR
from lstdmu.policies.serialize import load_policy, load_reward
from tests.cli.test_learn_advice import _walks  # the same threshold expert

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("auto21")
    rng = np.random.default_rng(0)
    expert = lio.save(_walks(4, 15, rng, "threshold"), folder / "expert.npz")
    return expert, lio.save(_walks(10, 20, rng, "random"), folder / "random.npz")


def _learn(files, out, *extra: str):
    expert, other = files
    return runner.invoke(app, ["learn", str(expert), "--other", str(other), "--features",
                               "fourier:2", "--auto", "--no-progress", "--out", str(out),
                               *extra])  # fmt: skip


def _without_seconds(table):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in table]


def test_auto_chooses_the_algorithm_and_hands_over_its_policy(files, tmp_path):
    res = _learn(files, tmp_path / "a", "--max-iter", "3", "--auto-seed", "2")
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    search = summary["auto_search"]
    table, best = search["table"], search["best"]
    assert {r["algorithm"] for r in table} == set(ALGORITHMS)  # every algorithm tried
    top = max(table, key=lambda r: np.nan_to_num(r["score"], nan=-np.inf))
    assert search["top"] == top["algorithm"] and search["choose"] == "one-se"
    # the winner is the top or, within VECTOR_SE_FACTOR standard errors of it, bc
    assert best == top or (best["algorithm"] == "bc" and best["score"] >= top["score"]
                           - VECTOR_SE_FACTOR * best["se_to_top"] - 1e-12)  # fmt: skip
    # on a threshold expert with vector states, held-out agreement prefers a classifier
    assert search["winner"] == best["algorithm"] != "abbeel-ng"
    assert summary["algorithm"] == best["registered"]
    assert f"--auto chose {best['algorithm']} on fourier:2" in res.output
    assert set(search["best_by_algorithm"]) <= set(ALGORITHMS)
    for name, row in search["best_by_algorithm"].items():
        assert row["agreement"] <= top["agreement"]  # the top's against the others'
        assert f"{name} " in search["why"] or name == best["algorithm"]
    policy = load_policy(tmp_path / "a" / "policy.json")  # as lstdmu evaluate loads it
    x = np.random.default_rng(5).uniform(-1, 1, (200, 2))
    assert np.mean(policy(x) == (x[:, 0] > 0)) > 0.8
    if best["registered"] == "bc":  # no reward: summary.json says which is written
        assert summary["reward"] is None and not (tmp_path / "a" / "reward.json").exists()
        assert search["reward"].startswith("none: the winner (bc) learns no reward")
        assert "max_iter" not in summary  # abbeel-ng's --max-iter dropped for bc
    else:
        load_reward(tmp_path / "a" / "reward.json")
        assert search["reward"].startswith("reward.json: the winner's")
    # the same seed, the same search and choice
    again = _learn(files, tmp_path / "b", "--max-iter", "3", "--auto-seed", "2")
    assert again.exit_code == 0, again.output
    other = json.loads((tmp_path / "b" / "summary.json").read_text())["auto_search"]
    assert _without_seconds(other["table"]) == _without_seconds(table)
    assert other["folds"] == search["folds"]
    np.testing.assert_array_equal(load_policy(tmp_path / "b" / "policy.json")(x), policy(x))


def test_auto_with_an_algorithm_searches_its_variants_and_writes_its_reward(files, tmp_path):
    res = _learn(files, tmp_path / "c", "--algorithm", "csi")
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    search = summary["auto_search"]
    assert {r["algorithm"] for r in search["table"]} == {"csi", "csi-classifier"}
    assert summary["algorithm"] == "csi" and summary["gamma"] == search["best"]["gamma"]
    want = "classifier" if search["winner"] == "csi-classifier" else "solve"
    assert summary["algorithm_options"]["policy"] == want
    load_reward(tmp_path / "c" / "reward.json")  # CSI's R_hat(s, a), whichever policy
    load_policy(tmp_path / "c" / "policy.json")


@pytest.mark.parametrize("algorithm", ["abbeel-ng", "csi"])
def test_auto_hands_over_the_library_search_and_refit(files, tmp_path, algorithm):
    """``learn --auto`` refits its winner with the search's LSPI settings (threshold 0.01,
    not learn's 0.1) and abbeel-ng's eps: the policy of ``tune`` + ``TuningResult.refit``
    (learn's own LSPI settings gave another policy here)."""
    import lstdmu
    from lstdmu.features.spec import parse_features
    from lstdmu.irl.tuning import tune

    out = tmp_path / algorithm
    loop = ("--max-iter", "4") if algorithm == "abbeel-ng" else ()
    res = _learn(files, out, "--algorithm", algorithm, *loop, "--auto-seed", "3")
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    expert, other = (lio.load(f) for f in files)
    pool = lstdmu.concatenate([expert, other])
    obs = np.concatenate([pool.observations, pool.next_observations])
    feats = {"fourier:2": parse_features("fourier:2", obs)}
    searched = tuple(summary["auto_algorithms"])
    found = tune(expert, other, feats, 2, rng=np.random.default_rng(3), algorithms=searched)
    assert found.best["algorithm"] == summary["auto_search"]["winner"]
    assert summary["lspi_eps"] == found.fit_settings["lspi_eps"] == 0.01
    assert summary["lspi_max_iter"] == found.fit_settings["lspi_max_iter"]
    fitted = found.refit(expert, other, feats, 2, irl_max_iter=4)
    x = np.random.default_rng(7).uniform(-1, 1, (500, 2))
    np.testing.assert_array_equal(load_policy(out / "policy.json")(x), fitted.policy_(x))
    if algorithm == "abbeel-ng":
        assert summary["eps"] == found.fit_settings["irl_eps"]
