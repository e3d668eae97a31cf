"""lstdmu.evaluate / compare and ``lstdmu evaluate``: exact values, seeds, files, errors."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from typer.testing import CliRunner

from lstdmu import DataError, exact
from lstdmu.cli import app
from lstdmu.features import RBF, StateAction
from lstdmu.features import grid as grid_points
from lstdmu.interaction.evaluation import (
    Evaluation,
    check_policy,
    compare,
    episode_seeds,
    evaluate,
    load_results,
    save_results,
)
from lstdmu.policies import (
    ConstantPolicy,
    GreedyBank,
    GreedyPolicy,
    MixturePolicy,
    TabularPolicy,
    UniformPolicy,
)
from lstdmu.policies.serialize import save_policy

GRID_ID = "lstdmu/GridWorld-v0"
H = 20  # the GridWorld's time limit
runner = CliRunner()


def lean(obs):
    """CartPole, written for one observation."""
    return int(obs[2] > 0)


def within(ev: Evaluation, truth: float, k: float = 4.5) -> bool:
    se = ev.std / np.sqrt(ev.n_episodes)
    return abs(ev.mean - truth) <= k * se + 1e-9


# ------------------------------------------------------------------ exact values
def test_gridworld_returns_match_exact_values_in_expectation(grid):
    # E[sum_t gamma^t r_t]: reward 1 on entering the goal at step T, i.e. gamma^(T-1)
    # 1[T <= H]; exact's finite-horizon value counts the goal's R = 1 at gamma^T.
    p, term, r = grid.p, grid.terminal, grid.rewards

    def truth(table, gamma):
        v = exact.feature_expectations_finite_horizon(p, table, r, gamma, H, term)[0]
        return v / gamma

    ev = evaluate(grid.expert, GRID_ID, 600, 0, gamma=0.9)
    assert ev.std > 0.01 and within(ev, truth(grid.pi_star, 0.9))
    assert ev.share_terminated == pytest.approx(truth(grid.pi_star, 1.0), abs=0.01)
    uniform = np.full((25, 4), 0.25)
    ev = evaluate("random", GRID_ID, 800, 1)
    assert within(ev, truth(uniform, 1.0))
    assert np.all(ev.returns == ev.terminated)  # return 1 exactly when the goal is reached
    np.testing.assert_array_equal(ev.lengths[ev.truncated], H)
    # a mixture: its value is the weighted values of its components
    mix = MixturePolicy([grid.expert, UniformPolicy(4)], [0.3, 0.7])
    ev = evaluate(mix, GRID_ID, 600, 2, gamma=0.9)
    want = 0.3 * truth(grid.pi_star, 0.9) + 0.7 * truth(uniform, 0.9)
    assert within(ev, want)
    assert 0.6 < np.mean(ev.components == 1) < 0.8
    # and each episode's outcome is that of its component
    for c, table in enumerate((grid.pi_star, uniform)):
        rows = ev.components == c
        part = Evaluation(ev.returns[rows], ev.lengths[rows], ev.terminated[rows],
                          ev.truncated[rows], ev.reset_seeds[rows], 0)  # fmt: skip
        assert within(part, truth(table, 0.9))
    assert truth(uniform, 0.9) < 0.5 * truth(grid.pi_star, 0.9)  # they differ


def test_discounted_returns_are_the_discounted_rewards():
    ev1 = evaluate(ConstantPolicy(1), "CartPole-v1", 5, 3)
    ev2 = evaluate(ConstantPolicy(1), "CartPole-v1", 5, 3, gamma=0.5)
    np.testing.assert_array_equal(ev1.returns, ev1.lengths)  # reward 1 per step
    np.testing.assert_allclose(ev2.returns, (1 - 0.5**ev1.lengths) / 0.5)


# ------------------------------------------------------------------ seeds
def test_same_seed_same_result_other_seed_other_result():
    a = evaluate(UniformPolicy(2), "CartPole-v1", 20, 7)
    b = evaluate(UniformPolicy(2), "CartPole-v1", 20, 7)
    c = evaluate(UniformPolicy(2), "CartPole-v1", 20, 8)
    for field in ("returns", "lengths", "terminated", "truncated", "reset_seeds"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.ci == b.ci
    assert not np.array_equal(a.returns, c.returns)


def test_episode_seeds_depend_on_seed_and_index_only():
    long, short = episode_seeds(5, 50), episode_seeds(5, 10)
    np.testing.assert_array_equal(long[:10], short)
    assert len(set(long.tolist())) == 50 and long.min() >= 0 and long.max() < 2**32
    assert not np.array_equal(episode_seeds(6, 10), short)
    with pytest.raises(DataError, match="non-negative integer"):
        episode_seeds(-1, 3)


class StartRecorder(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.starts = []

    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        self.starts.append(np.array(obs))
        return obs, info


def test_compare_uses_the_same_start_states_for_every_policy():
    env = StartRecorder(gym.make("CartPole-v1"))
    res = compare({"lean": lean, "left": ConstantPolicy(0), "random": "random"}, env, 12, 4)
    assert list(res) == ["lean", "left", "random"]
    # all three are probed (one reset each) before any runs, then 12 episodes each
    assert len(env.starts) == 3 + 3 * 12
    runs = [env.starts[3 + i * 12 : 3 + (i + 1) * 12] for i in range(3)]
    for other in runs[1:]:
        np.testing.assert_array_equal(np.stack(runs[0]), np.stack(other))
    assert len({s.tobytes() for s in runs[0]}) == 12  # different start states per episode
    for ev in res.values():
        np.testing.assert_array_equal(ev.reset_seeds, episode_seeds(4, 12))
    assert res["lean"].mean > res["left"].mean  # not a vacuous comparison


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP,
                                  AutoresetMode.DISABLED], ids=lambda m: m.name)  # fmt: skip
@pytest.mark.parametrize("policy", ["lean", "uniform", "mixture"])
def test_a_vector_env_gives_the_episodes_of_one_env(mode, policy):
    pol = {
        "lean": lean,
        "uniform": UniformPolicy(2),
        "mixture": MixturePolicy([UniformPolicy(2), ConstantPolicy(1)], [0.5, 0.5]),
    }[policy]
    one = evaluate(pol, "CartPole-v1", 11, 9)
    envs = SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 3, autoreset_mode=mode)
    many = evaluate(pol, envs, 11, 9)
    for field in ("returns", "lengths", "terminated", "truncated", "reset_seeds"):
        np.testing.assert_array_equal(getattr(one, field), getattr(many, field))
    if policy == "mixture":
        np.testing.assert_array_equal(one.components, many.components)


def test_a_native_vector_env_runs_in_seeded_waves():
    def native():
        return gym.make_vec("CartPole-v1", num_envs=4, vectorization_mode="vector_entry_point")

    a = evaluate(lean, native(), 10, 3)
    b = evaluate(lean, native(), 10, 3)
    np.testing.assert_array_equal(a.returns, b.returns)
    assert a.n_episodes == 10 and a.terminated.all()
    # waves of 4, 4, 2 episodes, each reset with the seed of its first episode
    s = episode_seeds(3, 10)
    np.testing.assert_array_equal(a.reset_seeds, np.repeat(s[[0, 4, 8]], [4, 4, 2]))
    res = compare({"lean": lean, "random": "random"}, native(), 10, 3)
    np.testing.assert_array_equal(res["lean"].returns, a.returns)
    np.testing.assert_array_equal(res["lean"].reset_seeds, res["random"].reset_seeds)
    assert not np.array_equal(evaluate(lean, native(), 10, 4).returns, a.returns)


def test_gridworld_vector_env_and_a_batch_policy():
    table = np.random.default_rng(0).integers(4, size=25)
    one = evaluate(TabularPolicy(table, 4), GRID_ID, 30, 1)
    envs = gym.make_vec(GRID_ID, num_envs=4)
    many = evaluate(lambda s: table[s], envs, 30, 1)  # a batch callable on (m,) states
    np.testing.assert_array_equal(one.returns, many.returns)
    np.testing.assert_array_equal(one.lengths, many.lengths)


# ------------------------------------------------------------------ result
@settings(max_examples=30, deadline=None)
@given(
    returns=hnp.arrays(np.float64, st.integers(2, 60), elements=st.floats(-100, 100, width=32)),
    seed=st.integers(0, 2**20),
)
def test_the_ci_contains_the_mean(returns, seed):
    n = len(returns)
    ev = Evaluation(returns, np.ones(n, dtype=np.int64), np.zeros(n, bool), np.ones(n, bool),
                    np.arange(n), seed)  # fmt: skip
    lo, hi = ev.ci
    assert lo <= ev.mean + 1e-9 * (1 + abs(ev.mean)) and ev.mean - 1e-9 * (1 + abs(ev.mean)) <= hi
    assert ev.min <= lo and hi <= ev.max
    assert ev.share_terminated + ev.share_truncated == 1.0


def test_ci_is_seeded_and_degenerate_when_returns_are_equal():
    r = np.random.default_rng(0).normal(size=40)
    n = len(r)
    parts = (np.ones(n, dtype=np.int64), np.zeros(n, bool), np.ones(n, bool), np.arange(n))
    assert Evaluation(r, *parts, seed=1).ci == Evaluation(r, *parts, seed=1).ci
    lo, hi = Evaluation(r, *parts, seed=1).ci
    assert 0.4 < (hi - lo) / (2 * 1.96 * r.std(ddof=1) / np.sqrt(n)) < 1.6  # about +-1.96 se
    assert Evaluation(np.full(n, 3.0), *parts, seed=1).ci == (3.0, 3.0)
    with pytest.raises(DataError, match="lengths of shape"):
        Evaluation(r, parts[0][:3], *parts[1:], seed=0)


def test_json_and_csv_round_trip(tmp_path):
    res = compare({"lean": lean, "mix": MixturePolicy([ConstantPolicy(0), lean], [0.5, 0.5])},
                  "CartPole-v1", 8, 2)  # fmt: skip
    json_path, csv_path = save_results(res, tmp_path / "res.json")
    assert csv_path == tmp_path / "res.csv"
    back = load_results(json_path)
    assert list(back) == list(res)
    for k, ev in res.items():
        got = back[k]
        for field in ("returns", "lengths", "terminated", "truncated", "reset_seeds"):
            np.testing.assert_array_equal(getattr(got, field), getattr(ev, field))
        assert got.ci == ev.ci and got.to_dict() == ev.to_dict()
        assert (got.policy, got.env, got.seed) == (k, "CartPole-v1", 2)
    np.testing.assert_array_equal(back["mix"].components, res["mix"].components)
    assert back["lean"].components is None
    d = json.loads(json_path.read_text())["results"]["lean"]
    assert d["mean"] == res["lean"].mean and d["ci_low"] == res["lean"].ci[0]
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 16
    for k, ev in res.items():
        mine = [row for row in rows if row["policy"] == k]
        np.testing.assert_array_equal([float(x["return"]) for x in mine], ev.returns)
        np.testing.assert_array_equal([int(x["length"]) for x in mine], ev.lengths)
        np.testing.assert_array_equal([x["terminated"] == "1" for x in mine], ev.terminated)
        np.testing.assert_array_equal([int(x["reset_seed"]) for x in mine], ev.reset_seeds)
    assert {row["component"] for row in rows if row["policy"] == "lean"} == {""}
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(DataError, match="expected format 'lstdmu.interaction.evaluation'"):
        load_results(tmp_path / "bad.json")


def test_max_steps_cuts_episodes_as_truncated_and_progress_is_called():
    seen = []
    ev = evaluate(ConstantPolicy(0), GRID_ID, 6, 0, max_steps=5, progress=seen.append)
    np.testing.assert_array_equal(ev.lengths, 5)
    assert ev.truncated.all() and ev.share_truncated == 1.0 and seen == [1] * 6
    envs = gym.make_vec(GRID_ID, num_envs=4)
    assert (evaluate(ConstantPolicy(0), envs, 6, 0, max_steps=5).lengths == 5).all()


def test_saved_policy_paths_are_loaded(tmp_path, grid):
    save_policy(grid.expert, tmp_path / "expert")
    ev = evaluate(tmp_path / "expert.json", GRID_ID, 10, 0)
    assert ev.policy == "expert"
    np.testing.assert_array_equal(ev.returns, evaluate(grid.expert, GRID_ID, 10, 0).returns)


# ------------------------------------------------------------------ bad input
def pendulum_greedy():
    psi = StateAction(RBF(grid_points([-1, 0, 1], [-1, 0, 1])), 3)
    return GreedyPolicy(np.zeros(psi.n_features), psi)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((ConstantPolicy(0), "NoSuchEnv-v0", 3, 0), "expected a registered Gymnasium id"),
        ((ConstantPolicy(0), "Pendulum-v1", 3, 0), "expected a Discrete action space"),
        ((ConstantPolicy(0), GRID_ID, 0, 0), "n_episodes: expected a positive integer"),
        ((ConstantPolicy(0), GRID_ID, 3, -2), "seed: expected a non-negative integer"),
        ((pendulum_greedy(), "CartPole-v1", 3, 0), "3 actions"),
        ((TabularPolicy(np.zeros(25, dtype=int), 2), "CartPole-v1", 3, 0),
         r"observations of shape \(\)"),
        ((lambda o: 0.5, "CartPole-v1", 3, 0), r"<lambda>: policy: expected .*returned float 0\.5"),
        ((GreedyBank([pendulum_greedy()]), "lstdmu/InvertedPendulum-v0", 3, 0), "a bank"),
        (("no/such/policy.json", GRID_ID, 3, 0), "could not read no/such/policy.json"),
    ],
)  # fmt: skip
def test_evaluate_refuses_bad_input(args, message):
    with pytest.raises(DataError, match=message):
        evaluate(*args)


def test_misfits_are_found_before_any_episode():
    steps = []

    class Watched(gym.Wrapper):
        def step(self, action):
            steps.append(action)
            return super().step(action)

    env = Watched(gym.make("CartPole-v1"))
    with pytest.raises(DataError, match="TabularPolicy"):
        compare({"ok": lean, "bad": TabularPolicy(np.zeros(25, dtype=int), 2)}, env, 5, 0)
    assert steps == []
    check_policy(lean, env)
    assert steps == []  # the probe calls the policy, never steps


# ------------------------------------------------------------------ CLI
@pytest.fixture
def saved(tmp_path, grid):
    save_policy(grid.expert, tmp_path / "expert")
    save_policy(TabularPolicy(np.full(25, 2), 4), tmp_path / "east")
    return tmp_path


def test_cli_table_files_and_figure(saved, grid):
    out, fig = saved / "res" / "eval.json", saved / "eval.png"
    r = runner.invoke(app, [
        "evaluate", str(saved / "expert.json"), GRID_ID, "--episodes", "40", "--seed", "3",
        "--compare", str(saved / "east.json"), "--compare", f"tabular={saved / 'expert.json'}",
        "--random", "--out", str(out), "--figure", str(fig), "--num-envs", "2",
    ])  # fmt: skip
    assert r.exit_code == 0, r.output
    want = compare({"expert": grid.expert, "east": TabularPolicy(np.full(25, 2), 4),
                    "random": "random"}, GRID_ID, 40, 3)  # fmt: skip
    for header in ("policy", "mean", "std", "95% CI", "min", "max", "mean length",
                   "% terminated", "% truncated"):  # fmt: skip
        assert header in r.output
    lines = {line.split()[1]: line for line in r.output.splitlines() if line.startswith("│")}
    assert set(lines) >= {"expert", "east", "tabular", "random"}
    for name, ev in want.items():
        lo, hi = ev.ci
        assert f"{ev.mean:.4g}" in lines[name] and f"[{lo:.4g}, {hi:.4g}]" in lines[name]
        assert f"{100 * ev.share_terminated:.1f}" in lines[name]
    back = load_results(out)
    assert list(back) == ["expert", "east", "tabular", "random"]
    np.testing.assert_array_equal(back["random"].returns, want["random"].returns)
    np.testing.assert_array_equal(back["tabular"].returns, back["expert"].returns)
    assert (saved / "res" / "eval.csv").exists()
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Traceback" not in r.output


def test_cli_greedy_and_mixture_policies_on_cartpole(tmp_path):
    psi = StateAction(RBF(np.zeros((1, 4)), 1.0, bias=False), 2)
    greedy = GreedyPolicy(np.array([0.0, 1.0]), psi)  # always push right: falls fast
    lean_rbf = RBF(np.array([[0, 0, 0.05, 0], [0, 0, -0.05, 0]]), 0.05, bias=False)
    leaning = GreedyPolicy(np.array([0.0, 1.0, 1.0, 0.0]), StateAction(lean_rbf, 2))
    mix = MixturePolicy([greedy, leaning], [0.5, 0.5])
    save_policy(greedy, tmp_path / "right")
    save_policy(mix, tmp_path / "mix")
    r = runner.invoke(app, ["evaluate", str(tmp_path / "right.json"), "CartPole-v1",
                            "--compare", str(tmp_path / "mix.json"), "--episodes", "12",
                            "--num-envs", "3", "--out", str(tmp_path / "r.json")])  # fmt: skip
    assert r.exit_code == 0, r.output
    want = compare({"right": greedy, "mix": mix}, "CartPole-v1", 12, 0)
    got = load_results(tmp_path / "r.json")
    for k in want:
        np.testing.assert_array_equal(got[k].returns, want[k].returns)
    np.testing.assert_array_equal(got["mix"].components, want["mix"].components)
    assert want["mix"].mean > want["right"].mean  # the leaning component balances longer


def test_cli_runs_a_random_policy_alone():
    r = runner.invoke(app, ["evaluate", "random", "CartPole-v1", "--episodes", "5"])
    assert r.exit_code == 0, r.output
    assert "random" in r.output and "CartPole-v1: 5 episodes, seed 0" in r.output


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("unknown env", "expected a registered Gymnasium id, got 'NoSuchEnv-v0'"),
        ("obs shape", "expected observations of shape (), got observation space Box"),
        ("action count", "expected an environment with 3 actions, got action space Discrete(4)"),
        ("episodes 0", "--episodes: expected a positive number of episodes, got 0"),
        ("negative seed", "--seed: expected a non-negative integer, got -1"),
        ("continuous actions", "ENV: expected a Discrete action space"),
        ("missing policy", "could not read"),
        ("corrupt policy", "expected a JSON document"),
        ("other JSON", "expected format 'lstdmu.policy'"),
        ("out is a folder", "--out: expected a file path, got the folder"),
        ("out unwritable", "--out: expected a writable folder"),
        ("out not json", "--out: expected a FILE.json path"),
        ("figure suffix", "--figure: expected a .png, .pdf, .svg path"),
        ("num envs 0", "--num-envs: expected at least 1 sub-environment, got 0"),
        ("bad compare", "could not read"),
    ],
)
def test_cli_bad_input_is_one_error_line(saved, case, message):
    expert, env = str(saved / "expert.json"), GRID_ID
    save_policy(TabularPolicy(np.zeros(25, dtype=int), 3), saved / "three")
    save_policy(TabularPolicy(np.zeros(25, dtype=int), 2), saved / "two")
    (saved / "corrupt.json").write_text("{not json")
    (saved / "other.json").write_text('{"format": "lstdmu.reward"}')
    args = {
        "unknown env": [expert, "NoSuchEnv-v0"],
        "obs shape": [str(saved / "two.json"), "CartPole-v1"],
        "action count": [str(saved / "three.json"), env],
        "episodes 0": [expert, env, "--episodes", "0"],
        "negative seed": [expert, env, "--seed", "-1"],
        "continuous actions": [expert, "Pendulum-v1"],
        "missing policy": [str(saved / "nothing.json"), env],
        "corrupt policy": [str(saved / "corrupt.json"), env],
        "other JSON": [str(saved / "other.json"), env],
        "out is a folder": [expert, env, "--out", str(saved)],
        "out unwritable": [expert, env, "--out", "/proc/lstdmu-test.json"],
        "out not json": [expert, env, "--out", str(saved / "r.csv")],
        "figure suffix": [expert, env, "--figure", str(saved / "f.gif")],
        "num envs 0": [expert, env, "--num-envs", "0"],
        "bad compare": [expert, env, "--compare", str(saved / "nope.json")],
    }[case]
    r = runner.invoke(app, ["evaluate", *args])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit)
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert message in " ".join(r.output.split()), r.output
