"""``lstdmu learn`` end to end: every data format in, serialize-loadable results out,
resume after an interruption, feature specifications, and clean errors for mistakes."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError, exact
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.features import RBF, Fourier, Tabular
from lstdmu.features.spec import parse_features
from lstdmu.policies import TabularPolicy
from lstdmu.policies.serialize import load_policy, load_reward

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def grid_files(tmp_path_factory):
    """Expert (value iteration) and random GridWorld transitions in .npz and Parquet."""
    folder = tmp_path_factory.mktemp("grid")
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    best = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )[2]
    env = gym.make("lstdmu/GridWorld-v0")
    expert = lstdmu.collect(env, TabularPolicy(best, 4), n_episodes=40, seed=0)
    other = lstdmu.collect(env, "random", n_episodes=40, seed=1)
    paths = {
        "expert.npz": lio.save(expert, folder / "expert.npz"),
        "expert.parquet": lio.save(expert, folder / "expert.parquet"),
        "random.npz": lio.save(other, folder / "random.npz"),
    }
    return paths, best


def _learn(expert, out, *extra):
    return invoke(
        "learn",
        expert,
        "--env",
        "lstdmu/GridWorld-v0",
        "--max-iter",
        6,
        "--no-progress",
        "--out",
        out,
        *extra,
    )


@pytest.mark.parametrize("fmt", ["expert.npz", "expert.parquet"])
def test_learn_writes_loadable_policy_reward_and_iterations(grid_files, tmp_path, fmt):
    paths, best = grid_files
    res = _learn(paths[fmt], tmp_path / "out", "--other", paths["random.npz"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_actions"] == 4
    assert summary["features"] == {"type": "Tabular", "params": {"n_states": 25}}
    policy = load_policy(out / "policy.json")
    chosen = summary["chosen_iteration"]
    again = load_policy(out / f"policies/iter-{chosen:03d}.json")
    states = np.arange(25)
    np.testing.assert_array_equal(policy(states), again(states))
    reward = load_reward(out / "reward.json")
    assert reward.theta.shape == (25,)
    assert len(summary["iterations"]) == len(list((out / "policies").glob("iter-*.json")))
    mixture = load_policy(out / "mixture.json")
    assert np.isclose(mixture.weights.sum(), 1.0)
    assert "chosen: iteration" in res.output and "converged" in res.output
    # the learnt policy runs in the environment: lstdmu collect --policy and lstdmu evaluate
    col = invoke(
        "collect",
        "lstdmu/GridWorld-v0",
        "--policy",
        out / "policy.json",
        "--episodes",
        3,
        "--seed",
        0,
        "--out",
        tmp_path / "run.npz",
    )
    assert col.exit_code == 0, col.output
    ev = invoke(
        "evaluate",
        out / "policy.json",
        "lstdmu/GridWorld-v0",
        "--episodes",
        20,
        "--seed",
        0,
        "--compare",
        f"mixture={out / 'mixture.json'}",
        "--out",
        tmp_path / "eval.json",
    )
    assert ev.exit_code == 0, ev.output
    results = json.loads((tmp_path / "eval.json").read_text())["results"]
    assert set(results) == {"policy", "mixture"} and len(results["policy"]["returns"]) == 20


def test_learn_from_a_local_minari_dataset(grid_files, tmp_path, monkeypatch):
    pytest.importorskip("minari")
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    paths, _ = grid_files
    lio.to_minari(lio.load(paths["expert.npz"]), "lstdmu/grid/expert-v0", env="lstdmu/GridWorld-v0")
    try:
        res = _learn("minari:lstdmu/grid/expert-v0", tmp_path / "out")
        assert res.exit_code == 0, res.output
        assert load_policy(tmp_path / "out" / "policy.json")(np.arange(25)).shape == (25,)
        ev = invoke(
            "evaluate",
            tmp_path / "out" / "policy.json",
            "lstdmu/GridWorld-v0",
            "--episodes",
            5,
            "--seed",
            0,
        )
        assert ev.exit_code == 0 and "policy" in ev.output, ev.output
    finally:
        for dataset_id in list(minari.list_local_datasets()):
            minari.delete_dataset(dataset_id)


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(grid_files, tmp_path, monkeypatch):
    paths, _ = grid_files
    whole = _learn(paths["expert.npz"], tmp_path / "whole", "--other", paths["random.npz"])
    assert whole.exit_code == 0, whole.output
    from lstdmu.irl import LSPISolver

    real = LSPISolver.solve
    calls = {"n": 0}

    def stop_at_third(self, reward):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, reward)

    monkeypatch.setattr(LSPISolver, "solve", stop_at_third)
    cut = _learn(paths["expert.npz"], tmp_path / "cut", "--other", paths["random.npz"])
    assert cut.exit_code == 130
    assert "run the same command again to resume" in cut.output
    kept = json.loads((tmp_path / "cut" / "checkpoint.json").read_text())["iterations"]
    assert [r["iteration"] for r in kept] == [0, 1, 2]
    monkeypatch.setattr(LSPISolver, "solve", real)
    resumed = _learn(paths["expert.npz"], tmp_path / "cut", "--other", paths["random.npz"])
    assert resumed.exit_code == 0 and "resuming: 2 iterations" in resumed.output
    assert (tmp_path / "cut" / "summary.json").read_text() == (
        tmp_path / "whole" / "summary.json"
    ).read_text()


def test_learn_warns_of_many_features_and_not_of_the_horizon_of_cut_episodes(tmp_path):
    """CartPole's expert episodes are cut at 500 steps by the time limit, not ended at a
    goal: no advice to raise gamma (taking it once dropped the return from 495 to 224)."""
    env = gym.make("CartPole-v1")
    data = lstdmu.collect(env, lambda o: (o[:, 2] + o[:, 3] > 0).astype(int), n_episodes=2, seed=0)
    assert not data.terminations.any()
    path = lio.save(data, tmp_path / "cp.npz")
    res = invoke(
        "learn",
        path,
        "--env",
        "CartPole-v1",
        "--features",
        "rbf:5",
        "--max-iter",
        1,
        "--lspi-max-iter",
        1,
        "--no-progress",
        "--out",
        tmp_path / "o",
    )
    assert res.exit_code == 0, res.output
    assert "much shorter than the expert's episodes" not in res.output
    assert "1252 state-action features" in res.output  # (5^4 + 1) x 2
    # vector states: a coarser grid, with the measurement it rests on; no tabular advice
    # (the cost warning alone: the cloning check's warning after the fit names scirl)
    (text,) = [w for w in " ".join(res.output.split()).split("warning:")
               if "state-action features:" in w]  # fmt: skip
    assert "a coarser rbf:K or fourier:ORDER" in text
    assert "(measured, docs/cli.md: MountainCar-v0" in text
    assert "scirl" not in text and "integer states" not in text


def test_learn_advises_another_algorithm_for_many_tabular_features(grid_files, tmp_path,
                                                                   monkeypatch):  # fmt: skip
    """Integer states have no grid to coarsen: the cost advice names what was measured to
    help there (SCIRL, or the kernel solver), never rbf/fourier, and taking it as given
    (as benchmarks/newcomer.py does) runs: a SCIRL policy that acts as the expert on the
    states the expert visits. GridWorld's 100 state-action features stand in for Taxi's
    3000 (the threshold lowered)."""
    from benchmarks.newcomer import advice, with_advice

    from lstdmu.cli import learn as learn_module

    monkeypatch.setattr(learn_module, "SLOW_FEATURES", 50)
    paths, best = grid_files
    args = [paths["expert.npz"], "--other", paths["random.npz"], "--env", "lstdmu/GridWorld-v0",
            "--no-progress", "--max-iter", 2]  # fmt: skip
    res = invoke("learn", *args, "--out", tmp_path / "default")
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    (cost,) = [w for w in text.split("warning:") if "100 state-action features:" in w]
    assert "integer states have no coarser grid" in cost and "--solver kernel" in cost
    assert "rbf" not in cost and "fourier" not in cost
    assert "(measured, benchmarks/NEWCOMER.md: Taxi-v4" in cost
    # the ridge dominates here: no value measured to help, so how to choose one
    (ridge,) = [w for w in text.split("warning:") if "the ridge, not the data" in w]
    assert "no --ridge value is measured to help" in ridge and "with --auto" in ridge
    advised = advice(text)
    assert advised == ["--algorithm", "scirl"]
    # the advice as given, on the command without abbeel-ng's own options
    res = invoke("learn", *with_advice([str(a) for a in args[:-2]], advised), "--out",
                 tmp_path / "advised")  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "advised" / "summary.json").read_text())
    assert summary["algorithm"] == "scirl"
    policy = load_policy(tmp_path / "advised" / "policy.json")
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    v, q, _ = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )
    states = np.unique(lio.load(paths["expert.npz"]).observations)
    chosen = q[states, policy(states)]
    assert np.mean(chosen >= v[states] - 1e-9) >= 0.8, (chosen, v[states])  # optimal (ties too)


def test_learn_warns_of_a_short_horizon_before_a_goal(tmp_path):
    """Episodes of 150 steps that end at a goal and gamma 0.9 (horizon 10): the advice, with
    the measurement it rests on."""
    rng = np.random.default_rng(0)
    n, length = 300, 150
    s = rng.uniform(-1, 1, size=(n, 2))
    ends = np.zeros(n, dtype=bool)
    ends[length - 1 :: length] = True
    data = lstdmu.Transitions(
        observations=s, actions=rng.integers(0, 2, size=n),
        next_observations=np.roll(s, -1, axis=0), terminations=ends,
        truncations=np.zeros(n, dtype=bool),
    )  # fmt: skip
    path = lio.save(data, tmp_path / "goal.npz")
    res = invoke("learn", path, "--features", "rbf:2", "--max-iter", 1, "--lspi-max-iter", 1,
                 "--no-progress", "--out", tmp_path / "o")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "much shorter than the expert's episodes (median 150 steps)" in res.output
    assert "2 of 2 terminated" in res.output and "try --gamma 0.99 (measured" in res.output


def test_feature_specs(tmp_path):
    box_obs = np.random.default_rng(0).uniform(-1, 1, size=(50, 2))
    space = gym.spaces.Box(np.array([-2.0, -np.inf]), np.array([2.0, np.inf]))
    rbf = parse_features("rbf:3", box_obs, observation_space=space)
    assert isinstance(rbf, RBF) and rbf.n_features == 10
    np.testing.assert_allclose(rbf.centers[:, 0].min(), -2.0)  # the space's finite bound
    np.testing.assert_allclose(rbf.centers[:, 1].max(), box_obs[:, 1].max())  # the data's
    box = parse_features("rbf:2:0,1,-5,5", box_obs)
    np.testing.assert_allclose(box.centers, [[0, -5], [0, 5], [1, -5], [1, 5]])
    # a width after '@': that share of the box's range in each dimension (--auto's names)
    wide = parse_features("rbf:7@0.1", box_obs, observation_space=space)
    lo, hi = np.array([-2.0, box_obs[:, 1].min()]), np.array([2.0, box_obs[:, 1].max()])
    np.testing.assert_allclose(wide.sigma, 0.1 * (hi - lo))
    grid7 = parse_features("rbf:7", box_obs, observation_space=space)
    np.testing.assert_allclose(wide.centers, grid7.centers)
    boxed = parse_features("rbf:2:0,1,-5,5@0.25", box_obs)
    np.testing.assert_allclose(boxed.sigma, [0.25, 2.5])
    np.testing.assert_allclose(boxed.centers, box.centers)
    four = parse_features("fourier:2", box_obs)
    assert isinstance(four, Fourier) and four.n_features == 9
    tab = parse_features("tabular", np.arange(7), observation_space=gym.spaces.Discrete(9))
    assert isinstance(tab, Tabular) and tab.n_states == 9
    # a plain callable could not be saved with the policy: refused, saying what to do
    with pytest.raises(DataError, match="got a plain callable: decorate a FeatureMap subclass"):
        parse_features("tests.cli.test_learn:user_features", box_obs)


def user_features(obs):
    """A plain callable, refused by ``--features tests.cli.test_learn:user_features``."""
    return np.c_[np.ones(len(obs)), obs]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("tabular:abc", "expected a positive integer number of states, got 'abc'"),
        ("rbf:0", "expected a positive integer count per dimension, got '0'"),
        ("rbf", "expected rbf:N"),
        ("rbf:2:0,1", "expected 4 numbers"),
        ("rbf:7@", "expected a positive finite width at the end, after '@'"),
        ("rbf:7@-0.1", "expected a positive finite width at the end, after '@'"),
        ("rbf:7@wide", "expected a positive finite width at the end, after '@'"),
        ("rbf:7@inf", "got 'inf'"),
        ("rbf:3@0.1:0,1,0,1", "(rbf:K@W or rbf:K:box@W"),
        ("fourier:-1", "expected a non-negative integer order"),
        ("cubic", "expected one of tabular"),
        ("no_such_module_x:f", "could not be imported"),
        ("tabular", "expected integer states"),
    ],
)
def test_bad_feature_specs_name_what_was_expected(spec, words):
    obs = np.zeros((4, 2))
    with pytest.raises(DataError, match="--features") as info:
        parse_features(spec, obs)
    assert words in str(info.value)


def _bad_cases(paths, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    e = paths["expert.npz"]
    return [
        (["learn", e, "--features", "tabular:abc"], "positive integer number of states"),
        (["learn", e, "--features", "rbf:0"], "positive integer count per dimension"),
        (["learn", e, "--out", a_file], "expected a folder, got the file"),
        (["learn", e, "--out", a_file / "sub"], "expected a folder, got the file"),
        (["learn", e, "--env", "NoSuchEnv-v9"], "registered Gymnasium id"),
        (["learn", e, "--env", "CartPole-v1"], "expected"),  # grid data, CartPole spaces
        (["learn", e, "--env", "lstdmu/GridWorld-v0", "--n-actions", 3], "--n-actions"),
        (["learn", e, "--gamma", 1.5], "--gamma: expected a discount in [0, 1)"),
        (["learn", e, "--algorithm", "nope"], "--algorithm: expected one of"),
        (["learn", tmp_path / "missing.npz"], "missing.npz"),
        (["learn", e, "--other", a_file], "a_file"),
        (["learn", e, "--ridge", -1], "ridge"),
        (["learn", e, "--method", "simplex"], "method"),
    ]


def test_bad_invocations_give_one_error_line_and_exit_2(grid_files, tmp_path):
    paths, _ = grid_files
    for args, words in _bad_cases(paths, tmp_path):
        res = invoke(*args, "--no-progress", *([] if "--out" in args else ["--out", tmp_path]))
        assert res.exit_code == 2, (args, res.output)
        assert "Traceback" not in res.output, (args, res.output)
        errors = [line for line in res.output.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and words in res.output, (args, res.output)


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes into read-only folders"
)
def test_a_read_only_out_folder_is_refused_before_work(grid_files, tmp_path):
    paths, _ = grid_files
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    res = invoke("learn", paths["expert.npz"], "--out", ro / "x")
    assert res.exit_code == 2 and "not writable" in res.output


# ---------------------------------------------- moved from test_experiments
@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    import gymnasium as gym

    from lstdmu.policies import TabularPolicy
    from lstdmu.td import exact

    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    _, _, best = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )
    data = lstdmu.interaction.rollouts.simulate(
        u, TabularPolicy(best, 4), n_episodes=50, horizon=20, seed=np.random.default_rng(0)
    )
    path = tmp_path_factory.mktemp("expert") / "expert.npz"
    lio.save(data, path)
    return path, data


def test_learn_writes_a_valid_summary(expert_file, tmp_path):
    path, data = expert_file
    res = invoke("learn", path, "--features", "tabular:25", "--n-actions", 4, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n_expert_transitions"] == len(data)
    assert summary["iterations"][0]["iteration"] == 0 and summary["iterations"][0]["t"] is None
    assert len(summary["mu_expert"]) == 25
    assert abs(sum(summary["mixture_weights"]) - 1) < 1e-6
    reward = load_reward(tmp_path / "reward.json")
    assert reward.theta.shape == (25,) and isinstance(reward.phi, Tabular)
    assert len(list((tmp_path / "policies").glob("iter-*.json"))) == len(summary["iterations"])


@pytest.mark.parametrize("defect", ["missing", "dtype", "nan"])
def test_learn_rejects_bad_files(expert_file, tmp_path, defect):
    _, data = expert_file
    arrays = {
        k: getattr(data, k)
        for k in ("observations", "actions", "next_observations", "terminations", "truncations")
    }
    if defect == "missing":
        del arrays["actions"]
    elif defect == "dtype":
        arrays["actions"] = arrays["actions"].astype(np.float64) + 0.5
    else:
        arrays["observations"] = arrays["observations"].astype(np.float64)
        arrays["next_observations"] = arrays["next_observations"].astype(np.float64)
        arrays["observations"][3] = np.nan
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    res = invoke("learn", bad, "--out", tmp_path / "o")
    assert res.exit_code == 2
    assert "bad.npz" in res.output
    expected = {"missing": "actions", "dtype": "integer", "nan": "finite"}[defect]
    assert expected in res.output


@pytest.mark.parametrize("algorithm", ["scirl", "csi", "mwal", "lpal"])
def test_every_registered_algorithm_learns_from_the_command_line(grid_files, tmp_path, algorithm):
    from lstdmu.irl import ALGORITHMS

    assert algorithm in ALGORITHMS
    paths, _ = grid_files
    res = invoke(
        "learn",
        paths["expert.npz"],
        "--env",
        "lstdmu/GridWorld-v0",
        "--no-progress",
        "--out",
        tmp_path / "o",
        "--other",
        paths["random.npz"],
        "--algorithm",
        algorithm,
    )
    assert res.exit_code == 0, res.output
    policy = load_policy(tmp_path / "o" / "policy.json")
    reward = load_reward(tmp_path / "o" / "reward.json")
    assert reward.theta.ndim == 1
    ev = lstdmu.evaluate(policy, "lstdmu/GridWorld-v0", n_episodes=5, seed=0)
    assert len(ev.returns) == 5


def test_csi_with_the_authors_kernel_regressor_from_the_command_line(grid_files, tmp_path):
    """--option regressor=svr: the reward saved is the SVR's kernel reward, with its options
    in summary.json; a regressor CSI does not know is one error line, exit 2."""
    from lstdmu.policies.rewards import KernelStateActionReward

    paths, _ = grid_files
    args = ["learn", paths["expert.npz"], "--env", "lstdmu/GridWorld-v0", "--no-progress"]
    args += ["--other", paths["random.npz"], "--algorithm", "csi"]
    res = invoke(*args, "--option", "regressor=svr", "--option", "kernel_gamma=5", "--out",
                 tmp_path / "o")  # fmt: skip
    assert res.exit_code == 0, res.output
    reward = load_reward(tmp_path / "o" / "reward.json")
    assert isinstance(reward, KernelStateActionReward) and reward.kernel_gamma == 5.0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["options"] == {"regressor": "svr", "kernel_gamma": 5}
    bad = invoke(*args, "--option", "regressor=lasso", "--out", tmp_path / "bad")
    assert bad.exit_code == 2 and len(_error_lines(bad)) == 1, bad.output
    assert "expected one of ('ridge', 'svr')" in bad.output and "'lasso'" in bad.output


# ------------------------------------------- a checkpoint is verified, not trusted
def _grid_learn(paths, out, *extra):
    return _learn(paths["expert.npz"], out, "--other", paths["random.npz"], *extra)


def _error_lines(res):
    return [line for line in res.output.splitlines() if line.startswith("error:")]


@pytest.fixture(scope="module")
def finished_run(grid_files, tmp_path_factory):
    """A finished learn run (its folder), to copy and tamper with."""
    paths, _ = grid_files
    out = tmp_path_factory.mktemp("finished") / "out"
    res = _grid_learn(paths, out)
    assert res.exit_code == 0, res.output
    state = json.loads((out / "checkpoint.json").read_text())
    assert len(state["iterations"]) >= 4  # pi^(0) and three more, for the swaps below
    return out


def _reseal(state):
    """The content digest recomputed, as someone editing the file on purpose would."""
    from lstdmu.irl.checkpoint import _sha256_json

    body = {k: v for k, v in state.items() if k != "content_sha256"}
    return {**body, "content_sha256": _sha256_json(body)}


def _edit_mu(out, state):
    state["iterations"][2]["mu"][0] += 1.0


def _swap_files(out, state):
    its = state["iterations"]
    its[1]["policy_file"], its[2]["policy_file"] = its[2]["policy_file"], its[1]["policy_file"]


def _swap_files_resealed(out, state):
    _swap_files(out, state)
    return _reseal(state)


def _outside(name):
    def tamper(out, state):
        (out / "x.json").write_bytes((out / "policies" / "iter-001.json").read_bytes())
        state["iterations"][1]["policy_file"] = name if name else str(out / "x.json")
        return _reseal(state)

    return tamper


def _no_digest(out, state):
    del state["content_sha256"]


def _policy_replaced(out, state):
    from lstdmu.policies import ConstantPolicy
    from lstdmu.policies.serialize import save_policy

    save_policy(ConstantPolicy(3, 4), out / "policies" / "iter-002")


def _arrays_edited(out, state):
    (npz,) = (out / "policies").glob("iter-003.*.npz")
    blob = bytearray(npz.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    npz.write_bytes(bytes(blob))


def _policy_removed(out, state):
    (out / "policies" / "iter-001.json").unlink()


TAMPERING = {
    "edited mu": (_edit_mu, "does not match its content_sha256"),
    "swapped policy files": (_swap_files, "does not match its content_sha256"),
    "swapped policy files, digest recomputed": (_swap_files_resealed, "expected 'iter-001.json'"),
    "path outside (..)": (_outside("../x.json"), "expected 'iter-001.json'"),
    "absolute path": (_outside(None), "expected 'iter-001.json'"),
    "digest removed": (_no_digest, "no content_sha256"),
    "policy file replaced": (_policy_replaced, "policies/iter-002.json changed after"),
    "policy file removed": (_policy_removed, "iter-001.json"),
    "policy arrays edited": (_arrays_edited, "expected the arrays whose SHA-256"),
}


@pytest.mark.parametrize("case", list(TAMPERING))
def test_a_changed_checkpoint_is_refused_and_fresh_recomputes_it(
    grid_files, finished_run, tmp_path, case
):
    import shutil

    paths, _ = grid_files
    tamper, words = TAMPERING[case]
    out = tmp_path / "out"
    shutil.copytree(finished_run, out)
    before = (out / "summary.json").read_text()
    state = json.loads((out / "checkpoint.json").read_text())
    state = tamper(out, state) or state
    (out / "checkpoint.json").write_text(json.dumps(state))
    res = _grid_learn(paths, out)
    assert res.exit_code == 2, res.output
    assert "resuming" not in res.output and "Traceback" not in res.output
    errors = _error_lines(res)
    assert len(errors) == 1 and "checkpoint.json" in errors[0] and words in errors[0], res.output
    assert "--fresh" in errors[0]
    assert (out / "summary.json").read_text() == before  # nothing written
    again = _grid_learn(paths, out, "--fresh")
    assert again.exit_code == 0 and "resuming" not in again.output, again.output
    assert (out / "summary.json").read_text() == before
    assert sorted(os.listdir(out / "policies")) == sorted(os.listdir(finished_run / "policies"))


def test_a_deeply_nested_checkpoint_gives_one_error_line(grid_files, tmp_path):
    paths, _ = grid_files
    out = tmp_path / "out"
    out.mkdir()
    (out / "checkpoint.json").write_text("[" * 100_000 + "]" * 100_000)
    res = _grid_learn(paths, out)
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    errors = _error_lines(res)
    assert len(errors) == 1 and "nested at most 64 levels" in errors[0], res.output


def test_a_resumed_run_that_diverges_rewrites_the_iterations_after(
    grid_files, finished_run, tmp_path
):
    """A checkpoint whose iteration 2 differs (another machine's rounding, say) is
    replayed up to there and computed from there on: files as a fresh run's."""
    import shutil

    from lstdmu.policies import ConstantPolicy
    from lstdmu.policies.serialize import save_policy

    paths, _ = grid_files
    out = tmp_path / "out"
    shutil.copytree(finished_run, out)
    state = json.loads((out / "checkpoint.json").read_text())
    rec = state["iterations"][2]
    rec["theta"][0] += 1e-3
    written = save_policy(ConstantPolicy(3, 4), out / "policies" / "iter-002")
    import hashlib

    rec["policy_sha256"] = hashlib.sha256(written.read_bytes()).hexdigest()
    (out / "checkpoint.json").write_text(json.dumps(_reseal(state)))
    res = _grid_learn(paths, out)
    assert res.exit_code == 0 and "resuming" in res.output, res.output
    assert (out / "summary.json").read_text() == (finished_run / "summary.json").read_text()
    for name in ("iter-002.json", "iter-003.json"):
        np.testing.assert_array_equal(
            load_policy(out / "policies" / name)(np.arange(25)),
            load_policy(finished_run / "policies" / name)(np.arange(25)),
        )
    assert json.loads((out / "checkpoint.json").read_text()) == json.loads(
        (finished_run / "checkpoint.json").read_text()
    )
    assert sorted(os.listdir(out / "policies")) == sorted(os.listdir(finished_run / "policies"))


# ------------------------------------------------ one run per output folder
def test_a_second_run_on_a_held_folder_fails_fast(grid_files, tmp_path):
    import subprocess
    import sys

    paths, _ = grid_files
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from lstdmu._lock import folder_lock\n"
            f"with folder_lock({str(out)!r}):\n print('held', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        res = _grid_learn(paths, out)
        assert res.exit_code == 2, res.output
        errors = _error_lines(res)
        assert len(errors) == 1 and ".lstdmu.lock" in errors[0], res.output
        assert f"process {holder.pid}" in errors[0]
        assert "expert:" not in res.output  # refused before loading anything
        assert sorted(p.name for p in out.iterdir()) == [".lstdmu.lock"]
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0
    res = _grid_learn(paths, out)
    assert res.exit_code == 0, res.output
    assert not (out / ".lstdmu.lock").exists()


def test_the_folder_is_held_for_the_whole_run(grid_files, tmp_path, monkeypatch):
    fcntl = pytest.importorskip("fcntl")

    import lstdmu.policies.serialize
    from lstdmu.irl import LSPISolver

    paths, _ = grid_files
    out = tmp_path / "out"
    seen = []

    def held():
        try:
            fd = os.open(out / ".lstdmu.lock", os.O_RDONLY)
        except FileNotFoundError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        finally:
            os.close(fd)
        return False

    real_solve, real_save = LSPISolver.solve, lstdmu.policies.serialize.save_reward

    def solve(self, reward):
        seen.append(held())
        return real_solve(self, reward)

    def save_reward(*args, **kwargs):
        seen.append(held())
        return real_save(*args, **kwargs)

    monkeypatch.setattr(LSPISolver, "solve", solve)
    monkeypatch.setattr(lstdmu.policies.serialize, "save_reward", save_reward)
    res = _grid_learn(paths, out)
    assert res.exit_code == 0, res.output
    assert len(seen) >= 2 and all(seen), seen
    assert not (out / ".lstdmu.lock").exists()


# ------------------------------------------------ options checked before any work
@pytest.mark.parametrize(
    ("option", "value", "allowed"),
    [
        ("--eps", "-1", "a finite number >= 0"),
        ("--eps", "nan", "a finite number >= 0"),
        ("--max-iter", "0", "an integer >= 1"),
        ("--max-iter", "-3", "an integer >= 1"),
        ("--ridge", "-1", "a finite number >= 0"),
        ("--ridge", "inf", "a finite number >= 0"),
        ("--gamma", "1", "a discount in [0, 1)"),
        ("--gamma", "nan", "a discount in [0, 1)"),
        ("--lspi-eps", "-0.5", "a finite number >= 0"),
        ("--lspi-max-iter", "0", "an integer >= 1"),
        ("--n-actions", "0", "an integer >= 1"),
    ],
)
def test_a_bad_number_is_refused_before_work_and_leaves_nothing(
    grid_files, tmp_path, option, value, allowed
):
    paths, _ = grid_files
    out = tmp_path / "new" / "out"
    res = _grid_learn(paths, out, option, value)
    assert res.exit_code == 2, res.output
    given = repr(int(value)) if allowed.startswith("an integer") else repr(float(value))
    assert _error_lines(res) == [f"error: {option}: expected {allowed}, got {given}"]
    assert "expert:" not in res.output  # nothing loaded
    assert not (tmp_path / "new").exists()


def test_the_corrected_command_runs_after_a_refusal_in_a_used_folder(
    grid_files, finished_run, tmp_path
):
    import shutil

    paths, _ = grid_files
    out = tmp_path / "out"
    shutil.copytree(finished_run, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    for bad in (["--ridge", "-1"], ["--max-iter", "-3"], ["--method", "simplex"]):
        res = _grid_learn(paths, out, *bad)
        assert res.exit_code == 2 and bad[0] in res.output, res.output
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    res = _grid_learn(paths, out, "--ridge", "0.1")
    assert res.exit_code == 0 and "resuming" in res.output, res.output


def test_a_run_refused_on_its_data_leaves_no_folder(grid_files, tmp_path):
    res = invoke("learn", tmp_path / "missing.npz", "--no-progress", "--out", tmp_path / "a" / "b")
    assert res.exit_code == 2 and len(_error_lines(res)) == 1, res.output
    assert not (tmp_path / "a").exists()


# ------------------------------------------------ summary: what was actually used
def test_summary_names_the_estimator_rule_and_options_used(grid_files, finished_run, tmp_path):
    summary = json.loads((finished_run / "summary.json").read_text())
    assert summary["estimator"] == "lstd"  # the default for tabular features
    assert summary["select"] == "estimate" == summary["chosen_by"]  # tabular's default rule
    options = summary["algorithm_options"]
    assert options["method"] == "max_margin" and options["max_iter"] == 6  # tabular's step
    assert summary["method"] == "max_margin"  # the resolved default, not None
    assert options["select"] == "estimate"
    assert options["estimator"]["class"] == "LSTDEstimator"
    assert options["estimator"]["ridge"] == 0.1
    assert options["solver"]["class"] == "LSPISolver"
    paths, _ = grid_files
    res = _grid_learn(paths, tmp_path / "o", "--select", "first", "--max-iter", 2)
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["estimator"] == "lstd" and summary["select"] == "first"
    assert summary["algorithm_options"]["max_iter"] == 2
    res = invoke(
        "learn",
        paths["expert.npz"],
        "--env",
        "lstdmu/GridWorld-v0",
        "--no-progress",
        "--out",
        tmp_path / "s",
        "--algorithm",
        "scirl",
    )
    assert res.exit_code == 0, res.output
    options = json.loads((tmp_path / "s" / "summary.json").read_text())["algorithm_options"]
    assert options["missing_next"] == "drop" and options["gamma"] == 0.9


def test_the_solver_is_chosen_on_the_command_line(grid_files, tmp_path):
    """``--solver kernel`` on tabular data: every iteration's policy is the exact optimum
    of the batch's empirical MDP, a TabularPolicy; an unknown solver is one error line."""
    paths, _ = grid_files
    out = tmp_path / "kernel"
    res = _learn(paths["expert.npz"], out, "--other", paths["random.npz"], "--solver", "kernel")
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"] == "kernel"
    policy = load_policy(out / "policy.json")
    assert isinstance(policy, TabularPolicy)
    res = _learn(paths["expert.npz"], tmp_path / "bad", "--solver", "qlearning")
    assert res.exit_code == 2
    (line,) = _error_lines(res)  # a user's solver registered by another test may follow
    assert line.startswith("error: --solver: expected one of ['fqi', 'kernel', 'lspi'")
    assert line.endswith("], got 'qlearning'")
    assert not (tmp_path / "bad").exists()


# ------------------------------------------------ --option: every algorithm's options
@pytest.mark.parametrize(
    ("algorithm", "option", "words"),
    [
        ("mwal", "bogus=1", "--option bogus: expected one of mwal's options ['n_iter', "),
        ("abbeel-ng", "n_iter=3", "--option n_iter: expected one of abbeel-ng's options"),
        ("mwal", "n_iter=abc", "option 'n_iter' of mwal: expected int, got 'abc' (str)"),
        ("mwal", "n_iter=2.5", "option 'n_iter' of mwal: expected int, got 2.5 (float)"),
        ("abbeel-ng", "record_picks=1", "expected bool, got 1 (int)"),
        ("bc", "seed=x", "option 'seed' of bc: expected int, got 'x' (str)"),
        ("mwal", "n_iter", "--option: expected KEY=VALUE"),
    ],
)
def test_a_bad_option_is_refused_before_work_and_leaves_nothing(
    grid_files, tmp_path, algorithm, option, words
):
    paths, _ = grid_files
    out = tmp_path / "new" / "out"
    res = invoke("learn", paths["expert.npz"], "--env", "lstdmu/GridWorld-v0", "--no-progress",
                 "--out", out, "--algorithm", algorithm, "--option", option)  # fmt: skip
    assert res.exit_code == 2, res.output
    assert len(_error_lines(res)) == 1 and words in _error_lines(res)[0], res.output
    assert "expert:" not in res.output  # nothing loaded
    assert not (tmp_path / "new").exists()


def test_options_reach_the_algorithm_and_are_part_of_the_checkpoint(grid_files, tmp_path):
    paths, _ = grid_files
    args = ["learn", paths["expert.npz"], "--env", "lstdmu/GridWorld-v0", "--no-progress",
            "--algorithm", "mwal", "--out", tmp_path / "m"]  # fmt: skip
    res = invoke(*args, "--option", "n_iter=3", "--option", "terminal=absorbing")
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert summary["options"] == {"n_iter": 3, "terminal": "absorbing"}
    assert summary["algorithm_options"]["n_iter"] == 3
    assert summary["algorithm_options"]["terminal"] == "absorbing"
    ckpt = json.loads((tmp_path / "m" / "checkpoint.json").read_text())
    assert len(ckpt["iterations"]) == 3  # one solve per round
    again = invoke(*args, "--option", "n_iter=3", "--option", "terminal=absorbing")
    assert again.exit_code == 0 and "resuming: 3 iterations" in again.output, again.output
    other = invoke(*args, "--option", "n_iter=3")  # another game: another run's folder
    assert other.exit_code == 2 and "other data or settings" in other.output, other.output


def test_the_final_re_solve_is_an_option_and_its_decision_is_in_the_summary(grid_files, tmp_path):
    """``--option final_solver=kernel`` re-solves the chosen reward after the loop
    (lstdmu.irl.final); ``final_rule=always`` hands that policy over, and summary.json
    says which policy was kept and by what rule."""
    paths, _ = grid_files
    out = tmp_path / "f"
    res = _grid_learn(paths, out, "--max-iter", "3", "--option", "final_solver=kernel",
                      "--option", "final_rule=always")  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["options"] == {"final_solver": "kernel", "final_rule": "always"}
    assert summary["final"]["kept"] == "final" and summary["final"]["rule"] == "always"
    assert summary["final"]["solver"] == "KernelSolver"
    bad = _grid_learn(paths, tmp_path / "bad", "--option", "final_solver=nope")
    assert bad.exit_code == 2 and len(_error_lines(bad)) == 1, bad.output
    assert "final_solver" in _error_lines(bad)[0]
