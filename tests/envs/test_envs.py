"""Tests of the grid world and inverted pendulum environments."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lstdmu.envs import GridWorldEnv, InvertedPendulumEnv, register_envs
from lstdmu.envs.gridworld import (
    gridworld_start_distribution,
    gridworld_state_rewards,
    gridworld_terminal_states,
    gridworld_transition_matrix,
)

GRID_ID = "lstdmu/GridWorld-v0"
PENDULUM_ID = "lstdmu/InvertedPendulum-v0"


@pytest.fixture(scope="module", autouse=True)
def _registered():
    register_envs()


def _rollout(env_id: str, seed: int, n_steps: int, **kwargs) -> list:
    env = gym.make(env_id, **kwargs)
    actions = np.random.default_rng(seed + 1000)
    obs, _ = env.reset(seed=seed)
    trace = [np.asarray(obs).tolist()]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, _ = env.step(int(actions.integers(env.action_space.n)))
        trace.append((np.asarray(obs).tolist(), reward, terminated, truncated))
        if terminated or truncated:
            obs, _ = env.reset()
            trace.append(np.asarray(obs).tolist())
    return trace


def _assert_frequencies(counts: np.ndarray, probs: np.ndarray) -> None:
    n = counts.sum()
    freq = counts / n
    se = np.sqrt(probs * (1 - probs) / n)
    # Impossible successors must never occur; the others within 5 standard errors.
    assert np.all(counts[probs == 0] == 0), (freq, probs)
    np.testing.assert_array_less(np.abs(freq - probs), 5 * se + 1e-12)


# Registration and API conformity.


def test_register_is_idempotent_and_sets_time_limits():
    register_envs()
    register_envs()
    assert gym.spec(GRID_ID).entry_point == "lstdmu.envs.gridworld:GridWorldEnv"
    assert gym.spec(PENDULUM_ID).entry_point == "lstdmu.envs.pendulum:InvertedPendulumEnv"
    grid, pend = gym.make(GRID_ID), gym.make(PENDULUM_ID)
    assert grid.spec.max_episode_steps == 20
    assert pend.spec.max_episode_steps == 3000
    assert isinstance(grid.unwrapped, GridWorldEnv)
    assert isinstance(pend.unwrapped, InvertedPendulumEnv)


def test_check_env_grid():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(GRID_ID).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_check_env_pendulum():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(PENDULUM_ID).unwrapped)
    # The unbounded Box is deliberate (theta_dot has no a-priori bound); nothing else may warn.
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


@pytest.mark.parametrize("env_id", [GRID_ID, PENDULUM_ID])
def test_same_seed_same_rollout(env_id):
    assert _rollout(env_id, 3, 300) == _rollout(env_id, 3, 300)


def test_pendulum_different_seeds_differ():
    assert _rollout(PENDULUM_ID, 3, 50) != _rollout(PENDULUM_ID, 4, 50)


def test_invalid_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        GridWorldEnv(render_mode="human")
    with pytest.raises(ValueError, match="render_mode"):
        InvertedPendulumEnv(render_mode="human")


# Grid world: exact model.


def test_grid_model_shapes_and_values():
    env = gym.make(GRID_ID).unwrapped
    p = env.transition_matrix()
    assert p.shape == (25, 4, 25) and p.dtype == np.float64
    np.testing.assert_allclose(p.sum(axis=2), 1.0, rtol=0, atol=1e-12)
    assert (p >= 0).all()
    np.testing.assert_array_equal(p, gridworld_transition_matrix())

    term = env.terminal_states()
    assert term.dtype == np.bool_ and term.shape == (25,)
    assert np.flatnonzero(term).tolist() == [24]

    r = env.state_rewards()
    assert r.dtype == np.float64 and r.shape == (25,)
    assert r[24] == 1.0 and np.count_nonzero(r) == 1

    d = env.start_distribution()
    assert d.dtype == np.float64 and d.shape == (25,)
    assert d[0] == 1.0 and np.count_nonzero(d) == 1

    np.testing.assert_array_equal(term, gridworld_terminal_states())
    np.testing.assert_array_equal(r, gridworld_state_rewards())
    np.testing.assert_array_equal(d, gridworld_start_distribution())
    assert (env.n_states, env.n_actions, env.start_state, env.goal_state) == (25, 4, 0, 24)


def test_grid_hand_checked_entries():
    p = gridworld_transition_matrix()
    # From the corner (0, 0) going N: S and W bump into walls.
    assert p[0, 0, 5] == pytest.approx(0.925)
    assert p[0, 0, 0] == pytest.approx(0.05)
    assert p[0, 0, 1] == pytest.approx(0.025)
    assert np.count_nonzero(p[0, 0]) == 3
    # From the centre (2, 2) = 12 going E: four distinct neighbours.
    assert p[12, 2, 13] == pytest.approx(0.925)
    for s_next in (17, 7, 11):
        assert p[12, 2, s_next] == pytest.approx(0.025)
    assert p[12, 2, 12] == 0.0
    # From (4, 0) = 4 going E: E and S bump, so the agent stays with 0.925 + 0.025.
    assert p[4, 2, 4] == pytest.approx(0.95)
    assert p[4, 2, 9] == pytest.approx(0.025)
    assert p[4, 2, 3] == pytest.approx(0.025)


# Grid world: simulation.


@pytest.mark.parametrize("s, a", [(0, 0), (12, 2), (4, 2), (23, 3)])
def test_grid_step_batch_matches_model(s, a):
    env = GridWorldEnv()
    n = 200_000
    rng = np.random.default_rng(10 + s)
    next_s, rewards, terminated = env.step_batch(np.full(n, s), np.full(n, a), rng)
    assert next_s.dtype == np.int64 and rewards.dtype == np.float64
    assert terminated.dtype == np.bool_
    _assert_frequencies(np.bincount(next_s, minlength=25), env.transition_matrix()[s, a])


@pytest.mark.parametrize("s, a", [(0, 0), (18, 1)])
def test_grid_single_step_matches_model(s, a):
    env = GridWorldEnv()
    env.reset(seed=s)
    counts = np.zeros(25, dtype=np.int64)
    for _ in range(20_000):
        env.state = s
        obs, *_ = env.step(a)
        assert isinstance(obs, np.int64)
        counts[obs] += 1
    _assert_frequencies(counts, env.transition_matrix()[s, a])


def test_grid_reset_batch():
    obs = GridWorldEnv().reset_batch(7, np.random.default_rng(0))
    assert obs.dtype == np.int64
    assert obs.tolist() == [0] * 7


def test_grid_goal_terminates_with_reward_one():
    env = GridWorldEnv()
    next_s, rewards, terminated = env.step_batch(
        np.full(5000, 23), np.full(5000, 2), np.random.default_rng(1)
    )
    in_goal = next_s == 24
    assert 0 < in_goal.sum() < 5000
    np.testing.assert_array_equal(terminated, in_goal)
    np.testing.assert_array_equal(rewards, in_goal.astype(float))

    # The same through the Gymnasium API, from (4, 3) = 19 heading N.
    env = gym.make(GRID_ID)
    env.reset(seed=2)
    seen_goal = seen_other = False
    for _ in range(200):
        env.reset()
        env.unwrapped.state = 19
        obs, reward, terminated, truncated, _ = env.step(0)
        assert terminated == (obs == 24)
        assert reward == (1.0 if obs == 24 else 0.0)
        assert not truncated
        seen_goal |= bool(terminated)
        seen_other |= not terminated
    assert seen_goal and seen_other


def test_grid_time_limit_truncates_at_20():
    env = gym.make(GRID_ID)
    env.reset(seed=0)
    for t in range(1, 21):
        # Heading W from the west wall cannot reach the goal in 20 steps at this seed.
        _, reward, terminated, truncated, _ = env.step(3)
        assert not terminated and reward == 0.0
        assert truncated == (t == 20)


def test_grid_batch_and_single_env_agree_for_one_rollout():
    env = GridWorldEnv()
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    obs_b = env.reset_batch(1, rng)
    actions = np.random.default_rng(0).integers(4, size=100)
    for a in actions:
        obs, reward, terminated, _, _ = env.step(int(a))
        obs_b, rewards, term_b = env.step_batch(obs_b, np.array([a]), rng)
        assert (obs, reward, terminated) == (obs_b[0], rewards[0], term_b[0])
        if terminated:
            env.state, obs_b = 0, np.zeros(1, dtype=np.int64)


@pytest.mark.parametrize(
    "obs, actions, match",
    [
        ([0, 1], [0, 4], r"actions must be in \[0, 4\), got \[4\]"),
        ([0, 1], [-1, 0], r"actions must be in \[0, 4\), got \[-1\]"),
        ([0, 25], [0, 0], r"obs must be in \[0, 25\), got \[25\]"),
        ([0, 1], [0.0, 1.0], r"actions must be integers .* got dtype float64"),
        ([0, 1], [0], r"equal length"),
    ],
)
def test_grid_invalid_inputs(obs, actions, match):
    env = GridWorldEnv()
    with pytest.raises(ValueError, match=match):
        env.step_batch(np.array(obs), np.array(actions), np.random.default_rng(0))


def test_grid_invalid_single_action():
    env = GridWorldEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be in \[0, 4\), got \[7\]"):
        env.step(7)


def test_grid_render_ansi():
    env = GridWorldEnv(render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == ". . . . G\n" + ". . . . .\n" * 3 + "A . . . .\n"


# Inverted pendulum.


def _hand_step(theta, theta_dot, u):
    """Reference step written out from the section 9.2 formula, constants inline."""
    alpha = 1 / (2.0 + 8.0)
    acc = (
        9.8 * math.sin(theta)
        - alpha * 2.0 * 0.5 * theta_dot**2 * math.sin(2 * theta) / 2
        - alpha * math.cos(theta) * u
    ) / (4 * 0.5 / 3 - alpha * 2.0 * 0.5 * math.cos(theta) ** 2)
    return theta + theta_dot * 0.1, theta_dot + acc * 0.1


def test_pendulum_hand_computed_step():
    env = InvertedPendulumEnv(noise="none")
    env.reset(seed=0)
    # From rest with +50 N: theta_ddot = -5 / (2/3 - 1/10) = -150/17.
    env.state = np.array([0.0, 0.0])
    obs, reward, terminated, truncated, info = env.step(2)
    np.testing.assert_allclose(obs, [0.0, -15 / 17], rtol=1e-14, atol=0)
    assert (reward, terminated, truncated, info) == (0.0, False, False, {})

    # A generic state, with each action; the literals were checked by hand to 4 digits.
    for action, u, expected_theta_dot in [
        (0, -50.0, 0.6310650414970866),
        (1, 0.0, -0.1990850093637736),
        (2, 50.0, -1.029235060224634),
    ]:
        env.state = np.array([0.3, -0.7])
        obs, *_ = env.step(action)
        np.testing.assert_allclose(obs, _hand_step(0.3, -0.7, u), rtol=1e-14, atol=0)
        np.testing.assert_allclose(obs, [0.23, expected_theta_dot], rtol=1e-12, atol=0)


def test_pendulum_step_batch_equals_single_steps():
    env = InvertedPendulumEnv(noise="none")
    n, horizon = 64, 40
    rng = np.random.default_rng(0)
    start = rng.uniform(-0.3, 0.3, size=(n, 2))
    actions = rng.integers(3, size=(horizon, n))

    batch = start.copy()
    for t in range(horizon):
        batch, rewards, terminated = env.step_batch(batch, actions[t], rng)
    singles = []
    for i in range(n):
        env.state = start[i].copy()
        for t in range(horizon):
            obs, *_ = env.step(int(actions[t, i]))
        singles.append(obs)
    np.testing.assert_array_equal(batch, np.array(singles))
    assert batch.dtype == np.float64 and rewards.shape == (n,) and terminated.dtype == np.bool_


@pytest.mark.parametrize("noise", ["uniform", "integer"])
def test_pendulum_seeded_batch_of_one_equals_env(noise):
    env = InvertedPendulumEnv(noise=noise)
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(11)
    obs_b = env.reset_batch(1, rng)
    np.testing.assert_array_equal(obs, obs_b[0])
    for a in np.random.default_rng(0).integers(3, size=30):
        obs, *_ = env.step(int(a))
        obs_b, *_ = env.step_batch(obs_b, np.array([a]), rng)
        np.testing.assert_array_equal(obs, obs_b[0])


def test_pendulum_failure():
    env = InvertedPendulumEnv(noise="none")
    env.reset(seed=0)
    env.state = np.array([1.5, 2.0])
    obs, reward, terminated, truncated, _ = env.step(1)
    assert obs[0] == pytest.approx(1.7)
    assert (reward, terminated, truncated) == (-1.0, True, False)

    env.state = np.array([-1.5, -2.0])
    _, reward, terminated, _, _ = env.step(1)
    assert (reward, terminated) == (-1.0, True)

    # Just inside the limit: no failure.
    env.state = np.array([math.pi / 2 - 0.01, 0.0])
    _, reward, terminated, _, _ = env.step(1)
    assert (reward, terminated) == (0.0, False)

    states = np.array([[0.0, 0.0], [math.pi / 2, 5.0], [-1.6, 0.0], [1.6, 0.5]])
    np.testing.assert_array_equal(env.is_failure(states), [False, False, True, True])
    np.testing.assert_array_equal(env.state_rewards(states), [0.0, 0.0, -1.0, -1.0])
    next_states, rewards, terminated = env.step_batch(
        states, np.ones(4, dtype=int), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(terminated, [False, True, True, True])
    np.testing.assert_array_equal(rewards, [0.0, -1.0, -1.0, -1.0])
    np.testing.assert_array_equal(env.state_rewards(next_states), rewards)


def test_pendulum_start_states():
    env = gym.make(PENDULUM_ID)
    starts = np.array([env.reset(seed=s)[0] for s in range(300)])
    starts_b = env.unwrapped.reset_batch(5000, np.random.default_rng(0))
    for x in (starts, starts_b):
        assert x.dtype == np.float64 and x.shape[1] == 2
        assert np.all(np.abs(x) <= 0.1)
        # Spread over the whole interval, in both coordinates.
        assert np.all(x.min(axis=0) < -0.09) and np.all(x.max(axis=0) > 0.09)


def _recovered_noise(env: InvertedPendulumEnv, n: int) -> np.ndarray:
    """Noise force recovered from one step from rest with action 1 (no push)."""
    rng = np.random.default_rng(0)
    next_obs, _, _ = env.step_batch(np.zeros((n, 2)), np.ones(n, dtype=int), rng)
    # From rest, theta_dot' = -dt * alpha * u / (4l/3 - alpha m l).
    return -next_obs[:, 1] * (4 * 0.5 / 3 - 0.1 * 2.0 * 0.5) / (0.1 * 0.1)


def test_pendulum_integer_noise_offsets():
    u = _recovered_noise(InvertedPendulumEnv(noise="integer"), 3000)
    rounded = np.round(u)
    np.testing.assert_allclose(u, rounded, atol=1e-9)
    values, counts = np.unique(rounded, return_counts=True)
    assert values.tolist() == [-1.0, 0.0, 1.0]
    assert counts.min() > 800


def test_pendulum_uniform_and_no_noise():
    u = _recovered_noise(InvertedPendulumEnv(), 5000)
    assert np.all(np.abs(u) <= 10 + 1e-9)
    assert u.min() < -9.5 and u.max() > 9.5
    assert abs(u.mean()) < 0.5
    assert np.all(_recovered_noise(InvertedPendulumEnv(noise="none"), 10) == 0.0)


def test_pendulum_invalid_noise_option():
    with pytest.raises(ValueError, match=r"'uniform', 'integer', 'none'.*'gaussian'"):
        InvertedPendulumEnv(noise="gaussian")
    with pytest.raises(ValueError, match="noise must be one of"):
        gym.make(PENDULUM_ID, noise="Uniform")


def test_pendulum_invalid_actions_and_obs():
    env = InvertedPendulumEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be in \{0, 1, 2\}, got \[3\]"):
        env.step(3)
    with pytest.raises(ValueError, match=r"actions must be in \{0, 1, 2\}, got \[-1\]"):
        env.step_batch(np.zeros((2, 2)), np.array([0, -1]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="got dtype float64"):
        env.step_batch(np.zeros((2, 2)), np.array([0.0, 1.0]), np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"obs must have shape \(n, 2\), got \(2,\)"):
        env.step_batch(np.zeros(2), np.array([0]), np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"actions must have shape \(2,\)"):
        env.step_batch(np.zeros((2, 2)), np.array([0]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="n must be a non-negative integer"):
        env.reset_batch(-1, np.random.default_rng(0))


def test_pendulum_constants_are_arguments():
    env = InvertedPendulumEnv(
        noise="none",
        gravity=3.0,
        pole_mass=1.0,
        cart_mass=3.0,
        pole_length=1.0,
        dt=0.05,
        force_magnitude=20.0,
    )
    env.reset(seed=0)
    env.state = np.array([0.2, 1.0])
    obs, *_ = env.step(2)
    # alpha = 1/4, u = +20.
    acc = (3.0 * math.sin(0.2) - 0.25 * math.sin(0.4) / 2 - 0.25 * math.cos(0.2) * 20.0) / (
        4 / 3 - 0.25 * math.cos(0.2) ** 2
    )
    np.testing.assert_allclose(obs, [0.25, 1.0 + 0.05 * acc], rtol=1e-14)


@pytest.mark.parametrize("kwargs", [{"pole_mass": 0.0}, {"dt": -0.1}, {"pole_length": 0}])
def test_pendulum_invalid_constants(kwargs):
    with pytest.raises(ValueError, match=f"{next(iter(kwargs))} must be > 0"):
        InvertedPendulumEnv(**kwargs)


# ----------------------------------------------------------------------------- changed dynamics
def test_pendulum_negative_force_reverses_the_motor():
    """force_magnitude=-50: action 0 pushes as action 2 of the standard motor, and back."""
    std = InvertedPendulumEnv(noise="none")
    rev = InvertedPendulumEnv(noise="none", force_magnitude=-50.0)
    obs = np.array([[0.2, -0.3], [-0.1, 0.5], [0.0, 0.0]])
    rng = np.random.default_rng(0)
    for a, b in ((0, 2), (1, 1), (2, 0)):
        got = rev.step_batch(obs, np.full(3, a), rng)[0]
        want = std.step_batch(obs, np.full(3, b), rng)[0]
        np.testing.assert_allclose(got, want)
    assert not np.allclose(rev.step_batch(obs, np.zeros(3, int), rng)[0],
                           std.step_batch(obs, np.zeros(3, int), rng)[0])  # fmt: skip


def test_gridworld_defaults_are_the_papers_grid():
    env = GridWorldEnv(size=5, slip=0.1, walls=())
    np.testing.assert_array_equal(env.transition_matrix(), gridworld_transition_matrix())
    assert env.n_states == 25 and env.goal_state == 24


def test_wall_with_gap_cells():
    from lstdmu.envs.gridworld import wall_with_gap

    # 7 x 7, column 3: every row but the gap's; s = x + 7 y
    assert wall_with_gap(7, 3, 6) == (3, 10, 17, 24, 31, 38)
    assert wall_with_gap(7, 3, 0) == (10, 17, 24, 31, 38, 45)
    with pytest.raises(ValueError, match="gap_row"):
        wall_with_gap(7, 3, 7)


def test_gridworld_walls_block_moves_and_the_gap_lets_through():
    from lstdmu.envs.gridworld import wall_with_gap

    walls = wall_with_gap(7, 3, 0)  # the gap at the bottom
    env = GridWorldEnv(size=7, slip=0.0, walls=walls)
    p = env.transition_matrix()
    assert p.shape == (49, 4, 49)
    np.testing.assert_allclose(p.sum(axis=2), 1.0)
    east = 2
    assert p[2 + 7 * 6, east, 2 + 7 * 6] == 1.0  # (2, 6) east: the wall at (3, 6), stays
    assert p[2, east, 3] == 1.0  # (2, 0) east: through the gap to (3, 0)
    free = np.setdiff1d(np.arange(49), walls)
    assert p[np.ix_(free, range(4), list(walls))].sum() == 0.0  # a wall cell is never entered
    rng = np.random.default_rng(0)
    nxt, _, _ = env.step_batch(np.array([2 + 7 * 6, 2]), np.array([east, east]), rng)
    np.testing.assert_array_equal(nxt, [2 + 7 * 6, 3])
    assert env.terminal_states()[48] and env.state_rewards()[48] == 1.0
    with pytest.raises(ValueError, match="walls"):
        GridWorldEnv(size=7, walls=(48,))
    with pytest.raises(ValueError, match="size"):
        GridWorldEnv(size=1)
    assert "#" in GridWorldEnv(size=7, walls=walls, render_mode="ansi").render()
