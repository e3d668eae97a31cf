"""``lstdmu learn``'s cloning check: after a fit on vector states (not under --auto),
behaviour cloning's held-out agreement against the written policy's in-sample one; the
warning ``try --auto`` where cloning is clearly better, its numbers in summary.json;
and ``--auto`` with ``--gamma`` (the advice taken beside another) searching that gamma."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.cli import learn as learn_cli
from lstdmu.data import Transitions
from lstdmu.irl.tuning import cloning_check
from lstdmu.policies.serialize import load_policy

runner = CliRunner()


def _walks(n_episodes: int, length: int, rng: np.random.Generator, expert: str) -> Transitions:
    """Episodes on [-1, 1]^2; ``expert``: "threshold" pushes right where x > 0 (a
    classifier learns it from a few episodes), "coin" acts at random, "random" too (the
    other data)."""
    obs, act, nxt = [], [], []
    for _ in range(n_episodes):
        s = rng.uniform(-1, 1, 2)
        for _ in range(length):
            a = int(s[0] > 0) if expert == "threshold" else int(rng.integers(0, 2))
            s2 = np.clip(s + np.array([0.2 * (2 * a - 1), 0.0]) + rng.normal(0, 0.3, 2), -1, 1)
            obs.append(s)
            act.append(a)
            nxt.append(s2)
            s = s2
    n = n_episodes * length
    starts, cut = np.zeros(n, bool), np.zeros(n, bool)
    starts[::length], cut[length - 1 :: length] = True, True
    return Transitions(observations=np.array(obs), actions=np.array(act),
                       next_observations=np.array(nxt), terminations=np.zeros(n, bool),
                       truncations=cut, episode_starts=starts)  # fmt: skip


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("advice")
    rng = np.random.default_rng(0)
    return {
        "threshold": lio.save(_walks(6, 15, rng, "threshold"), folder / "threshold.npz"),
        "coin": lio.save(_walks(6, 15, rng, "coin"), folder / "coin.npz"),
        "random": lio.save(_walks(10, 20, rng, "random"), folder / "random.npz"),
    }


def _learn(files, expert, out, *extra: str):
    return runner.invoke(app, ["learn", str(files[expert]), "--other", str(files["random"]),
                               "--features", "rbf:2", "--max-iter", "1", "--no-progress",
                               "--out", str(out), *extra])  # fmt: skip


def _advice_lines(output: str) -> list[str]:
    text = " ".join(output.split())
    return [p for p in text.split("warning:") if "behaviour cloning explains" in p]


def test_the_advice_appears_where_cloning_is_clearly_better(files, tmp_path):
    res = _learn(files, "threshold", tmp_path / "a")
    assert res.exit_code == 0, res.output
    found = json.loads((tmp_path / "a" / "summary.json").read_text())["cloning_check"]
    assert found["margin"] > learn_cli.CLONING_MARGIN and found["advised"] is True
    assert found["policy_agreement_in_sample"] is True
    (line,) = _advice_lines(res.output)
    assert "try --auto (" in line  # a newcomer's parser reads it as --auto alone
    assert f"{found['bc_agreement']:.3f}" in line and f"{found['policy_agreement']:.3f}" in line
    assert "MountainCar-v0 -151 / -122 / -119 against -126 / -119 / -115" in line
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert any("behaviour cloning explains" in w for w in summary["warnings"])
    # the numbers are the library's check on the same data, folds seeded by --auto-seed
    expert, random = lio.load(files["threshold"]), lio.load(files["random"])
    from lstdmu.features.spec import parse_features

    obs = np.concatenate([expert.observations, random.observations, expert.next_observations,
                          random.next_observations])  # fmt: skip
    phi = parse_features("rbf:2", obs)
    again = cloning_check(expert, random, phi, 2, load_policy(tmp_path / "a" / "policy.json"),
                          rng=np.random.default_rng(0))  # fmt: skip
    assert again["policy_agreement"] == pytest.approx(found["policy_agreement"])
    assert again["bc_agreement"] == pytest.approx(found["bc_agreement"])
    assert again["bc_fold_agreement"] == pytest.approx(found["bc_fold_agreement"])


def test_no_advice_where_cloning_is_not_better_and_the_margin_decides(files, tmp_path,
                                                                      monkeypatch):  # fmt: skip
    res = _learn(files, "coin", tmp_path / "b")
    assert res.exit_code == 0, res.output
    found = json.loads((tmp_path / "b" / "summary.json").read_text())["cloning_check"]
    # a coin-flipping expert: nothing to clone, the in-sample agreement is favoured
    assert found["margin"] <= learn_cli.CLONING_MARGIN and found["advised"] is False
    assert _advice_lines(res.output) == []
    monkeypatch.setattr(learn_cli, "CLONING_MARGIN", found["margin"] - 1e-9)
    res = _learn(files, "coin", tmp_path / "c")
    assert res.exit_code == 0, res.output
    assert len(_advice_lines(res.output)) == 1  # the same batch, just above the margin


def test_an_algorithm_given_gets_no_try(files, tmp_path):
    res = _learn(files, "threshold", tmp_path / "d", "--algorithm", "abbeel-ng")
    assert res.exit_code == 0, res.output
    (line,) = _advice_lines(res.output)
    assert "try --auto" not in line and "--auto without --algorithm" in line


@pytest.fixture(scope="module")
def auto_run(files, tmp_path_factory):
    """One ``learn --auto --gamma 0.95`` (a whole search, most of this file's time) for the
    two tests that read it: --auto without --algorithm, on the data cloning explains."""
    out = tmp_path_factory.mktemp("auto") / "g"
    res = _learn(files, "threshold", out, "--auto", "--gamma", "0.95")
    assert res.exit_code == 0, res.output
    return res, json.loads((out / "summary.json").read_text())


def test_no_check_under_auto_nor_for_bc(files, tmp_path, auto_run):
    res, summary = auto_run
    assert "bc" in summary["auto_algorithms"]  # bc searched: no check, --auto chooses itself
    assert _advice_lines(res.output) == []
    assert "cloning_check" not in summary
    res = runner.invoke(app, ["learn", str(files["threshold"]), "--features", "rbf:2",
                              "--algorithm", "bc", "--no-progress", "--out",
                              str(tmp_path / "f")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "cloning_check" not in json.loads((tmp_path / "f" / "summary.json").read_text())


def test_no_check_for_tabular_data(tmp_path):
    rng = np.random.default_rng(1)
    n, length = 60, 10
    s = rng.integers(0, 5, n)
    a = (s > 2).astype(np.int64)  # a rule cloning would learn exactly
    starts, cut = np.zeros(n, bool), np.zeros(n, bool)
    starts[::length], cut[length - 1 :: length] = True, True
    data = Transitions(observations=s, actions=a, next_observations=np.clip(s + 2 * a - 1, 0, 4),
                       terminations=np.zeros(n, bool), truncations=cut,
                       episode_starts=starts)  # fmt: skip
    path = lio.save(data, tmp_path / "tab.npz")
    res = runner.invoke(app, ["learn", str(path), "--max-iter", "1", "--no-progress", "--out",
                              str(tmp_path / "t")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert _advice_lines(res.output) == []
    assert "cloning_check" not in json.loads((tmp_path / "t" / "summary.json").read_text())


def test_auto_with_a_gamma_searches_that_gamma_only(auto_run):
    # the advice taken beside another (Acrobot: try --gamma 0.986, then try --auto)
    _, summary = auto_run
    gammas = {r["gamma"] for r in summary["auto_search"]["table"]}
    assert gammas <= {0.95, None} and 0.95 in gammas
    if summary["algorithm"] != "bc":
        assert summary["gamma"] == 0.95


@pytest.fixture(scope="module")
def pendulum_files(tmp_path_factory):
    from tests.helpers import pendulum_data

    folder = tmp_path_factory.mktemp("pendulum")
    return (lio.save(pendulum_data(80, seed=0), folder / "expert.npz"),
            lio.save(pendulum_data(400, seed=1), folder / "walks.npz"))  # fmt: skip


@pytest.mark.parametrize("given", [None, "0.1"])
def test_the_pendulum_basis_has_its_measured_ridge_and_no_cloning_check(
    pendulum_files, tmp_path, given
):
    expert, walks = pendulum_files
    extra = [] if given is None else ["--ridge", given]
    r = runner.invoke(app, ["learn", str(expert), "--other", str(walks), "--features",
                            "pendulum", "--max-iter", "1", "--no-progress",
                            "--out", str(tmp_path / "o"), *extra])  # fmt: skip
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    if given is None:
        assert summary["ridge"] == learn_cli.PENDULUM_RIDGE == 0.003
        assert "pendulum basis' default" in r.output and "PENDULUM21" in r.output
        assert "cloning_check" not in summary
    else:  # the user's ridge is kept, and the check runs as on any vector states
        assert summary["ridge"] == 0.1 and "cloning_check" in summary
