"""A user's own feature map, policy type, IRL algorithm and MDP solver, each added in one
place (a decorated class below), then used end to end: saved, loaded, evaluated, from the CLI.

This module is the user's module: ``--features tests.test_plugins:Squash`` names its map,
``--algorithm lean`` its algorithm, ``--solver mine`` its solver, and ``lstdmu evaluate
--import tests.test_plugins`` loads the files they write (a file names registered types
only, never a module).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.errors import DataError
from lstdmu.features import FeatureMap, StateAction
from lstdmu.interaction.evaluation import load_results
from lstdmu.irl import ALGORITHMS, SOLVERS, ApprenticeshipLearner, BatchProblem, trajectory_mu
from lstdmu.irl.learner import LearnerMixin
from lstdmu.irl.solvers import LSPISolver
from lstdmu.irl.solving import default_basis
from lstdmu.policies import GreedyPolicy
from lstdmu.policies.base import Policy
from lstdmu.policies.rewards import LinearReward
from lstdmu.policies.serialize import (
    array,
    load_policy,
    load_reward,
    ref,
    save_policy,
    save_reward,
)
from lstdmu.registry import register

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------- the user's own three types
@register("feature")
class Squash(FeatureMap):
    """``[1, tanh(scale * s)]``: a bias and each observation dimension squashed."""

    def __init__(self, dims: int = 4, scale: float = 1.0) -> None:
        self.dims, self.scale = int(dims), float(scale)
        self.n_features = self.dims + 1

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        x = np.asarray(observations, dtype=np.float64).reshape(-1, self.dims)
        return np.c_[np.ones(len(x)), np.tanh(self.scale * x)]

    def to_params(self) -> dict[str, Any]:
        return {"dims": self.dims, "scale": self.scale}


@register("policy")
class Lean(Policy):
    """Push right when ``w . s > margin``: a linear threshold on the observation."""

    n_actions = 2

    def __init__(self, weights: np.ndarray, margin: float = 0.0) -> None:
        self.weights, self.margin = np.asarray(weights, dtype=np.float64), float(margin)
        self.observation_shape = self.weights.shape

    def __call__(self, observations: np.ndarray) -> Any:
        x, single = self._split(observations)
        a = (x @ self.weights > self.margin).astype(np.int64)
        return int(a[0]) if single else a

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        return {"weights": ref(arrays, prefix, "weights", self.weights), "margin": self.margin}

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Lean:
        return cls(array(params["weights"], arrays, where), params["margin"])


@register("algorithm", "lean")
class LeanLearner(LearnerMixin):
    """Lean's weights the difference of the expert's mean observation between its two
    actions; the reward ``theta = mu_E / ||mu_E||`` on ``phi``. Its own option: ``margin``."""

    def __init__(self, phi: Any, *, gamma: float = 0.9, margin: float = 0.0) -> None:
        self.phi, self.gamma, self.margin = phi, gamma, margin

    @classmethod
    def from_problem(cls, problem: BatchProblem, **options: Any) -> LeanLearner:
        return cls(problem.phi, gamma=problem.gamma, **options)

    def fit(self, expert_data: Any, *, expert_policy: Any = None) -> LeanLearner:
        x, a = expert_data.observations, expert_data.actions
        self.policy_ = Lean(x[a == 1].mean(axis=0) - x[a == 0].mean(axis=0), self.margin)
        mu = trajectory_mu(expert_data, self.phi, self.gamma)
        self.reward_ = LinearReward(mu / np.linalg.norm(mu), self.phi, gamma=self.gamma)
        return self


@register("solver", "mine")
class MineSolver:
    """LSPI under the user's name: ``from_batch`` builds it from a batch (``eps`` and
    ``max_iter`` its options), ``solve`` delegates."""

    def __init__(self, inner: LSPISolver) -> None:
        self.inner = inner

    @classmethod
    def from_batch(cls, data: Any, *, psi_sa: StateAction, gamma: float,
                   truncation_as_terminal: bool = False, eps: float = 0.1,
                   max_iter: int = 20) -> MineSolver:  # fmt: skip
        return cls(LSPISolver(data, psi_sa, gamma=gamma, eps=eps, max_iter=max_iter,
                              truncation_as_terminal=truncation_as_terminal))  # fmt: skip

    def solve(self, reward: LinearReward) -> Any:
        return self.inner.solve(reward)


def plain(obs):
    """A plain callable: not a FeatureMap, refused by ``--features``."""
    return np.c_[np.ones(len(obs)), obs]


# --------------------------------------------------------------------------- tests
def lean_expert(obs):
    o = np.atleast_2d(obs)
    return (o[:, 2] + 0.5 * o[:, 3] > 0).astype(np.int64)


@pytest.fixture(scope="module")
def expert(tmp_path_factory) -> Path:
    data = lstdmu.collect("CartPole-v1", lean_expert, n_episodes=4, seed=0)
    return lio.save(data, tmp_path_factory.mktemp("plugins") / "expert.npz")


def _rewrite_type(path: Path, kind: str, new: str) -> None:
    from lstdmu.policies import serialize

    doc = json.loads(path.read_text())
    doc[kind]["type"] = new
    doc[serialize._DIGEST] = hashlib.sha256(serialize._canonical(doc)).hexdigest()
    path.write_text(json.dumps(doc))


def test_the_users_types_save_load_and_behave_the_same(tmp_path):
    obs = np.random.default_rng(0).normal(size=(50, 4))
    phi = Squash(4, 0.5)
    psi_sa = StateAction(phi, 2)
    assert phi.describe() == {"type": "Squash", "params": {"dims": 4, "scale": 0.5}}
    assert repr(phi) == "Squash(dims=4, scale=0.5)"  # its parameters, as learn prints it
    greedy = GreedyPolicy(np.random.default_rng(1).normal(size=psi_sa.n_features), psi_sa)
    back = load_policy(save_policy(greedy, tmp_path / "g"))
    assert isinstance(back.psi_sa.base, Squash) and back.psi_sa.base.scale == 0.5
    np.testing.assert_array_equal(back.q_values(obs), greedy.q_values(obs))
    lean = Lean(np.array([0.0, 0.1, 1.0, 0.5]), 0.05)
    back = load_policy(save_policy(lean, tmp_path / "lean"))
    assert isinstance(back, Lean) and back.margin == 0.05
    np.testing.assert_array_equal(back(obs), lean(obs))
    assert back(obs[0]) == lean(obs[0])


def test_a_file_naming_an_unregistered_type_is_refused(tmp_path):
    path = save_policy(Lean(np.ones(4)), tmp_path / "p")
    _rewrite_type(path, "policy", "tests.test_plugins:Lean")  # a module path: never imported
    with pytest.raises(DataError, match=r"expected a policy type in \[.*'Lean'.*got 'tests"):
        load_policy(path)

    class Unregistered(Squash):  # a subclass is not its registered parent
        pass

    with pytest.raises(DataError, match="register it with"):
        save_policy(GreedyPolicy(np.zeros(10), StateAction(Unregistered(), 2)), tmp_path / "u")


def test_the_algorithm_and_its_option_from_python(expert):
    data = lio.load(expert)
    problem = BatchProblem(expert=data, data=data, phi=Squash(), psi_sa=StateAction(Squash(), 2),
                           gamma=0.9)  # fmt: skip
    assert ALGORITHMS["lean"] is LeanLearner
    default = ALGORITHMS["lean"].from_problem(problem).fit(data)
    shifted = ALGORITHMS["lean"].from_problem(problem, margin=1e9).fit(data)
    assert shifted.margin == 1e9 and default.margin == 0.0
    x = data.observations
    assert (shifted.policy_(x) == 0).all() and 0 < default.policy_(x).mean() < 1
    a = data.actions
    np.testing.assert_array_equal(default.policy_.weights, x[a == 1].mean(0) - x[a == 0].mean(0))


def _evaluate(policy_file: Path, tmp_path: Path, *extra: str):
    out = tmp_path / "ev.json"
    r = runner.invoke(app, ["evaluate", str(policy_file), "CartPole-v1", "--episodes", "3",
                            "--seed", "1", "--out", str(out), *extra])  # fmt: skip
    assert r.exit_code == 0, r.output
    return load_results(out)[policy_file.stem]


@pytest.mark.parametrize("algorithm", ["lean", "abbeel-ng", "bc"])
def test_learn_with_the_users_map_then_evaluate(expert, tmp_path, algorithm):
    out = tmp_path / "o"
    argv = ["learn", str(expert), "--env", "CartPole-v1", "--features", "tests.test_plugins:Squash",
            "--algorithm", algorithm, "--no-progress", "--out", str(out)]  # fmt: skip
    if algorithm == "abbeel-ng":
        argv += ["--max-iter", "2", "--lspi-max-iter", "3"]
    r = runner.invoke(app, argv)
    assert r.exit_code == 0, r.output
    assert "5 reward features (Squash(dims=4, scale=1))" in " ".join(r.output.split())
    doc = json.loads((out / "policy.json").read_text())
    squash = {"type": "Squash", "params": {"dims": 4, "scale": 1.0}}
    if algorithm == "lean":
        assert doc["policy"]["type"] == "Lean"
    elif algorithm == "bc":  # behaviour cloning on the user's features: no reward
        assert doc["policy"]["type"] == "ClonedPolicy"
        assert doc["policy"]["params"]["features"] == squash
    else:
        assert doc["policy"]["params"]["psi_sa"]["params"]["base"] == squash
    if algorithm != "bc":
        assert isinstance(load_reward(out / "reward.json").phi, Squash)
    policy = load_policy(out / "policy.json")
    got = _evaluate(out / "policy.json", tmp_path, "--import", "tests.test_plugins")
    want = lstdmu.compare({"policy": policy}, "CartPole-v1", 3, 1)["policy"]
    np.testing.assert_array_equal(got.returns, want.returns)


def test_the_algorithms_own_option_from_the_cli(expert, tmp_path):
    """``--option margin=...`` reaches LeanLearner.from_problem; an option it lacks is one
    error line naming the ones it has, before any work."""
    out = tmp_path / "o"
    base = ["learn", str(expert), "--env", "CartPole-v1", "--features", "tests.test_plugins:Squash",
            "--algorithm", "lean", "--no-progress"]  # fmt: skip
    r = runner.invoke(app, [*base, "--option", "margin=1e9", "--out", str(out)])
    assert r.exit_code == 0, r.output
    policy = load_policy(out / "policy.json")
    assert isinstance(policy, Lean) and policy.margin == 1e9
    x = lio.load(expert).observations
    assert (policy(x) == 0).all()
    bad = runner.invoke(app, [*base, "--option", "width=3", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2, bad.output
    text = " ".join(bad.output.split())
    assert text.startswith("error:") and "width" in text and "margin" in text
    assert not (tmp_path / "bad").exists()


def test_a_plain_callable_is_refused_by_learn_before_any_work(expert, tmp_path):
    out = tmp_path / "o"
    r = runner.invoke(app, ["learn", str(expert), "--env", "CartPole-v1", "--features",
                            "tests.test_plugins:plain", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 2, r.output
    text = " ".join(r.output.split())
    assert "error: --features 'tests.test_plugins:plain'" in text
    assert "got a plain callable: decorate a FeatureMap subclass with" in text
    assert not (out / "policy.json").exists()


def test_evaluate_knows_the_users_type_only_with_import(tmp_path):
    """A fresh process knows the user's type only once --import names its module."""
    path = save_policy(Lean(np.array([0.0, 0.0, 1.0, 0.5])), tmp_path / "lean")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    argv = [sys.executable, "-m", "lstdmu.cli", "evaluate", str(path), "CartPole-v1",
            "--episodes", "2"]  # fmt: skip
    r = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path, check=False)
    assert r.returncode == 2, r.stderr
    assert "expected a policy type in" in r.stderr and "got 'Lean'" in r.stderr
    assert "--import MODULE" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([*argv, "--import", "tests.test_plugins"], capture_output=True,
                       text=True, env=env, cwd=tmp_path, check=False)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*argv, "--import", "no_such_module_lstdmu"], capture_output=True,
                       text=True, env=env, cwd=tmp_path, check=False)  # fmt: skip
    assert r.returncode == 2 and "could not import 'no_such_module_lstdmu'" in r.stderr


