"""``lstdmu.solve`` and ``lstdmu solve`` with their output folder: the FQI and kernel
solvers beside LSPI, a finished solve given back from its checkpoint bit for bit without
solving again, another run's folder refused, and options checked before any work."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import exact
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.data import Transitions
from lstdmu.envs.gridworld import gridworld_step_batch
from lstdmu.errors import DataError
from lstdmu.features import Tabular
from lstdmu.irl import CheckpointError, solving
from lstdmu.policies.rewards import LinearReward
from lstdmu.policies.serialize import load_policy, load_reward, save_reward

GRID = "lstdmu/GridWorld-v0"
GAMMA = 0.9
pytestmark = pytest.mark.filterwarnings("ignore::lstdmu.RidgeDominatesWarning")


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def grid_model():
    u = gym.make(GRID).unwrapped
    return u.transition_matrix(), u.state_rewards(), u.terminal_states()


def true_reward() -> LinearReward:
    return LinearReward(grid_model()[1], Tabular(25), gamma=GAMMA)


def covering_batch(per_pair: int, seed: int) -> Transitions:
    """``per_pair`` sampled transitions from every (non-terminal state, action)."""
    _, _, term = grid_model()
    s = np.repeat(np.flatnonzero(~term), 4 * per_pair)
    a = np.tile(np.repeat(np.arange(4), per_pair), (~term).sum())
    s2, _, done = gridworld_step_batch(s, a, np.random.default_rng(seed))
    n = len(s)
    return Transitions(observations=s, actions=a, next_observations=s2, terminations=done,
                       truncations=np.zeros(n, bool), episode_starts=np.ones(n, bool))  # fmt: skip


def values(policy) -> tuple[np.ndarray, np.ndarray]:
    """(V of ``policy``, V*) for the true reward, in the exact model."""
    p, r, term = grid_model()
    v_star = exact.value_iteration(p, r, GAMMA, term)[0]
    table = np.asarray(policy(np.arange(25)), dtype=np.int64)
    return exact.values(p, table, r, GAMMA, term), v_star


def count_solves(monkeypatch) -> list[int]:
    calls = [0]
    real = solving._solve

    def counted(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(solving, "_solve", counted)
    return calls


# ------------------------------------------------------------------ the solvers
def test_the_kernel_solver_on_the_exact_model_is_optimal():
    """On the model as a weighted batch the kernel solver's empirical MDP is the MDP."""
    p, _, term = grid_model()
    res = lstdmu.solve(true_reward(), exact.model_transitions(p, term), solver="kernel")
    assert res.solver == "kernel" and res.converged is None
    v, v_star = values(res.policy)
    np.testing.assert_allclose(v, v_star, atol=1e-9)


def test_fqi_is_seeded_and_near_optimal_on_a_covering_batch():
    data = covering_batch(8, seed=3)
    opts = {"n_estimators": 10, "early_estimators": 5, "full_iter": 5, "max_iter": 30, "rng": 4}
    a = lstdmu.solve(true_reward(), data, solver="fqi", solver_options=opts)
    b = lstdmu.solve(true_reward(), data, solver="fqi", solver_options=opts)
    states = np.arange(25)
    np.testing.assert_array_equal(a.policy(states), b.policy(states))  # the seed decides
    assert a.n_iterations is not None and len(a.history) == a.n_iterations
    v, v_star = values(a.policy)
    assert v[0] >= 0.9 * v_star[0]


@pytest.mark.parametrize(
    ("solver", "options", "words"),
    [
        ("dqn", {}, "solver: expected one of"),
        ("kernel", {"trees": 3}, "solver 'kernel': expected options among"),
        ("lspi", {"ridge": 1.0}, "expected LSPI's ridge as solve's own argument"),
    ],
)
def test_bad_solvers_and_options_are_refused(tmp_path, solver, options, words):
    with pytest.raises(DataError, match=words):
        lstdmu.solve(true_reward(), covering_batch(1, 0), solver=solver, solver_options=options,
                     checkpoint_dir=tmp_path / "o")  # fmt: skip
    assert not (tmp_path / "o").exists()


