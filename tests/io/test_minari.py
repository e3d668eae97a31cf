"""Minari datasets in and out, fully offline under a temporary MINARI_DATASETS_PATH."""

from __future__ import annotations

import shutil
import warnings

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu import DataError
from lstdmu import io as lio
from tests.helpers import assert_same_transitions

minari = pytest.importorskip("minari")
from minari.data_collector.episode_buffer import EpisodeBuffer  # noqa: E402


@pytest.fixture
def datasets(tmp_path, monkeypatch):
    """A private Minari root; every dataset made in it is deleted afterwards."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    yield tmp_path / "minari"
    for dataset_id in list(minari.list_local_datasets()):
        minari.delete_dataset(dataset_id)
    assert not minari.list_local_datasets()


def test_round_trip_gridworld_with_a_cut_last_episode(datasets):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=150, seed=0)
    # The last episode is cut: neither terminated nor truncated, as collect records it.
    assert not t.terminations[-1] and not t.truncations[-1]
    assert t.terminations.any() and t.truncations.any()
    ds = lio.to_minari(t, "lstdmu/grid/random-v0", env="lstdmu/GridWorld-v0", author="tests")
    assert ds.spec.env_spec.id == "lstdmu/GridWorld-v0"  # string entry point: serialised
    assert ds.total_episodes == t.n_episodes and ds.total_steps == len(t)
    back = lio.from_minari("lstdmu/grid/random-v0")
    assert_same_transitions(back, t)
    last = list(minari.load_dataset("lstdmu/grid/random-v0").iterate_episodes())[-1]
    assert not last.terminations[-1] and not last.truncations[-1]


@pytest.mark.parametrize(
    "env_id", ["lstdmu/InvertedPendulum-v0", "CartPole-v1"], ids=["pendulum", "cartpole"]
)
def test_round_trip_float_observations_and_weights(datasets, env_id):
    t = lstdmu.collect(env_id, "random", n_episodes=6, seed=1)
    t = t.replace(weights=np.random.default_rng(0).uniform(0, 3, len(t)))
    lio.to_minari(t, "float-v0", env=env_id)
    back = lio.from_minari(minari.load_dataset("float-v0"))
    assert_same_transitions(back, t)
    assert back.observations.dtype == gym.make(env_id).observation_space.dtype


def test_round_trip_without_rewards_and_without_env(datasets):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=4, seed=2).replace(rewards=None)
    ds = lio.to_minari(t, "norew-v0")  # spaces inferred: Discrete states and actions
    assert isinstance(ds.observation_space, gym.spaces.Discrete)
    assert ds.action_space == gym.spaces.Discrete(int(t.actions.max()) + 1)
    assert_same_transitions(lio.from_minari("norew-v0"), t)
    assert_same_transitions(lio.load("minari:norew-v0"), t)
    lio.save(t, "minari:norew-copy-v0")
    assert_same_transitions(lio.load("minari:norew-copy-v0"), t)


def test_reads_a_dataset_made_by_minari_itself(datasets):
    obs_a = np.array([[0.0, 1.0], [0.5, 1.5], [1.0, 2.0], [9.0, 9.0]])
    obs_b = np.array([[3.0, 3.0], [4.0, 4.0]])
    buffers = [
        EpisodeBuffer(
            observations=obs_a,
            actions=np.array([1, 0, 2]),
            rewards=[0.0, 0.5, 1.0],
            terminations=[False, False, True],
            truncations=[False, False, False],
        ),
        EpisodeBuffer(
            observations=obs_b,
            actions=np.array([2]),
            rewards=[-1.0],
            terminations=[False],
            truncations=[True],
        ),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            "native-v0",
            buffers,
            observation_space=gym.spaces.Box(-10, 10, (2,), np.float64),
            action_space=gym.spaces.Discrete(3),
            data_format="arrow",
        )
    t = lio.from_minari("native-v0")
    np.testing.assert_array_equal(t.observations, np.concatenate([obs_a[:-1], obs_b[:-1]]))
    # The last observation of each episode is its last next_observation.
    np.testing.assert_array_equal(t.next_observations, np.concatenate([obs_a[1:], obs_b[1:]]))
    np.testing.assert_array_equal(t.actions, [1, 0, 2, 2])
    np.testing.assert_array_equal(t.terminations, [False, False, True, False])
    np.testing.assert_array_equal(t.truncations, [False, False, False, True])
    np.testing.assert_array_equal(t.episode_starts, [True, False, False, True])
    np.testing.assert_array_equal(t.rewards, [0.0, 0.5, 1.0, -1.0])
    assert t.weights is None


def test_action_space_start_is_removed(datasets):
    buffers = [
        EpisodeBuffer(
            observations=np.array([0, 1, 2]),
            actions=np.array([5, 6]),
            rewards=[0.0, 0.0],
            terminations=[False, True],
            truncations=[False, False],
        )
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            "start-v0",
            buffers,
            observation_space=gym.spaces.Discrete(3),
            action_space=gym.spaces.Discrete(2, start=5),
            data_format="arrow",
        )
    np.testing.assert_array_equal(lio.from_minari("start-v0").actions, [0, 1])


def test_an_episode_with_no_transitions_is_refused(datasets):
    buffers = [
        EpisodeBuffer(
            observations=np.array([3]),
            actions=np.zeros(0, dtype=np.int64),
            rewards=[],
            terminations=[],
            truncations=[],
        )
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            "empty-episode-v0",
            buffers,
            observation_space=gym.spaces.Discrete(5),
            action_space=gym.spaces.Discrete(2),
            data_format="arrow",
        )
    with pytest.raises(DataError, match=r"empty-episode-v0.*episode 0.*at least one transition"):
        lio.from_minari("empty-episode-v0")


def test_continuous_actions_are_refused(datasets):
    buffers = [
        EpisodeBuffer(
            observations=np.zeros((2, 1), dtype=np.float32),
            actions=np.zeros((1, 1), dtype=np.float32),
            rewards=[0.0],
            terminations=[True],
            truncations=[False],
        )
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            "box-actions-v0",
            buffers,
            observation_space=gym.spaces.Box(-1, 1, (1,)),
            action_space=gym.spaces.Box(-1, 1, (1,)),
            data_format="arrow",
        )
    with pytest.raises(DataError, match=r"action space: expected a Discrete space, got Box"):
        lio.from_minari("box-actions-v0")


def test_to_minari_refuses_what_it_cannot_store(datasets):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=3, seed=4)
    broken = t.replace(next_observations=np.where(np.arange(len(t)) == 2, 7, t.next_observations))
    with pytest.raises(DataError, match=r"next_observations\[t\] == observations\[t \+ 1\]"):
        lio.to_minari(broken, "broken-v0")
    assert not (datasets / "broken-v0").exists()
    lio.to_minari(t, "taken-v0")
    with pytest.raises(DataError, match="expected a new dataset id"):
        lio.to_minari(t, "taken-v0")
    with pytest.raises(DataError, match=r"expected actions in \[0, 2\)"):
        lio.to_minari(t, "small-v0", action_space=gym.spaces.Discrete(2))


def test_failed_write_leaves_no_partial_dataset(datasets, monkeypatch):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=2, seed=5)
    storage = pytest.importorskip("minari.dataset.minari_storage")

    def failing(self, metadata):
        raise OSError("disk full")

    monkeypatch.setattr(storage.MinariStorage, "update_metadata", failing)
    with pytest.raises(OSError):
        lio.to_minari(t, "partial-v0")
    assert not (datasets / "partial-v0").exists()


# ------------------------------------------------ a data file never builds an environment
def _booby_trap(datasets, marker, *, drop=("observation_space",)):
    """A dataset whose metadata names ``os:system`` as its environment, spaces dropped."""
    import json

    from gymnasium.envs.registration import EnvSpec

    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=3, seed=0)
    lio.to_minari(t, "trap-v0")
    meta_path = datasets / "trap-v0" / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    for key in drop:
        meta.pop(key, None)
    spec = EnvSpec("Trap-v0", entry_point="os:system", kwargs={"command": f"touch {marker}"})
    meta["env_spec"] = spec.to_json()
    meta_path.write_text(json.dumps(meta))
    return t


@pytest.mark.parametrize(
    "drop", [("observation_space",), ("action_space",), ()], ids=["no obs", "no act", "both"]
)
def test_a_dataset_naming_a_command_as_its_environment_runs_nothing(datasets, tmp_path, drop):
    marker = tmp_path / "marker"
    t = _booby_trap(datasets, marker, drop=drop)
    if drop:
        with pytest.raises(DataError, match="stored .*_space.*does not build the environment"):
            lio.from_minari("trap-v0")
    else:  # the spaces are stored: the data loads, the env_spec is never used
        assert_same_transitions(lio.from_minari("trap-v0"), t)
    assert not marker.exists()


def test_cli_info_and_learn_on_a_booby_trapped_dataset_run_nothing(datasets, tmp_path):
    from typer.testing import CliRunner

    from lstdmu.cli import app

    marker = tmp_path / "marker"
    _booby_trap(datasets, marker)
    runner = CliRunner()
    for args in (
        ["info", "minari:trap-v0"],
        ["learn", "minari:trap-v0", "--env", "lstdmu/GridWorld-v0", "--out", str(tmp_path / "o")],
    ):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, r.output
        assert "does not build the environment" in r.output
        assert "Traceback" not in r.output and not isinstance(r.exception, AssertionError)
    assert not marker.exists()


def test_a_stored_box_space_is_checked_before_it_is_built(datasets):
    import json

    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_episodes=2, seed=0)
    lio.to_minari(t, "box-v0")
    meta_path = datasets / "box-v0" / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    space = json.loads(meta["observation_space"])
    # A 10^12-value shape with scalar bounds: refused before anything is built.
    meta["observation_space"] = json.dumps({**space, "shape": [10**6, 10**6], "low": 0, "high": 1})
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DataError, match="low: expected 1000000000000 values"):
        lio.from_minari("box-v0")
    meta["observation_space"] = json.dumps({"type": "Dict", "subspaces": {}})
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DataError, match="expected a Box or Discrete space, got 'Dict'"):
        lio.from_minari("box-v0")
    meta_path.write_text("[" * 100_000)
    with pytest.raises(DataError, match="nested at most"):
        lio.from_minari("box-v0")
    shutil.rmtree(datasets / "box-v0")