def _fresh_cli(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess:
    """``lstdmu ARGV`` in a new process, where only ``--import`` makes the user's types known."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)]),
           "OPENBLAS_NUM_THREADS": "1"}  # fmt: skip
    return subprocess.run([sys.executable, "-m", "lstdmu.cli", *argv], capture_output=True,
                          text=True, env=env, cwd=tmp_path, check=False)  # fmt: skip


def test_learn_then_solve_with_import_then_evaluate(expert, tmp_path):
    """The user's map end to end: learn writes a reward on Squash, a fresh ``lstdmu solve``
    loads it only with ``--import`` and solves it as :func:`lstdmu.solve` does, and
    ``evaluate --import`` runs the solved policy."""
    learnt = tmp_path / "learnt"
    r = runner.invoke(app, ["learn", str(expert), "--env", "CartPole-v1", "--features",
                            "tests.test_plugins:Squash", "--algorithm", "lean", "--no-progress",
                            "--out", str(learnt)])  # fmt: skip
    assert r.exit_code == 0, r.output
    batch = lstdmu.collect("CartPole-v1", "random", n_episodes=6, seed=2)
    other = lio.save(batch, tmp_path / "random.npz")
    argv = ["solve", str(learnt / "reward.json"), str(other), "--env", "CartPole-v1",
            "--no-progress", "--out", "solved"]  # fmt: skip
    bare = _fresh_cli(tmp_path, *argv)
    assert bare.returncode == 2, bare.stderr
    assert "expected a feature type in" in bare.stderr and "got 'Squash'" in bare.stderr
    assert "--import MODULE" in bare.stderr and "Traceback" not in bare.stderr
    assert not (tmp_path / "solved" / "policy.json").exists()
    bad = _fresh_cli(tmp_path, *argv, "--import", "no_such_module_lstdmu")
    assert bad.returncode == 2 and "could not import 'no_such_module_lstdmu'" in bad.stderr
    done = _fresh_cli(tmp_path, *argv, "--import", "tests.test_plugins")
    assert done.returncode == 0, done.stderr
    solved = load_policy(tmp_path / "solved" / "policy.json")
    assert isinstance(solved.psi_sa.base, Squash)
    want = lstdmu.solve(load_reward(learnt / "reward.json"), batch).policy
    x = batch.observations
    np.testing.assert_array_equal(solved.q_values(x), want.q_values(x))
    got = _evaluate(tmp_path / "solved" / "policy.json", tmp_path, "--import", "tests.test_plugins")
    ref_eval = lstdmu.compare({"policy": want}, "CartPole-v1", 3, 1)["policy"]
    np.testing.assert_array_equal(got.returns, ref_eval.returns)


def test_collect_with_the_users_policy_file_needs_import(tmp_path):
    lean = Lean(np.array([0.0, 0.0, 1.0, 0.5]))
    path = save_policy(lean, tmp_path / "lean")
    argv = ["collect", "CartPole-v1", "--policy", str(path), "--episodes", "2", "--seed", "4",
            "--out", "lean.npz"]  # fmt: skip
    bare = _fresh_cli(tmp_path, *argv)
    assert bare.returncode == 2, bare.stderr
    assert "expected a policy type in" in bare.stderr and "got 'Lean'" in bare.stderr
    assert not (tmp_path / "lean.npz").exists()
    done = _fresh_cli(tmp_path, *argv, "--import", "tests.test_plugins")
    assert done.returncode == 0, done.stderr
    got = lio.load(tmp_path / "lean.npz")
    want = lstdmu.collect("CartPole-v1", lean, n_episodes=2, seed=4)
    np.testing.assert_array_equal(got.actions, want.actions)
    np.testing.assert_array_equal(got.observations, want.observations)
    np.testing.assert_array_equal(got.actions, lean(got.observations))


@register("feature")
class BoxedSquash(Squash):
    """Squash that says where its observations lie: ``lstdmu show`` draws over that box."""

    def observation_box(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(self.dims, -3.0), np.full(self.dims, 3.0)


def test_show_draws_over_the_box_the_users_map_gives(tmp_path):
    import gymnasium as gym

    from lstdmu.cli.show import state_grid

    space = gym.make("CartPole-v1").observation_space  # dimensions 1 and 3 unbounded
    theta = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    boxed = LinearReward(theta, BoxedSquash(), gamma=0.9)
    g = state_grid(boxed, space, resolution=5)
    np.testing.assert_array_equal(np.unique(g.observations[:, 1]), np.linspace(-3, 3, 5))
    np.testing.assert_array_equal(np.unique(g.observations[:, 0]),
                                  np.linspace(space.low[0], space.high[0], 5))  # fmt: skip
    assert (g.observations[:, 3] == 0.0).all()  # fixed at the middle of the box
    with pytest.raises(ValueError, match="give --data"):  # a map that says nothing
        state_grid(LinearReward(theta, Squash(), gamma=0.9), space, resolution=5)
    out = tmp_path / "r.png"
    path = save_reward(boxed, tmp_path / "boxed")
    r = runner.invoke(app, ["show", str(path), "--env", "CartPole-v1", "--import",
                            "tests.test_plugins", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 0


def test_learn_knows_the_users_algorithm_only_with_import(expert, tmp_path):
    """In a new process the user's algorithm is a name ``learn`` knows once ``--import``
    names its module; its own option then reaches it."""
    argv = ["learn", str(expert), "--env", "CartPole-v1", "--features", "rbf:2", "--algorithm",
            "lean", "--option", "margin=1e9", "--no-progress", "--out", "o"]  # fmt: skip
    bare = _fresh_cli(tmp_path, *argv)
    assert bare.returncode == 2, bare.stderr
    text = " ".join(bare.stderr.split())
    assert text.startswith("error: --algorithm: expected one of ['abbeel-ng', 'bc',")
    assert "got 'lean'" in text and "--import MODULE" in text
    assert not (tmp_path / "o").exists()
    done = _fresh_cli(tmp_path, *argv, "--import", "tests.test_plugins")
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "o" / "policy.json").read_text())
    assert doc["policy"]["type"] == "Lean" and doc["policy"]["params"]["margin"] == 1e9
    assert load_reward(tmp_path / "o" / "reward.json").phi.describe()["type"] == "RBF"


def test_the_users_solver_from_python(expert):
    data = lio.load(expert)
    phi = Squash()
    psi_sa = StateAction(phi, 2)

    def fitted(solver: str, **options: Any) -> ApprenticeshipLearner:
        problem = BatchProblem(expert=data, data=data, phi=phi, psi_sa=psi_sa, gamma=0.9,
                               solver=solver, solver_options=options)  # fmt: skip
        return ApprenticeshipLearner.from_problem(problem, max_iter=2).fit(data)

    assert SOLVERS["mine"] is MineSolver
    mine, lspi = fitted("mine", max_iter=4), fitted("lspi", eps=0.1, max_iter=4)
    assert isinstance(mine.solver, MineSolver) and mine.solver.inner.max_iter == 4
    np.testing.assert_array_equal(mine.reward_.theta, lspi.reward_.theta)  # LSPI, delegated
    with pytest.raises(DataError, match=r"solver 'mine': expected options among \['eps', 'max_"):
        fitted("mine", k=3)
    batch = lstdmu.collect("CartPole-v1", "random", n_episodes=3, seed=5)
    got = lstdmu.solve(mine.reward_, batch, solver="mine", solver_options={"max_iter": 3})
    want = LSPISolver(batch, default_basis(mine.reward_, 2), gamma=0.9, max_iter=3)
    x = batch.observations
    assert got.solver == "mine"
    np.testing.assert_array_equal(got.policy.q_values(x), want.solve(mine.reward_).q_values(x))


def test_learn_and_solve_know_the_users_solver_only_with_import(expert, tmp_path):
    """In a new process ``--solver mine`` is known once ``--import`` names its module, in
    ``learn`` and ``solve``; it gives what LSPI (its delegate, same settings) gives."""
    base = ["learn", str(expert), "--env", "CartPole-v1", "--features", "rbf:2", "--max-iter", "2",
            "--no-progress"]  # fmt: skip
    r = runner.invoke(app, [*base, "--out", str(tmp_path / "lspi")])
    assert r.exit_code == 0, r.output
    argv = [*base, "--solver", "mine", "--out", "o"]
    bare = _fresh_cli(tmp_path, *argv)
    assert bare.returncode == 2, bare.stderr
    text = " ".join(bare.stderr.split())
    assert text.startswith("error: --solver: expected one of ['fqi', 'kernel', 'lspi'], got 'mine'")
    assert not (tmp_path / "o").exists()
    done = _fresh_cli(tmp_path, *argv, "--import", "tests.test_plugins")
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["solver"] == "mine"
    learnt = load_reward(tmp_path / "o" / "reward.json")
    np.testing.assert_array_equal(
        learnt.theta, load_reward(tmp_path / "lspi" / "reward.json").theta
    )
    batch = lstdmu.collect("CartPole-v1", "random", n_episodes=3, seed=6)
    other = lio.save(batch, tmp_path / "random.npz")
    argv = ["solve", str(tmp_path / "o" / "reward.json"), str(other), "--env", "CartPole-v1",
            "--solver", "mine", "--option", "max_iter=3", "--no-progress",
            "--out", "solved"]  # fmt: skip
    bare = _fresh_cli(tmp_path, *argv)
    assert bare.returncode == 2 and "got 'mine'" in bare.stderr, bare.stderr
    assert not (tmp_path / "solved").exists()
    done = _fresh_cli(tmp_path, *argv, "--import", "tests.test_plugins")
    assert done.returncode == 0, done.stderr
    solved = load_policy(tmp_path / "solved" / "policy.json")
    want = lstdmu.solve(learnt, batch, solver="mine", solver_options={"max_iter": 3}).policy
    x = batch.observations
    np.testing.assert_array_equal(solved.q_values(x), want.q_values(x))
