"""``lstdmu show``: the values drawn are the reward computed directly (GridWorld grid,
continuous heat maps, state-action rewards, the true reward, the re-solved value), and
the image is written, decodes and is not blank; clean errors for mistakes."""

from __future__ import annotations

import gymnasium as gym
import matplotlib.image
import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.cli.show import figure, panels, state_grid
from lstdmu.envs.gridworld import gridworld_state_rewards
from lstdmu.features import (
    RBF,
    Fourier,
    ScaledFeatures,
    StateAction,
    Tabular,
    grid,
    pendulum_features,
)
from lstdmu.policies.rewards import LinearReward, LinearStateActionReward
from lstdmu.policies.serialize import save_reward

runner = CliRunner()
GRID = "lstdmu/GridWorld-v0"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def drawn(fig) -> list[np.ndarray]:
    """The arrays of a figure's heat maps, as matplotlib holds them."""
    return [np.asarray(ax.images[0].get_array()) for ax in fig.axes if ax.images]


def check_png(path):
    assert path.stat().st_size > 5000
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert image.std() > 0.01  # not one colour


def test_gridworld_state_reward_is_drawn_as_its_grid(tmp_path):
    theta = np.random.default_rng(0).normal(size=25)
    reward = LinearReward(theta, Tabular(25), gamma=0.9)
    env = gym.make(GRID)
    g = state_grid(reward, env.observation_space, grid_width=5)
    items = panels(reward, env, g)
    assert [p.title for p in items] == ["learnt reward R(s)", "true reward R(s)"]
    want = np.array([[theta[x + 5 * y] for x in range(5)] for y in range(5)])  # row y, col x
    truth = np.array([[gridworld_state_rewards()[x + 5 * y] for x in range(5)] for y in range(5)])
    got = drawn(figure(items, "t"))
    np.testing.assert_array_equal(got[0], want)
    np.testing.assert_array_equal(got[1], truth)
    out = tmp_path / "r.png"
    res = invoke("show", save_reward(reward, tmp_path / "r"), "--env", GRID, "--out", out)
    assert res.exit_code == 0, res.output
    check_png(out)


def test_state_action_reward_one_action_or_the_best(tmp_path):
    theta = np.random.default_rng(1).normal(size=100)
    reward = LinearStateActionReward(theta, StateAction(Tabular(25), 4), gamma=0.9)
    env = gym.make(GRID)
    g = state_grid(reward, env.observation_space, grid_width=5)
    table = theta.reshape(4, 25)  # [a, s]
    for action, want in ((None, table.max(axis=0)), (2, table[2])):
        got = drawn(figure(panels(reward, env, g, action=action), "t"))[0]
        np.testing.assert_array_equal(got, want.reshape(5, 5))
    path = save_reward(reward, tmp_path / "sa")
    for extra in ((), ("--action", 3)):
        res = invoke("show", path, "--env", GRID, "--out", tmp_path / "sa.png", *extra)
        assert res.exit_code == 0, res.output
        check_png(tmp_path / "sa.png")


def test_continuous_heat_map_over_two_dimensions_with_the_others_fixed(tmp_path):
    centers = grid([-2.0, 2.0], [-1.0, 1.0], [-0.2, 0.2], [-1.0, 1.0])
    phi = RBF(centers, sigma=1.0)
    theta = np.random.default_rng(2).normal(size=phi.n_features)
    reward = LinearReward(theta, phi, gamma=0.99)
    env = gym.make("CartPole-v1")
    g = state_grid(reward, env.observation_space, dims=(0, 2), fix={1: 0.5}, resolution=7)
    got = drawn(figure(panels(reward, env, g), "t"))
    assert len(got) == 1  # CartPole knows no state reward
    low = env.observation_space.low.astype(float)  # x, theta: finite
    high = env.observation_space.high.astype(float)
    rbf_low, rbf_high = centers.min(axis=0) - 1.0, centers.max(axis=0) + 1.0
    xs, ts = np.linspace(low[0], high[0], 7), np.linspace(low[2], high[2], 7)
    middle = (rbf_low[3] + rbf_high[3]) / 2  # theta_dot: unbounded, the features' box
    want = np.empty((7, 7))
    for row, t in enumerate(ts):
        for col, x in enumerate(xs):
            s = np.array([x, 0.5, t, middle])
            want[row, col] = theta[0] + theta[1:] @ np.exp(-((s - centers) ** 2).sum(1) / 2)
    np.testing.assert_allclose(got[0], want, rtol=1e-12, atol=1e-12)
    out = tmp_path / "cp.png"
    res = invoke("show", save_reward(reward, tmp_path / "cp"), "--env", "CartPole-v1", "--dims",
                 "0,2", "--fix", "1=0.5", "--out", out)
    assert res.exit_code == 0, res.output
    check_png(out)


