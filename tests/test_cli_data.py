"""``lstdmu collect``, ``lstdmu info`` and ``lstdmu convert``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.policies import TabularPolicy
from lstdmu.serialize import save_policy

runner = CliRunner()


def run(*args: str):
    result = runner.invoke(app, list(args))
    return result


def test_collect_random_then_info(tmp_path):
    out = tmp_path / "grid.parquet"
    r = run("collect", "lstdmu/GridWorld-v0", "--episodes", "12", "--seed", "3", "--out", str(out))
    assert r.exit_code == 0, r.output
    t = lio.load(out)
    assert t.n_episodes == 12
    same = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=12, seed=3)
    np.testing.assert_array_equal(t.observations, same.observations)  # seeded: reproducible
    r = run("info", str(out), "--json")
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)
    assert summary["n_transitions"] == len(t) and summary["n_episodes"] == 12
    assert sum(summary["action_counts"]) == len(t)
    assert summary["terminated"] == int(t.terminations.sum())
    assert summary["truncated"] == int(t.truncations.sum())
    assert summary["states"]["distinct"] == len(np.union1d(t.observations, t.next_observations))
    r = run("info", str(out), "--n-states", "25")
    assert r.exit_code == 0, r.output
    for needle in ("transitions", "episodes", "episode length", "state coverage", "of 25"):
        assert needle in r.output


def test_collect_with_a_saved_policy_and_vector_envs(tmp_path):
    policy = TabularPolicy(np.full(25, 2), n_actions=4)  # always east
    save_policy(policy, tmp_path / "east")
    out = tmp_path / "east.npz"
    r = run(
        "collect", "lstdmu/GridWorld-v0", "--policy", str(tmp_path / "east.json"),
        "--transitions", "90", "--num-envs", "3", "--out", str(out),
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    t = lio.load(out)
    assert len(t) == 90 and np.all(t.actions == 2)


def test_info_on_float_observations_chunked(tmp_path):
    t = lstdmu.collect("CartPole-v1", "random", n_episodes=8, seed=0)
    path = lio.save(t, tmp_path / "c.npz")
    r = run("info", str(path), "--chunk-size", "7", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["n_episodes"] == 8 and s["terminated"] == 8 and s["cut"] == 0
    np.testing.assert_allclose(s["obs_min"], np.minimum(t.observations, t.next_observations).min(0))
    lengths = np.diff(np.append(np.flatnonzero(t.episode_starts), len(t)))
    assert s["episode_lengths"] == {
        "min": int(lengths.min()),
        "mean": pytest.approx(float(lengths.mean())),
        "max": int(lengths.max()),
    }
    r = run("info", str(path))
    assert r.exit_code == 0 and "obs range" in r.output


def test_convert_between_formats(tmp_path):
    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_episodes=5, seed=1)
    lio.save(t, tmp_path / "a.npz")
    assert run("convert", str(tmp_path / "a.npz"), str(tmp_path / "b.parquet")).exit_code == 0
    assert run("convert", str(tmp_path / "b.parquet"), str(tmp_path / "c.npz")).exit_code == 0
    np.testing.assert_array_equal(lio.load(tmp_path / "c.npz").observations, t.observations)


def test_errors_are_reported_not_raised(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    r = run("info", str(bad))
    assert r.exit_code == 1 and "expected an .npz archive" in r.output
    r = run("collect", "NoSuchEnv-v0", "--out", str(tmp_path / "x.npz"))
    assert r.exit_code == 2 and "NoSuchEnv" in r.output
    r = run("collect", "Pendulum-v1", "--episodes", "1", "--out", str(tmp_path / "x.npz"))
    assert r.exit_code == 1 and "Discrete action space" in r.output
    r = run("collect", "CartPole-v1", "--out", str(tmp_path / "x.csv"))
    assert r.exit_code == 1 and ".csv" in r.output
    r = run("info", str(tmp_path / "missing.parquet"))
    assert r.exit_code == 1