def test_a_generator_cannot_name_a_checkpointed_solve(tmp_path):
    opts = {"rng": np.random.default_rng(0)}
    lstdmu.solve(true_reward(), covering_batch(1, 0), solver="kernel", solver_options=opts)
    with pytest.raises(DataError, match="a seed, not a Generator"):
        lstdmu.solve(true_reward(), covering_batch(1, 0), solver="kernel", solver_options=opts,
                     checkpoint_dir=tmp_path / "o")  # fmt: skip
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ checkpointing
@pytest.mark.parametrize("solver", ["lspi", "kernel"])
def test_a_finished_solve_is_given_back_from_its_folder(tmp_path, monkeypatch, solver):
    data = covering_batch(3, seed=1)
    calls = count_solves(monkeypatch)
    plain = lstdmu.solve(true_reward(), data, solver=solver)
    steps = []
    first = lstdmu.solve(true_reward(), data, solver=solver, checkpoint_dir=tmp_path / "o",
                         on_step=steps.append)  # fmt: skip
    again = lstdmu.solve(true_reward(), data, solver=solver, checkpoint_dir=tmp_path / "o",
                         on_step=steps.append)  # fmt: skip
    assert calls[0] == 2  # the third call solved nothing
    n = plain.n_iterations if solver == "lspi" else 1  # LSPI's steps are its iterations
    assert [s.replayed for s in steps] == [False] * n + [True] * n
    assert not first.replayed and again.replayed
    states = np.arange(25)
    for res in (first, again, load_policy(tmp_path / "o" / "policy.json")):
        policy = getattr(res, "policy", res)
        np.testing.assert_array_equal(policy(states), plain.policy(states))
        if hasattr(plain.policy, "weights"):
            np.testing.assert_array_equal(policy.weights, plain.policy.weights)
    assert (again.n_iterations, again.converged, again.history) == (
        plain.n_iterations, plain.converged, plain.history,
    )  # fmt: skip
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["solver"] == solver and summary["gamma"] == GAMMA
    np.testing.assert_array_equal(load_reward(tmp_path / "o" / "reward.json").theta,
                                  true_reward().theta)  # fmt: skip


def test_another_reward_in_the_folder_is_refused_and_fresh_solves_it(tmp_path):
    data = covering_batch(2, seed=1)
    lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "o")
    other = LinearReward(-grid_model()[1], Tabular(25), gamma=GAMMA)
    with pytest.raises(CheckpointError, match="another reward, data or settings"):
        lstdmu.solve(other, data, checkpoint_dir=tmp_path / "o")
    with pytest.raises(CheckpointError):  # another LSPI threshold: another solve
        lstdmu.solve(true_reward(), data, eps=0.01, checkpoint_dir=tmp_path / "o")
    res = lstdmu.solve(other, data, checkpoint_dir=tmp_path / "o", fresh=True)
    want = lstdmu.solve(other, data)
    np.testing.assert_array_equal(res.policy.weights, want.policy.weights)
    assert not res.replayed


def test_an_edited_solved_policy_is_refused(tmp_path):
    data = covering_batch(2, seed=1)
    lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "o")
    saved = tmp_path / "o" / "policies" / "iter-000.json"
    saved.write_text(saved.read_text().replace("{", "{ ", 1))
    with pytest.raises(CheckpointError, match="changed after the checkpoint was written"):
        lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "o")


def test_a_stopped_solve_leaves_nothing(tmp_path, monkeypatch):
    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(solving, "_solve", stopped)
    with pytest.raises(KeyboardInterrupt):
        lstdmu.solve(true_reward(), covering_batch(1, 0), checkpoint_dir=tmp_path / "a" / "o")
    assert not (tmp_path / "a").exists()


class Stop(Exception):
    pass


def folder_bytes(out) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != ".lstdmu.lock"}  # fmt: skip


