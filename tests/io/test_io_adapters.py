"""imitation and d3rlpy data types, duck-typed (neither library is installed)."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import lstdmu
from lstdmu import DataError, Transitions
from lstdmu import io as lio


@dataclass(frozen=True)
class FakeTrajectory:  # the fields of imitation.data.types.Trajectory
    obs: np.ndarray
    acts: np.ndarray
    infos: Any
    terminal: bool


@dataclass(frozen=True)
class FakeTrajectoryWithRew(FakeTrajectory):
    rews: np.ndarray


@pytest.fixture(scope="module")
def grid() -> Transitions:
    return lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=120, seed=7)


# ------------------------------------------------------------------- imitation
def test_trajectories_terminal_truncated_and_fragment():
    obs = np.arange(8, dtype=np.float64).reshape(4, 2)
    trajs = [
        FakeTrajectoryWithRew(obs, np.array([0, 1, 1]), None, True, np.array([1.0, 2, 3])),
        FakeTrajectoryWithRew(
            obs + 10,
            np.array([1, 0, 0]),
            [{}, {}, {"TimeLimit.truncated": True}],
            True,
            np.zeros(3),
        ),
        FakeTrajectoryWithRew(obs + 20, np.array([0, 0, 1]), None, False, np.ones(3)),
    ]
    t = lio.from_imitation(trajs)
    assert len(t) == 9 and t.n_episodes == 3
    np.testing.assert_array_equal(t.terminations, [0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(t.truncations, [0, 0, 0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(t.next_observations[2], obs[3])  # obs holds T + 1 rows
    np.testing.assert_array_equal(t.rewards[:3], [1, 2, 3])
    one = lio.from_imitation(trajs[0])  # a single trajectory works too
    assert len(one) == 3 and one.terminations[-1]


def test_trajectories_without_rewards_drop_them():
    obs = np.arange(3)
    trajs = [
        FakeTrajectory(obs, np.array([0, 1]), None, True),
        FakeTrajectoryWithRew(obs, np.array([1, 1]), None, True, np.zeros(2)),
    ]
    assert lio.from_imitation(trajs).rewards is None


def test_round_trip_through_imitation_trajectories(grid):
    trajs = lio.to_imitation_trajectories(grid)
    assert len(trajs) == grid.n_episodes
    assert all(len(tr.obs) == len(tr.acts) + 1 == len(tr.infos) + 1 for tr in trajs)
    back = lio.from_imitation(trajs)
    for f in (
        "observations",
        "actions",
        "next_observations",
        "terminations",
        "truncations",
        "episode_starts",
        "rewards",
    ):
        np.testing.assert_array_equal(getattr(back, f), getattr(grid, f), err_msg=f)
    # The cut last episode is a fragment; a time-limited one says so in its last info.
    assert trajs[-1].terminal is False
    truncated = [tr for tr in trajs if tr.infos[-1].get("TimeLimit.truncated")]
    assert len(truncated) == int(grid.truncations.sum()) > 0


def test_to_imitation_refuses_an_end_inside_an_episode(grid):
    flags = grid.terminations.copy()
    inside = int(np.flatnonzero(~grid.episode_starts[1:] & ~flags[:-1])[0])
    flags[inside] = True
    odd = grid.replace(terminations=flags, episode_starts=grid.episode_starts)
    with pytest.raises(DataError, match="expected episode ends only at an episode's last"):
        lio.to_imitation_trajectories(odd)


def test_flat_imitation_transitions():
    n = 5
    flat = SimpleNamespace(
        obs=np.arange(n)[:, None].astype(np.float32),
        acts=np.array([0, 1, 0, 1, 1]),
        next_obs=np.arange(1, n + 1)[:, None].astype(np.float32),
        dones=np.array([False, True, False, False, True]),
        infos=np.array([{}, {}, {}, {}, {"TimeLimit.truncated": True}]),
    )
    t = lio.from_imitation(flat)
    np.testing.assert_array_equal(t.terminations, [0, 1, 0, 0, 0])
    np.testing.assert_array_equal(t.truncations, [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(t.episode_starts, [1, 0, 1, 0, 0])
    with pytest.raises(DataError, match=r"expected actions in \[0, 1\)"):
        lio.from_imitation(flat, n_actions=1)
    with pytest.raises(DataError, match="expected shape"):
        lio.from_imitation(flat, obs_shape=(2,))


def test_imitation_episode_with_no_transitions():
    with pytest.raises(DataError, match="imitation trajectory 1: expected at least one transition"):
        lio.from_imitation(
            [
                FakeTrajectory(np.arange(3), np.array([0, 1]), None, True),
                FakeTrajectory(np.arange(1), np.zeros(0, dtype=int), None, True),
            ]
        )


def test_imitation_missing_field_and_bad_dtype():
    with pytest.raises(DataError, match="expected a field 'acts'"):
        lio.from_imitation({"obs": np.arange(3), "terminal": True})
    bad = FakeTrajectory(np.array(["a", "b"]), np.array([0]), None, True)
    with pytest.raises(DataError, match="obs: expected a numeric array, got dtype <U1"):
        lio.from_imitation(bad)


# ---------------------------------------------------------------------- d3rlpy
def d3rlpy_rows():
    # Three episodes: rows 0-2 terminal at 2, rows 3-5 timeout at 5, rows 6-8 run to the end.
    obs = np.arange(9, dtype=np.float64)[:, None]
    return {
        "observations": obs,
        "actions": np.array([0, 1, 0, 1, 0, 1, 0, 1, 0]),
        "rewards": np.arange(9, dtype=np.float64),
        "terminals": np.array([0, 0, 1, 0, 0, 0, 0, 0, 0]),
        "timeouts": np.array([0, 0, 0, 0, 0, 1, 0, 0, 0]),
    }


def test_d3rlpy_flat_arrays_semantics():
    rows = d3rlpy_rows()
    t = lio.from_d3rlpy(**rows)
    # Kept rows: 0, 1, 2 (terminal), 3, 4 (5 is a timeout: dropped), 6, 7 (8 is the last row).
    np.testing.assert_array_equal(t.observations[:, 0], [0, 1, 2, 3, 4, 6, 7])
    np.testing.assert_array_equal(t.next_observations[:, 0], [1, 2, 2, 4, 5, 7, 8])
    np.testing.assert_array_equal(t.terminations, [0, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(t.truncations, [0, 0, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(t.episode_starts, [1, 0, 0, 1, 0, 1, 0])
    np.testing.assert_array_equal(t.rewards, [0, 1, 2, 3, 4, 6, 7])
    zeros = lio.from_d3rlpy(**rows, terminal_next_observation="zeros")
    assert zeros.next_observations[2, 0] == 0.0
    # The same from a mapping (a D4RL dict) or an object with those attributes.
    for holder in (rows, SimpleNamespace(**rows)):
        np.testing.assert_array_equal(lio.from_d3rlpy(holder).observations, t.observations)


def test_d3rlpy_with_next_observations_keeps_every_row():
    rows = d3rlpy_rows()
    nxt = rows["observations"] + 100
    t = lio.from_d3rlpy(**rows, next_observations=nxt)
    assert len(t) == 9
    np.testing.assert_array_equal(t.next_observations, nxt)
    np.testing.assert_array_equal(np.flatnonzero(t.terminations), [2])
    np.testing.assert_array_equal(np.flatnonzero(t.truncations), [5])
    np.testing.assert_array_equal(np.flatnonzero(t.episode_starts), [0, 3, 6])


def test_d3rlpy_without_terminal_info_warns():
    rows = d3rlpy_rows()
    with pytest.warns(lio.NoTerminalInfoWarning, match="one episode"):
        t = lio.from_d3rlpy(rows["observations"], rows["actions"])
    assert len(t) == 8 and t.n_episodes == 1 and not t.terminations.any()
    np.testing.assert_array_equal(t.next_observations[:, 0], np.arange(1, 9))


def test_d3rlpy_episode_with_no_transitions():
    rows = d3rlpy_rows()
    rows["timeouts"] = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0])  # row 3 alone: a one-row episode
    with pytest.raises(DataError, match="at least one transition per episode.*row 3"):
        lio.from_d3rlpy(**rows)


def test_d3rlpy_refusals():
    rows = d3rlpy_rows()
    with pytest.raises(DataError, match=r"terminals: expected shape \(9,\), got \(8,\)"):
        lio.from_d3rlpy(**{**rows, "terminals": rows["terminals"][:-1]})
    with pytest.raises(DataError, match="acts: expected shape"):
        lio.from_d3rlpy(**{**rows, "actions": rows["actions"][:5]})
    bad = rows["observations"].copy()
    bad[4] = np.nan
    with pytest.raises(DataError, match="d3rlpy arrays.*finite"):
        lio.from_d3rlpy(**{**rows, "observations": bad})
    with pytest.raises(DataError, match=r"expected actions in \[0, 1\)"):
        lio.from_d3rlpy(**rows, n_actions=1)
    with pytest.raises(DataError, match="empty"):
        lio.from_d3rlpy(np.zeros((0, 2)), np.zeros(0, dtype=int))


def test_d3rlpy_episodes_objects():
    eps = SimpleNamespace(
        episodes=[
            SimpleNamespace(
                observations=np.arange(3.0)[:, None],
                actions=np.array([[1], [0], [1]]),
                rewards=np.ones((3, 1)),
                terminated=True,
            ),
            SimpleNamespace(
                observations=np.arange(10.0, 14.0)[:, None],
                actions=np.array([[0], [0], [1], [1]]),
                rewards=np.ones((4, 1)),
                terminated=False,
            ),
        ]
    )
    t = lio.from_d3rlpy(eps)
    np.testing.assert_array_equal(t.observations[:, 0], [0, 1, 2, 10, 11, 12])
    np.testing.assert_array_equal(t.terminations, [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(t.truncations, [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(t.actions, [1, 0, 1, 0, 0, 1])