@pytest.mark.parametrize("kind", ["rbf-sa", "fourier", "scaled"])
def test_every_continuous_reward_type_is_drawn_as_computed(tmp_path, kind):
    env = gym.make("lstdmu/MountainCar-v0")
    low, high = env.observation_space.low, env.observation_space.high
    base = Fourier(low, high, order=2)
    if kind == "rbf-sa":
        psi = StateAction(RBF(grid(*np.linspace(low, high, 3).T), sigma=0.3), 3)
        theta = np.random.default_rng(4).normal(size=psi.n_features)
        reward = LinearStateActionReward(theta, psi)
    elif kind == "fourier":
        reward = LinearReward(np.random.default_rng(5).normal(size=9), base, gamma=0.99)
    else:
        scaled = ScaledFeatures(base, -np.ones(9), np.ones(9))
        reward = LinearReward(np.random.default_rng(6).normal(size=9), scaled, gamma=0.99)
    g = state_grid(reward, env.observation_space, resolution=5)
    got = drawn(figure(panels(reward, env, g, action=1 if kind == "rbf-sa" else None), "t"))
    if kind == "rbf-sa":
        want = reward.all_actions(g.observations)[:, 1]
    else:
        want = reward(g.observations)
    np.testing.assert_array_equal(got[0], want.reshape(5, 5))
    xs = np.linspace(low[0], high[0], 5)  # columns: position, rows: velocity
    np.testing.assert_allclose(g.observations.reshape(5, 5, 2)[0, :, 0], xs)
    out = tmp_path / f"{kind}.png"
    res = invoke("show", save_reward(reward, tmp_path / kind), "--env", "lstdmu/MountainCar-v0",
                 "--out", out)
    assert res.exit_code == 0, res.output
    check_png(out)


def test_pendulum_shows_its_true_reward_and_the_re_solved_value(tmp_path):
    phi = pendulum_features()[0]
    reward = LinearReward(np.random.default_rng(3).normal(size=10), phi, gamma=0.95)
    env = gym.make("lstdmu/InvertedPendulum-v0")
    data = lstdmu.collect(env, "random", n_episodes=20, seed=0)
    g = state_grid(reward, env.observation_space, data=data, resolution=9)
    policy = lstdmu.solve(reward, data, n_actions=3).policy
    items = panels(reward, env, g, policy=policy)
    got = drawn(figure(items, "t"))
    assert len(got) == 3
    np.testing.assert_array_equal(got[0], reward(g.observations).reshape(9, 9))
    np.testing.assert_array_equal(got[1], env.unwrapped.state_rewards(g.observations).reshape(9, 9))
    np.testing.assert_allclose(got[2], policy.q_values(g.observations).max(1).reshape(9, 9))
    path = save_reward(reward, tmp_path / "p")
    batch = lio.save(data, tmp_path / "d.npz")
    out = tmp_path / "p.png"
    res = invoke("show", path, "--env", "lstdmu/InvertedPendulum-v0", "--data", batch, "--out", out)
    assert res.exit_code == 0 and "3 panels" in res.output, res.output
    check_png(out)


def test_show_errors_are_one_line(tmp_path):
    path = save_reward(LinearReward(np.ones(25), Tabular(25), gamma=0.9), tmp_path / "r")
    cases = [
        (("--out", tmp_path / "r.txt"), "--out: expected a file ending"),
        (("--out", tmp_path), "--out: expected a file path"),
        (("--dims", "0"), "--dims"),
        (("--fix", "1:2"), "--fix"),
        (("--action", 1), "--action: expected a state-action reward"),
        (("--policy", tmp_path / "none.json"), "none.json"),
        (("--env", "NoSuchEnv-v0"), "--env"),
    ]
    for extra, message in cases:
        args = ["show", path, "--env", GRID, "--out", tmp_path / "ok.png", *extra]
        res = invoke(*args)
        assert res.exit_code == 2, (extra, res.output)
        assert message in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "ok.png").exists()


@pytest.mark.parametrize("dims", [(0, 0), (0, 5)])
def test_state_grid_refuses_bad_dimensions(dims):
    reward = LinearReward(np.ones(17), RBF(grid(*[[-1.0, 1.0]] * 4), sigma=1.0))
    with pytest.raises(ValueError, match="--dims"):
        state_grid(reward, gym.make("CartPole-v1").observation_space, dims=dims)


def test_a_larger_gridworld_is_drawn_at_its_own_size(tmp_path, monkeypatch):
    """A 7x7 grid (the transfer benchmark's) is drawn 7 by 7, not as the paper's 5 by 5."""
    import lstdmu.cli.show as show
    from lstdmu.envs.gridworld import GridWorldEnv

    gym.register(id="lstdmu-test/Grid7-v0", entry_point=GridWorldEnv, kwargs={"size": 7})
    theta = np.random.default_rng(1).normal(size=49)
    seen = []

    def record(items, title):
        seen.append(items)
        return figure(items, title)

    monkeypatch.setattr(show, "figure", record)
    path = save_reward(LinearReward(theta, Tabular(49), gamma=0.9), tmp_path / "r7")
    res = invoke("show", path, "--env", "lstdmu-test/Grid7-v0", "--out", tmp_path / "r7.png")
    assert res.exit_code == 0, res.output
    want = np.array([[theta[x + 7 * y] for x in range(7)] for y in range(7)])
    np.testing.assert_array_equal(drawn(figure(seen[0], "t"))[0], want)
