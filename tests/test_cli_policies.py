"""``module:function`` policies on the command line (``collect --policy``, ``evaluate``),
several policies in one ``evaluate`` table and figure, and the success share."""

from __future__ import annotations

import hashlib
import json
import sys
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.errors import DataError
from lstdmu.features import Tabular
from lstdmu.interaction.evaluation import load_results
from lstdmu.policies import serialize
from lstdmu.policies.serialize import load_policy

runner = CliRunner()

MODULE = '''
import numpy as np

SENTINEL = []

def lean(obs):
    """One observation -> one action."""
    return int(obs[2] + 0.5 * obs[3] > 0)

def lean_batch(obs):
    o = np.atleast_2d(obs)
    return (o[:, 2] + 0.5 * o[:, 3] > 0).astype(np.int64)

class Pusher:
    def __call__(self, obs):
        return np.ones(len(obs), dtype=np.int64)

def make_left():
    return lambda obs: 0

NOT_CALLABLE = 3

def make_nothing():
    return 3
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A module ``mypolicies`` in the current folder, as a user writes one."""
    (tmp_path / "mypolicies.py").write_text(textwrap.dedent(MODULE))
    monkeypatch.chdir(tmp_path)
    yield "mypolicies"
    sys.modules.pop("mypolicies", None)


def one_error_line(r, phrase: str) -> None:
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit)
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert phrase in " ".join(r.output.split()), r.output


def test_collect_with_a_module_function_policy(user_module, tmp_path):
    out = tmp_path / "lean.npz"
    r = runner.invoke(app, ["collect", "CartPole-v1", "--policy", f"{user_module}:lean",
                            "--episodes", "3", "--seed", "4", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    import mypolicies

    same = lstdmu.collect("CartPole-v1", mypolicies.lean, n_episodes=3, seed=4)
    got = lio.load(out)
    np.testing.assert_array_equal(got.actions, same.actions)
    np.testing.assert_array_equal(got.observations, same.observations)
    assert got.n_episodes == 3 and len(got) > 3 * 20  # the leaning expert balances


def test_collect_with_a_factory(user_module, tmp_path):
    out = tmp_path / "left.npz"
    r = runner.invoke(app, ["collect", "CartPole-v1", "--policy", f"{user_module}:make_left",
                            "--episodes", "2", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert set(lio.load(out).actions.tolist()) == {0}
    r = runner.invoke(app, ["collect", "CartPole-v1", "--policy", f"{user_module}:Pusher",
                            "--episodes", "2", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert set(lio.load(out).actions.tolist()) == {1}


@pytest.mark.parametrize(
    ("spec", "phrase"),
    [
        ("no_such_module_lstdmu:f", "could not import the module 'no_such_module_lstdmu'"),
        ("mypolicies:missing", "module 'mypolicies' has no 'missing'"),
        ("mypolicies:NOT_CALLABLE", "expected a policy (a callable obs -> action)"),
        ("mypolicies:make_nothing", "expected the factory to return a policy"),
    ],
)
@pytest.mark.parametrize("command", ["collect", "evaluate"])
def test_bad_module_function_is_one_error_line(user_module, tmp_path, command, spec, phrase):
    if command == "collect":
        argv = ["collect", "CartPole-v1", "--policy", spec, "--out", str(tmp_path / "x.npz")]
    else:
        argv = ["evaluate", "random", "CartPole-v1", "--compare", spec, "--episodes", "2"]
    one_error_line(runner.invoke(app, argv), phrase)
    assert not (tmp_path / "x.npz").exists()


def test_a_policy_file_never_imports_a_module(user_module, tmp_path):
    """The decoder builds lstdmu's own types only: a file naming a module is refused
    without importing it."""
    (tmp_path / "evil.py").write_text("import pathlib\npathlib.Path('imported').touch()\n"
                                      "def f(obs):\n    return 0\n")  # fmt: skip
    from lstdmu.policies import ConstantPolicy
    from lstdmu.policies.serialize import save_policy

    path = save_policy(ConstantPolicy(0, 2), tmp_path / "p")
    doc = json.loads(path.read_text())
    for kind in ("evil:f", "evil"):
        doc["policy"]["type"] = kind
        doc[serialize._DIGEST] = hashlib.sha256(serialize._canonical(doc)).hexdigest()
        path.write_text(json.dumps(doc))
        with pytest.raises(DataError, match="expected a policy type among"):
            load_policy(path)
        r = runner.invoke(app, ["evaluate", str(path), "CartPole-v1", "--episodes", "1"])
        assert r.exit_code == 2
        r = runner.invoke(app, ["collect", "CartPole-v1", "--policy", str(path),
                                "--out", str(tmp_path / "x.npz")])  # fmt: skip
        assert r.exit_code == 2
    assert "evil" not in sys.modules and not (tmp_path / "imported").exists()


def test_evaluate_several_policies_one_table_one_figure(user_module, tmp_path):
    out, fig = tmp_path / "r.json", tmp_path / "f.png"
    r = runner.invoke(app, [
        "evaluate", f"expert={user_module}:lean", "CartPole-v1", "--compare",
        f"{user_module}:lean_batch", "--compare", f"left={user_module}:make_left", "--random",
        "--episodes", "6", "--seed", "2", "--out", str(out), "--figure", str(fig),
    ])  # fmt: skip
    assert r.exit_code == 0, r.output
    import mypolicies

    policies = {"expert": mypolicies.lean, "lean_batch": mypolicies.lean_batch,
                "left": lambda o: 0, "random": "random"}  # fmt: skip
    want = lstdmu.compare(policies, "CartPole-v1", 6, 2)
    got = load_results(out)
    assert list(got) == list(want)
    for k in want:  # the same seeds for every policy
        np.testing.assert_array_equal(got[k].returns, want[k].returns)
        np.testing.assert_array_equal(got[k].reset_seeds, want["expert"].reset_seeds)
    np.testing.assert_array_equal(got["expert"].returns, got["lean_batch"].returns)
    assert "% success (truncated)" in r.output
    rows = {line.split()[1]: line for line in r.output.splitlines() if line.startswith("│")}
    for k, ev in want.items():
        share = float(np.mean(~ev.terminated))
        assert rows[k].rstrip("│ ").split()[-1] == f"{100 * share:.1f}"
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("env_id", "flag", "header"),
    [
        ("MountainCar-v0", "auto", "% success (terminated)"),
        ("lstdmu/GridWorld-v0", "auto", None),
        ("lstdmu/GridWorld-v0", "terminated", "% success (terminated)"),
        ("CartPole-v1", "none", None),
    ],
)
def test_success_share_where_defined(env_id, flag, header):
    r = runner.invoke(app, ["evaluate", "random", env_id, "--episodes", "2", "--max-steps", "5",
                            "--success", flag])  # fmt: skip
    assert r.exit_code == 0, r.output
    if header is None:
        assert "% success" not in r.output
    else:
        assert header in r.output


# ------------------------------------------------------------ learn --algorithm bc
def test_learn_bc_writes_a_policy_evaluate_takes(tmp_path):
    from lstdmu.features.spec import parse_features
    from lstdmu.irl.bc import BehaviourCloning, ClonedPolicy

    def lean(obs):
        o = np.atleast_2d(obs)
        return (o[:, 2] + 0.5 * o[:, 3] > 0).astype(np.int64)

    data = lstdmu.collect("CartPole-v1", lean, n_episodes=4, seed=0)
    path = lio.save(data, tmp_path / "expert.npz")
    out = tmp_path / "bc"
    from lstdmu.policies.rewards import LinearReward
    from lstdmu.policies.serialize import save_reward

    save_reward(LinearReward(np.zeros(2), Tabular(2)), out / "reward")  # an earlier run's
    r = runner.invoke(app, ["learn", str(path), "--algorithm", "bc", "--env", "CartPole-v1",
                            "--features", "rbf:3", "--no-progress", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithm"] == "bc" and summary["reward"] is None
    assert "no reward" in summary["note"]
    assert summary["algorithm_options"]["C"] > 0
    assert not (out / "reward.json").exists() and "no reward" in r.output
    assert not list(out.glob("reward.*.npz"))
    assert "LSTD systems" not in r.output and "features:" in r.output
    policy = load_policy(out / "policy.json")
    assert isinstance(policy, ClonedPolicy)
    # the same fit in Python gives the same policy
    import gymnasium as gym

    obs = np.concatenate([data.observations, data.next_observations])
    phi = parse_features("rbf:3", obs, observation_space=gym.make("CartPole-v1").observation_space)
    bc = BehaviourCloning(phi, n_actions=2).fit(data)
    np.testing.assert_array_equal(policy(data.observations), bc.policy_(data.observations))
    assert summary["algorithm_options"]["C"] == bc.C_
    ev = runner.invoke(app, ["evaluate", f"bc={out / 'policy.json'}", "CartPole-v1",
                             "--episodes", "3"])  # fmt: skip
    assert ev.exit_code == 0, ev.output and "bc" in ev.output


def test_learn_bc_refuses_irl_only_options(tmp_path):
    data = lstdmu.collect("CartPole-v1", "random", n_episodes=2, seed=0)
    path = lio.save(data, tmp_path / "expert.npz")
    r = runner.invoke(app, ["learn", str(path), "--algorithm", "bc", "--select", "first",
                            "--out", str(tmp_path / "o")])  # fmt: skip
    one_error_line(r, "--estimator and --select: expected --algorithm abbeel-ng, got 'bc'")
    r = runner.invoke(app, ["learn", str(path), "--algorithm", "bcx", "--out", str(tmp_path)])
    one_error_line(r, "'bc'")
    assert not (tmp_path / "o").exists()
