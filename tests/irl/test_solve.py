"""Re-solving a learnt reward (``lstdmu.solve``, ``lstdmu solve``): the exact optimum for
the true GridWorld reward, every algorithm's ``reward.json`` end to end (solve, show and
the Gymnasium wrapper), the terminal conventions, old reward files, clean CLI errors."""

from __future__ import annotations

import hashlib
import json

import gymnasium as gym
import matplotlib.image
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError, exact
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.data import Transitions, concatenate
from lstdmu.envs.gridworld import gridworld_step_batch
from lstdmu.features import StateAction, Tabular
from lstdmu.interaction.wrappers import LearntReward
from lstdmu.policies import TabularPolicy
from lstdmu.policies.rewards import LinearReward, LinearStateActionReward, transition_rewards
from lstdmu.policies.serialize import load_policy, load_reward, save_reward
from lstdmu.registry import flat_form

runner = CliRunner()
GRID = "lstdmu/GridWorld-v0"
GAMMA = 0.9


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def grid_model():
    u = gym.make(GRID).unwrapped
    return u.transition_matrix(), u.state_rewards(), u.terminal_states()


def covering_batch(per_pair: int, seed: int) -> Transitions:
    """``per_pair`` sampled transitions from every (non-terminal state, action)."""
    p, _, term = grid_model()
    s = np.repeat(np.flatnonzero(~term), 4 * per_pair)
    a = np.tile(np.repeat(np.arange(4), per_pair), (~term).sum())
    s2, _, done = gridworld_step_batch(s, a, np.random.default_rng(seed))
    n = len(s)
    return Transitions(
        observations=s,
        actions=a,
        next_observations=s2,
        terminations=done,
        truncations=np.zeros(n, bool),
        episode_starts=np.ones(n, bool),
    )


def true_reward_file(folder, **kw):
    _, r, _ = grid_model()
    return save_reward(LinearReward(r, Tabular(25), gamma=GAMMA, **kw), folder / "true_reward")


def exact_values(policy) -> tuple[np.ndarray, np.ndarray]:
    """(V of ``policy``, V*) for the true reward, in the exact model."""
    p, r, term = grid_model()
    v_star = exact.value_iteration(p, r, GAMMA, term)[0]
    table = np.asarray(policy(np.arange(25)), dtype=np.int64)
    return exact.values(p, table, r, GAMMA, term), v_star


# ------------------------------------------------------------- exact answers
def test_true_reward_on_the_exact_model_gives_the_optimal_policy(tmp_path):
    p, _, term = grid_model()
    model = exact.model_transitions(p, term)  # the model as a weighted batch
    res = lstdmu.solve(true_reward_file(tmp_path), model, ridge=1e-9, eps=1e-10, max_iter=50)
    assert res.converged
    v, v_star = exact_values(res.policy)
    np.testing.assert_allclose(v, v_star, atol=1e-9)


def empirical_model(data: Transitions) -> np.ndarray:
    """``P_hat[s, a, s']`` from counts (terminal rows, never acted in: self-loops)."""
    counts = np.zeros((25, 4, 25))
    np.add.at(counts, (data.observations, data.actions, data.next_observations), 1.0)
    empty = counts.sum(axis=2) == 0
    counts[empty, :] = 0.0
    s, a = np.nonzero(empty)
    counts[s, a, s] = 1.0
    return counts / counts.sum(axis=2, keepdims=True)


def test_true_reward_on_a_covering_random_batch_gives_the_optimal_policy(tmp_path):
    data = covering_batch(200, seed=0)
    res = lstdmu.solve(true_reward_file(tmp_path), data, ridge=1e-9, eps=1e-10, max_iter=50)
    assert res.converged
    # tabular LSPI on a batch is policy iteration in the batch's empirical model: exactly
    # that model's optimal policy
    p_hat, (_, r, term) = empirical_model(data), grid_model()
    table = np.asarray(res.policy(np.arange(25)), dtype=np.int64)
    v_hat_star = exact.value_iteration(p_hat, r, GAMMA, term)[0]
    np.testing.assert_allclose(exact.values(p_hat, table, r, GAMMA, term), v_hat_star, atol=1e-8)
    # and in the true model, optimal up to the sampling error (action gaps there: 0.001)
    v, v_star = exact_values(res.policy)
    assert np.all(v <= v_star + 1e-12) and np.max(v_star - v) < 5e-3


