"""``lstdmu.interaction.wrappers.LearntReward``: the learnt reward, computed directly, at
every step of a rollout (GridWorld tabular, CartPole RBF; state and state-action; both terminal
conventions), the true reward kept in ``info``, Gymnasium's environment checker."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lstdmu import DataError
from lstdmu.features import RBF, StateAction, Tabular, grid
from lstdmu.interaction.wrappers import LearntReward
from lstdmu.policies.rewards import LinearReward, LinearStateActionReward
from lstdmu.policies.serialize import save_reward

GAMMA = 0.9
ROOT = Path(__file__).resolve().parents[1]


def cartpole_rbf() -> RBF:
    return RBF(grid([-2.0, 2.0], [-1.0, 1.0], [-0.2, 0.2], [-1.0, 1.0]), sigma=1.0)


def rollout(env_id: str, reward, seed: int, steps: int, actions=None, **kw):
    """Wrapper and plain environment stepped side by side with the same seed and actions."""
    wrapped = LearntReward(gym.make(env_id), reward, **kw)
    plain = gym.make(env_id)
    obs, _ = wrapped.reset(seed=seed)
    plain_obs, _ = plain.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        a = int(rng.choice(actions or range(wrapped.action_space.n)))
        nxt, r, terminated, truncated, info = wrapped.step(a)
        p_nxt, p_r, p_term, p_trunc, _ = plain.step(a)
        np.testing.assert_array_equal(nxt, p_nxt)
        assert (terminated, truncated) == (p_term, p_trunc)
        assert info["true_reward"] == p_r
        rows.append((obs, a, nxt, terminated, r))
        obs = nxt
        if terminated or truncated:
            obs, _ = wrapped.reset(seed=seed + 1 + len(rows))
            plain.reset(seed=seed + 1 + len(rows))
    return rows


@pytest.mark.parametrize("terminal", ["absorbing", "self_loop"])
def test_gridworld_state_reward_at_every_step(tmp_path, terminal):
    theta = np.random.default_rng(0).normal(size=25)
    path = save_reward(
        LinearReward(theta, Tabular(25), terminal=terminal, gamma=GAMMA), tmp_path / "r"
    )
    scale = 1.0 if terminal == "absorbing" else 1.0 / (1.0 - GAMMA)
    rows = rollout("lstdmu/GridWorld-v0", path, seed=0, steps=300, actions=[0, 2])  # N, E
    assert any(row[3] for row in rows)  # the goal was reached: the terminal term was tested
    for obs, _, nxt, terminated, r in rows:
        want = theta[obs] + (scale * GAMMA * theta[nxt] if terminated else 0.0)
        assert r == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_gridworld_state_action_reward_at_every_step(tmp_path):
    theta = np.random.default_rng(1).normal(size=100)
    reward = LinearStateActionReward(theta, StateAction(Tabular(25), 4), gamma=GAMMA)
    for r_, path in ((reward, None), (None, save_reward(reward, tmp_path / "sa"))):
        rows = rollout("lstdmu/GridWorld-v0", r_ if path is None else path, seed=2, steps=200)
        for obs, a, _, _, r in rows:
            assert r == pytest.approx(theta[a * 25 + obs], rel=1e-12, abs=1e-12)


def test_cartpole_rbf_reward_at_every_step(tmp_path):
    phi = cartpole_rbf()
    theta = np.random.default_rng(3).normal(size=phi.n_features)
    path = save_reward(LinearReward(theta, phi, gamma=0.99), tmp_path / "cp")
    rows = rollout("CartPole-v1", path, seed=4, steps=200)
    assert any(row[3] for row in rows)
    centers = grid([-2.0, 2.0], [-1.0, 1.0], [-0.2, 0.2], [-1.0, 1.0])

    def direct(s):  # theta . [1, exp(-||s - c||^2 / 2)]
        return theta[0] + theta[1:] @ np.exp(-((s - centers) ** 2).sum(axis=1) / 2.0)

    for obs, _, nxt, terminated, r in rows:
        want = direct(obs) + (0.99 * direct(nxt) if terminated else 0.0)
        assert r == pytest.approx(want, rel=1e-10, abs=1e-12)


def test_gamma_argument_overrides_the_file(tmp_path):
    theta = np.ones(25)
    path = save_reward(LinearReward(theta, Tabular(25), gamma=GAMMA), tmp_path / "r")
    env = LearntReward(gym.make("lstdmu/GridWorld-v0"), path, gamma=0.5)
    assert env.gamma == 0.5
    with pytest.raises(DataError, match="gamma"):
        LearntReward(gym.make("lstdmu/GridWorld-v0"), path, gamma=1.0)


@pytest.mark.parametrize(
    ("env_id", "make"),
    [
        ("lstdmu/GridWorld-v0", lambda: LinearReward(np.arange(25.0), Tabular(25), gamma=GAMMA)),
        ("CartPole-v1", lambda: LinearReward(np.ones(17), cartpole_rbf(), gamma=0.99)),
        (
            "CartPole-v1",
            lambda: LinearStateActionReward(np.ones(34), StateAction(cartpole_rbf(), 2)),
        ),
    ],
)
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
@pytest.mark.filterwarnings("ignore:.*A Box observation space")
def test_passes_gymnasiums_env_checker(env_id, make):
    check_env(LearntReward(gym.make(env_id).unwrapped, make()), skip_render_check=True)


def test_refuses_what_is_not_a_reward_and_a_step_before_reset():
    with pytest.raises(DataError, match="expected a reward file or a learnt reward"):
        LearntReward(gym.make("CartPole-v1"), 3)
    env = LearntReward(gym.make("lstdmu/GridWorld-v0").unwrapped, LinearReward(
        np.ones(25), Tabular(25), gamma=GAMMA))
    with pytest.raises(gym.error.ResetNeeded):
        env.step(0)


@pytest.mark.slow
def test_dqn_example_runs(tmp_path):
    pytest.importorskip("stable_baselines3")
    res = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "learnt_reward_dqn.py"), "--steps", "2000",
         "--episodes", "3", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=900,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "true reward" in res.stdout and "learnt reward" in res.stdout