@pytest.mark.parametrize("k", [1, 3])
def test_a_stopped_lspi_solve_resumes_to_the_uninterrupted_one_bit_for_bit(tmp_path, k):
    """Stopped after k iterations (from on_step), run again: the saved iterations are
    replayed, the rest solved from the last saved weights, and the weights, history and
    every file are those of a solve never stopped."""
    data = covering_batch(3, seed=1)
    kw = dict(eps=1e-6, max_iter=12, ridge=0.01)
    whole = lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "whole", **kw)
    assert whole.n_iterations > k + 1 and whole.converged

    def stop_after(step):
        if step.index + 1 == k:
            raise Stop

    with pytest.raises(Stop):
        lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "o", on_step=stop_after, **kw)
    saved = json.loads((tmp_path / "o" / "checkpoint.json").read_text())["iterations"]
    assert [r["change"] for r in saved] == whole.history[:k]
    assert not (tmp_path / "o" / "policy.json").exists()
    steps = []
    res = lstdmu.solve(true_reward(), data, checkpoint_dir=tmp_path / "o", on_step=steps.append,
                       **kw)  # fmt: skip
    assert res.resumed == k and not res.replayed
    assert [s.replayed for s in steps] == [True] * k + [False] * (whole.n_iterations - k)
    assert [s.index for s in steps] == list(range(whole.n_iterations))
    assert [s.change for s in steps] == whole.history and {s.total for s in steps} == {12}
    np.testing.assert_array_equal(res.policy.weights, whole.policy.weights)
    assert (res.n_iterations, res.converged, res.history) == (
        whole.n_iterations, whole.converged, whole.history,
    )  # fmt: skip
    assert folder_bytes(tmp_path / "o") == folder_bytes(tmp_path / "whole")
    plain = lstdmu.solve(true_reward(), data, **kw)  # no folder: the same LSPI
    np.testing.assert_array_equal(plain.policy.weights, whole.policy.weights)
    assert plain.history == whole.history


def test_lspi_steps_without_a_folder_report_each_iteration():
    data = covering_batch(2, seed=4)
    steps = []
    res = lstdmu.solve(true_reward(), data, eps=1e-6, max_iter=9, on_step=steps.append)
    assert [s.index for s in steps] == list(range(res.n_iterations))
    assert [s.change for s in steps] == res.history and {s.total for s in steps} == {9}


def test_a_resumed_solve_with_other_settings_is_refused(tmp_path):
    data = covering_batch(2, seed=1)

    def stop_first(step):
        raise Stop

    with pytest.raises(Stop):
        lstdmu.solve(true_reward(), data, eps=1e-6, checkpoint_dir=tmp_path / "o",
                     on_step=stop_first)  # fmt: skip
    with pytest.raises(CheckpointError, match="another reward, data or settings"):
        lstdmu.solve(true_reward(), data, eps=1e-6, ridge=1.0, checkpoint_dir=tmp_path / "o")
    with pytest.raises(CheckpointError, match="another reward, data or settings"):
        lstdmu.solve(true_reward(), covering_batch(2, seed=2), eps=1e-6,
                     checkpoint_dir=tmp_path / "o")  # fmt: skip


def test_a_one_step_lspi_checkpoint_of_an_earlier_version_is_given_back(tmp_path, monkeypatch):
    """Before LSPI saved its iterations, a finished solve was one record (its policy,
    n_iterations, converged, history): given back as it is, without solving."""
    from lstdmu.features.maps import StateAction
    from lstdmu.irl.checkpoint import Checkpoint, settings_digest

    data, reward = covering_batch(2, seed=1), true_reward()
    plain = lstdmu.solve(reward, data)
    settings = {"solver": "lspi", "solver_options": {}, "gamma": GAMMA,
                "truncation_as_terminal": False, "ridge": 0.1, "lspi_eps": 0.1,
                "lspi_max_iter": 20}  # fmt: skip
    identity = {"command": "solve", **settings, "reward": solving._reward_identity(reward)}
    out = tmp_path / "o"
    out.mkdir()
    digest = settings_digest(None, data, StateAction(reward.phi, 4), identity)
    Checkpoint(out, digest, 25).add(plain.policy, reward.theta, n_iterations=plain.n_iterations,
                                    converged=plain.converged, history=plain.history)  # fmt: skip
    calls = count_solves(monkeypatch)
    res = lstdmu.solve(reward, data, checkpoint_dir=out)
    assert calls[0] == 0 and res.replayed and res.history == plain.history
    np.testing.assert_array_equal(res.policy.weights, plain.policy.weights)


# ------------------------------------------------------------------ the command
@pytest.fixture
def files(tmp_path):
    reward = save_reward(true_reward(), tmp_path / "true_reward")
    data = lio.save(covering_batch(3, seed=3), tmp_path / "d.npz")
    return reward, data