def test_cli_solve_writes_a_policy_evaluate_reads(tmp_path):
    data = lio.save(covering_batch(100, seed=1), tmp_path / "new.npz")
    reward = true_reward_file(tmp_path)
    out = tmp_path / "solved"
    res = invoke("solve", reward, data, "--env", GRID, "--ridge", 1e-6, "--lspi-eps", 1e-8,
                 "--lspi-max-iter", 50, "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output
    policy = load_policy(out / "policy.json")
    v, v_star = exact_values(policy)
    assert np.max(v_star - v) < 5e-3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["terminal"] == "absorbing" and summary["gamma"] == GAMMA
    assert summary["n_transitions"] == 24 * 4 * 100 and summary["converged"]
    ev = invoke("evaluate", out / "policy.json", GRID, "--episodes", 10, "--seed", 0,
                "--out", tmp_path / "eval.json")
    assert ev.exit_code == 0, ev.output


def test_a_kernel_reward_is_refused_by_solve_with_what_it_expects(tmp_path):
    """CSI's kernel reward has no theta to recognise it by in a checkpoint: solve refuses
    it (one error line, exit 2, nothing in OUT), and lstdmu.solve with a DataError."""
    from lstdmu.policies.rewards import KernelStateActionReward

    sa = StateAction(Tabular(25), 4)
    x = sa(np.arange(3), np.array([0, 1, 2]))
    reward = KernelStateActionReward(x, np.ones(3), 0.0, 1.0, sa, gamma=GAMMA)
    path = save_reward(reward, tmp_path / "kernel")
    data = covering_batch(2, seed=0)
    with pytest.raises(DataError, match="expected a linear reward.*KernelStateActionReward"):
        lstdmu.solve(reward, data)
    npz = lio.save(data, tmp_path / "d.npz")
    res = invoke("solve", path, npz, "--env", GRID, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 2
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "expected a linear reward" in errors[0], res.output
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


# -------------------------------------------------------------- conventions
def test_transition_rewards_follow_the_terminal_convention():
    obs = np.array([0, 23, 19])
    nxt = np.array([1, 24, 24])
    term = np.array([False, True, True])
    theta = np.arange(25) / 10.0
    r = {t: transition_rewards(LinearReward(theta, Tabular(25), terminal=t), obs,
                               np.zeros(3, int), nxt, term, gamma=GAMMA)
         for t in ("absorbing", "self_loop")}
    np.testing.assert_allclose(r["absorbing"], [0.0, 2.3 + GAMMA * 2.4, 1.9 + GAMMA * 2.4])
    np.testing.assert_allclose(
        r["self_loop"], [0.0, 2.3 + GAMMA * 2.4 / (1 - GAMMA), 1.9 + GAMMA * 2.4 / (1 - GAMMA)]
    )
    sa = LinearStateActionReward(np.arange(100) / 100.0, StateAction(Tabular(25), 4))
    acts = np.array([0, 1, 3])
    np.testing.assert_allclose(
        transition_rewards(sa, obs, acts, nxt, term, gamma=GAMMA), (acts * 25 + obs) / 100.0
    )


@settings(max_examples=50, deadline=None)
@given(
    states=st.lists(st.integers(0, 24), min_size=2, max_size=30),
    gamma=st.floats(0.0, 0.99),
    terminal=st.sampled_from(["absorbing", "self_loop"]),
    seed=st.integers(0, 2**16),
)
def test_discounted_transition_rewards_are_theta_dot_mu(states, gamma, terminal, seed):
    # an episode s_0 .. s_T ending in a termination: sum_t gamma^t r_t = theta . mu (SPEC 2,
    # the terminal state once; or forever, gamma^T phi(s_T) / (1 - gamma), as a self-loop)
    theta = np.random.default_rng(seed).normal(size=25)
    reward = LinearReward(theta, Tabular(25), terminal=terminal, gamma=gamma)
    s = np.asarray(states)
    n = len(s) - 1
    term = np.zeros(n, bool)
    term[-1] = True
    r = transition_rewards(reward, s[:-1], np.zeros(n, int), s[1:], term, gamma=gamma)
    weight = 1.0 if terminal == "absorbing" else 1.0 / (1.0 - gamma)
    mu = np.zeros(25)
    for t in range(n):
        mu[s[t]] += gamma**t
    mu[s[n]] += weight * gamma**n
    assert np.dot(gamma ** np.arange(n), r) == pytest.approx(theta @ mu, rel=1e-9, abs=1e-9)


def _as_old_file(path):
    """Rewrite a reward file as one written before the convention fields (version 1)."""
    doc = json.loads(path.read_text())
    doc["reward"] = flat_form(doc["reward"])  # the descriptions of then
    for key in ("terminal", "gamma"):
        del doc["reward"][key]
    del doc["description_sha256"]
    doc["version"] = 1
    path.write_text(json.dumps(doc))


def test_old_reward_files_load_with_the_documented_default(tmp_path):
    path = true_reward_file(tmp_path, terminal="self_loop")
    assert load_reward(path).terminal == "self_loop"
    _as_old_file(path)
    old = load_reward(path)
    assert old.terminal == "absorbing" and old.gamma is None
    data = covering_batch(20, seed=2)
    with pytest.raises(DataError, match="gamma: expected a discount"):
        lstdmu.solve(old, data)
    assert lstdmu.solve(old, data, gamma=GAMMA).n_iterations >= 1
    res = invoke("solve", path, lio.save(data, tmp_path / "d.npz"), "--out", tmp_path / "o")
    assert res.exit_code == 2 and "--gamma" in res.output and "Traceback" not in res.output
    with pytest.raises(DataError, match="gamma"):
        LearntReward(gym.make(GRID), path)


def test_reward_file_refuses_an_unknown_convention(tmp_path):
    path = true_reward_file(tmp_path)
    doc = json.loads(path.read_text())
    doc["reward"]["params"]["terminal"] = "forever"
    body = {k: v for k, v in doc.items() if k != "description_sha256"}
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()
    doc["description_sha256"] = hashlib.sha256(canon).hexdigest()
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="terminal: expected one of"):
        load_reward(path)


# ------------------------------------------------ every algorithm's reward.json
@pytest.fixture(scope="module")
def learnt(tmp_path_factory):
    """``lstdmu learn`` of every algorithm on small GridWorld data."""
    folder = tmp_path_factory.mktemp("learnt")
    p, r, term = grid_model()
    best = exact.value_iteration(p, r, GAMMA, term)[2]
    env = gym.make(GRID)
    expert = lio.save(lstdmu.collect(env, TabularPolicy(best, 4), n_episodes=30, seed=0),
                      folder / "expert.npz")
    other = lio.save(lstdmu.collect(env, "random", n_episodes=100, seed=1), folder / "other.npz")
    outs = {}
    for name in CONVENTION:  # the built-in ones (a test module may register its own)
        out = folder / name
        short = ["--max-iter", 3] if name == "abbeel-ng" else []  # abbeel-ng's option only
        res = invoke("learn", expert, "--other", other, "--env", GRID, "--algorithm", name,
                     *short, "--no-progress", "--out", out)
        assert res.exit_code == 0, (name, res.output)
        outs[name] = out
    return folder, expert, other, outs


# learn's own policy is LSPI's for its reward on its data (the others: a mixture, an LP's)
SOLVED_BY_LSPI = ("abbeel-ng", "scirl", "csi")
CONVENTION = {"abbeel-ng": "absorbing", "scirl": "self_loop", "csi": "absorbing",
              "mwal": "self_loop", "lpal": "absorbing"}


@pytest.mark.parametrize("name", sorted(CONVENTION))
def test_every_algorithms_reward_solves_shows_and_wraps(learnt, tmp_path, name):
    folder, expert, other, outs = learnt
    reward_file = outs[name] / "reward.json"
    doc = json.loads(reward_file.read_text())["reward"]["params"]
    assert doc["terminal"] == CONVENTION[name] and doc["gamma"] == GAMMA
    reward = load_reward(reward_file)
    # lstdmu solve on the data learn used: learn's policy again, where learn solved by LSPI
    out = tmp_path / "solved"
    res = invoke("solve", reward_file, expert, other, "--env", GRID, "--out", out,
                 "--no-progress")
    assert res.exit_code == 0, res.output
    policy = load_policy(out / "policy.json")
    states = np.flatnonzero(~grid_model()[2])
    if name in SOLVED_BY_LSPI:
        np.testing.assert_array_equal(
            policy(states), load_policy(outs[name] / "policy.json")(states)
        )
    data = concatenate([lio.load(expert), lio.load(other)])
    again = lstdmu.solve(reward, data, n_actions=4)
    np.testing.assert_array_equal(again.policy(states), policy(states))
    # lstdmu show draws it
    png = tmp_path / "r.png"
    shown = invoke("show", reward_file, "--env", GRID, "--out", png, "--data", other)
    assert shown.exit_code == 0, shown.output
    image = matplotlib.image.imread(png)
    assert image.ndim == 3 and image.std() > 0.01
    # the wrapper gives the reward's transition rewards
    env = LearntReward(gym.make(GRID), reward_file)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = int(rng.integers(4))
        nxt, r, terminated, truncated, info = env.step(a)
        want = transition_rewards(reward, np.array([obs]), np.array([a]), np.array([nxt]),
                                  np.array([terminated]), gamma=GAMMA)[0]
        assert r == want and "true_reward" in info
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()


# ---------------------------------------------------------------- CLI errors
def test_cli_solve_errors_are_one_line(tmp_path):
    reward = true_reward_file(tmp_path)
    data = lio.save(covering_batch(5, seed=3), tmp_path / "d.npz")
    afile = tmp_path / "file"
    afile.write_text("x")
    cases = [
        (("solve", reward, data, "--out", afile), "--out: expected a folder"),
        (("solve", reward, data, "--solver", "dqn", "--out", tmp_path / "o"), "--solver"),
        (("solve", tmp_path / "none.json", data, "--out", tmp_path / "o"), "none.json"),
        (("solve", reward, tmp_path / "none.npz", "--out", tmp_path / "o"), "none.npz"),
        (("solve", reward, data, "--env", "CartPole-v1", "--out", tmp_path / "o"), "error:"),
        (("solve", reward, data, "--gamma", 1.5, "--out", tmp_path / "o"), "--gamma"),
    ]
    for args, message in cases:
        res = invoke(*args)
        assert res.exit_code == 2, (args, res.output)
        assert message in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "o").exists()  # nothing written by a failed run


def test_solve_refuses_what_is_not_a_reward_or_a_batch():
    data = covering_batch(2, seed=4)
    with pytest.raises(DataError, match="reward: expected"):
        lstdmu.solve(lambda obs: obs, data, gamma=GAMMA)
    with pytest.raises(DataError, match="data: expected Transitions"):
        lstdmu.solve(LinearReward(np.zeros(25), Tabular(25), gamma=GAMMA), [data])
    with pytest.raises(DataError, match="solver: expected"):
        lstdmu.solve(LinearReward(np.zeros(25), Tabular(25), gamma=GAMMA), data, solver="vi")