def test_cli_solve_with_the_kernel_solver_resumes_and_fresh_solves_again(files, tmp_path):
    reward, data = files
    args = ["solve", reward, data, "--env", GRID, "--solver", "kernel", "--option", "k=3",
            "--no-progress", "--out", tmp_path / "o"]  # fmt: skip
    res = invoke(*args)
    assert res.exit_code == 0, res.output
    assert "resuming" not in res.output and "kernel: solved" in res.output
    policy = load_policy(tmp_path / "o" / "policy.json")
    want = lstdmu.solve(true_reward(), covering_batch(3, seed=3), n_actions=4, solver="kernel",
                        solver_options={"k": 3}).policy  # fmt: skip
    np.testing.assert_array_equal(policy(np.arange(25)), want(np.arange(25)))
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["solver_options"] == {"k": 3} and "ridge" not in summary
    again = invoke(*args)
    assert again.exit_code == 0 and "resuming: the solve is done" in again.output, again.output
    fresh = invoke(*args, "--fresh")
    assert fresh.exit_code == 0 and "resuming" not in fresh.output, fresh.output
    other = invoke(*args[:-2], "--out", tmp_path / "o", "--option", "validation=0.5")
    assert other.exit_code == 2 and "another reward, data or settings" in other.output


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--solver", "kernel", "--ridge", "1"], "--ridge: expected --solver lspi"),
        (["--solver", "fqi", "--lspi-max-iter", "3"], "--lspi-max-iter: expected --solver lspi"),
        (["--option", "trees=3"], "--option: solver 'lspi': expected options among ['stop']"),
        (["--option", "ridge=3"], "expected LSPI's ridge as solve's own argument"),
        (["--lspi-max-iter", "0"], "--lspi-max-iter: expected an integer >= 1"),
        (["--ridge", "-1"], "--ridge: expected a finite number >= 0"),
    ],
)
def test_cli_solve_refuses_bad_options_before_work_leaving_nothing(files, tmp_path, extra, words):
    reward, data = files
    res = invoke("solve", reward, data, *extra, "--no-progress", "--out", tmp_path / "n" / "o")
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and words in errors[0], res.output
    assert "reward:" not in res.output  # nothing loaded
    assert not (tmp_path / "n").exists()


def test_cli_solve_stopped_by_ctrl_c_keeps_nothing_and_says_so(files, tmp_path, monkeypatch):
    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(solving, "_solve", stopped)
    reward, data = files
    res = invoke("solve", reward, data, "--no-progress", "--out", tmp_path / "n" / "o")
    assert res.exit_code == 130, res.output
    assert "interrupted: the solve was not finished, nothing kept" in res.output
    assert not (tmp_path / "n").exists()


def ctrl_c_after(monkeypatch, k: int) -> None:
    """Ctrl-C in LSPI's iteration k + 1, once iteration k is saved."""
    real = solving.lspi

    def interrupted(*args, on_iteration=None, **kwargs):
        def report(i, w, change):
            on_iteration(i, w, change)
            if i == k:
                raise KeyboardInterrupt

        return real(*args, on_iteration=report, **kwargs)

    monkeypatch.setattr(solving, "lspi", interrupted)


def test_cli_lspi_solve_stopped_by_ctrl_c_keeps_its_iterations_and_resumes(
    files, tmp_path, monkeypatch
):
    reward, data = files
    args = ["solve", reward, data, "--env", GRID, "--lspi-eps", "1e-6", "--ridge", "0.01",
            "--no-progress"]  # fmt: skip
    whole = invoke(*args, "--out", tmp_path / "whole")
    assert whole.exit_code == 0 and "lspi: converged after" in whole.output, whole.output
    n = json.loads((tmp_path / "whole" / "summary.json").read_text())["n_iterations"]
    assert n > 3
    with monkeypatch.context() as m:
        ctrl_c_after(m, 2)
        res = invoke(*args, "--out", tmp_path / "o")
    assert res.exit_code == 130, res.output
    assert "interrupted: 2 LSPI iterations kept" in res.output and "resume" in res.output
    again = invoke(*args, "--out", tmp_path / "o")
    assert again.exit_code == 0, again.output
    assert "resuming: 2 LSPI iterations saved" in again.output
    assert "going on from iteration 3" in again.output
    assert folder_bytes(tmp_path / "o") == folder_bytes(tmp_path / "whole")
    done = invoke(*args, "--out", tmp_path / "o")
    assert done.exit_code == 0 and "resuming: the solve is done" in done.output, done.output
    assert f"converged after {n} iterations" in done.output


def test_cli_lspi_progress_bar_counts_iterations(files, tmp_path):
    reward, data = files
    res = invoke("solve", reward, data, "--env", GRID, "--lspi-max-iter", "3", "--lspi-eps", "0",
                 "--out", tmp_path / "o")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "lspi: iterations" in res.output and "3/3" in res.output and "(eps 0)" in res.output
