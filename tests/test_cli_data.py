"""``lstdmu collect``, ``lstdmu info`` and ``lstdmu convert``."""

from __future__ import annotations

import json
import os
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.features import RBF, StateAction
from lstdmu.policies import GreedyPolicy, TabularPolicy
from lstdmu.policies.serialize import save_policy

runner = CliRunner()
GRID = "lstdmu/GridWorld-v0"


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


@pytest.mark.parametrize("as_json", [False, True])
def test_info_n_states_smaller_than_the_data_is_an_error(tmp_path, as_json):
    path = tmp_path / "grid.npz"
    n = 4
    lio.save(
        lstdmu.Transitions(
            observations=np.array([0, 1, 20, 3]),
            actions=np.zeros(n, dtype=np.int64),
            next_observations=np.array([1, 20, 3, 4]),
            terminations=np.zeros(n, dtype=bool),
            truncations=np.zeros(n, dtype=bool),
        ),
        path,
    )
    r = run("info", str(path), "--n-states", "2", *(["--json"] if as_json else []))
    assert r.exit_code == 2, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --n-states"), r.output
    assert "got 2: the largest state seen is 20" in r.output
    assert run("info", str(path), "--n-states", "21").exit_code == 0  # 0 .. 20: every state
    assert "error" in run("info", str(path), "--n-states", "20").output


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


# ------------------------------------------------------------ bad invocations
def _fixtures(tmp_path: Path) -> dict[str, str]:
    """Files the bad invocations point at, made once per test."""
    good = tmp_path / "good.npz"
    lio.save(lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=2, seed=0), good)
    grid_policy = save_policy(TabularPolicy(np.full(25, 2), n_actions=4), tmp_path / "gridpol")
    cart = StateAction(RBF(np.zeros((3, 4))), 2)
    cart_policy = save_policy(GreedyPolicy(np.ones(cart.n_features), cart), tmp_path / "cartpol")
    pend = StateAction(RBF(np.zeros((3, 2))), 2)  # CartPole's 2 actions, 2-d observations
    pend_policy = save_policy(GreedyPolicy(np.ones(pend.n_features), pend), tmp_path / "pendpol")
    (tmp_path / "notjson.json").write_text("{not json")
    (tmp_path / "bad.npz").write_text("not a zip")
    (tmp_path / "folder.npz").mkdir()
    (tmp_path / "folder.parquet").mkdir()
    (tmp_path / "afile").write_text("x")
    (tmp_path / "readonly").mkdir()
    os.mkfifo(tmp_path / "fifo.npz")
    flipped = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("observations.npy")
    at = info.header_offset
    n_name, n_extra = struct.unpack("<HH", flipped[at + 26 : at + 30])
    flipped[at + 30 + n_name + n_extra + info.file_size - 1] ^= 0x10  # in its data
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    n = 3
    np.savez(
        tmp_path / "u64.npz",
        observations=np.arange(n),
        actions=np.array([0, 2**64 - 1, 1], dtype=np.uint64),
        next_observations=np.arange(n) + 1,
        terminations=np.zeros(n, dtype=bool),
        truncations=np.zeros(n, dtype=bool),
    )
    return {
        "d": str(tmp_path),
        "good": str(good),
        "gridpol": str(grid_policy),
        "cartpol": str(cart_policy),
        "pendpol": str(pend_policy),
    }


# (name, argv with {placeholders}, a phrase the one error line must contain)
CART = ["collect", "CartPole-v1"]
OUT = ["--out", "{d}/x.npz"]
BAD = [
    ("collect out is a folder", [*CART, "--out", "{d}/folder.npz"], "folder"),
    ("collect out of unknown extension", [*CART, "--out", "{d}/x.csv"], ".csv"),
    ("collect out read-only", [*CART, "--out", "{d}/readonly/x.npz"], "not writable"),
    ("collect out under a file", [*CART, "--out", "{d}/afile/sub/x.npz"], "afile"),
    ("collect out folder itself", [*CART, "--out", "{d}"], "extension"),
    ("collect num-envs 0", [*CART, "--num-envs", "0", *OUT], "--num-envs"),
    ("collect num-envs negative", [*CART, "--num-envs", "-3", *OUT], "--num-envs"),
    ("collect unknown env", ["collect", "NoSuchEnv-v0", *OUT], "NoSuchEnv"),
    ("collect unknown env in a namespace", ["collect", "lstdmu/NoSuch-v0", *OUT], "NoSuch"),
    ("collect negative seed", [*CART, "--seed", "-1", *OUT], "--seed"),
    ("collect episodes 0", [*CART, "--episodes", "0", *OUT], "--episodes"),
    ("collect transitions negative", [*CART, "--transitions", "-5", *OUT], "--transitions"),
    ("collect both counts", [*CART, "--episodes", "2", "--transitions", "9", *OUT], "both"),
    ("collect continuous actions", ["collect", "Pendulum-v1", *OUT], "Discrete"),
    ("collect grid policy on CartPole", [*CART, "--policy", "{d}/gridpol.json", *OUT], "actions"),
    (
        "collect CartPole policy on the grid",
        ["collect", GRID, "--policy", "{d}/cartpol.json", *OUT],
        "actions",
    ),
    ("collect 2-d policy on CartPole", [*CART, "--policy", "{d}/pendpol.json", *OUT], "observ"),
    (
        "collect 2-d policy on vector CartPole",
        [*CART, "--num-envs", "2", "--policy", "{d}/pendpol.json", *OUT],
        "observations",
    ),
    ("collect missing policy", [*CART, "--policy", "{d}/missing.json", *OUT], "missing.json"),
    ("collect policy not JSON", [*CART, "--policy", "{d}/notjson.json", *OUT], "JSON"),
    ("collect policy is a folder", [*CART, "--policy", "{d}/folder.npz", *OUT], "folder"),
    ("collect bad vectorization", [*CART, "--vectorization", "bogus", *OUT], "bogus"),
    ("info missing file", ["info", "{d}/missing.parquet"], "missing.parquet"),
    ("info not a zip", ["info", "{d}/bad.npz"], "expected an .npz archive"),
    ("info a folder", ["info", "{d}/folder.npz"], "folder"),
    ("info a FIFO", ["info", "{d}/fifo.npz"], "FIFO"),
    ("info a flipped bit", ["info", "{d}/flipped.npz"], "corrupted"),
    ("info uint64 actions", ["info", "{d}/u64.npz"], "2**63"),
    ("info chunk size 0", ["info", "{good}", "--chunk-size", "0"], "--chunk-size"),
    ("info n-states 0", ["info", "{good}", "--n-states", "0"], "--n-states"),
    ("info states beyond n-states", ["info", "{good}", "--n-states", "2"], "largest state seen is"),
    ("convert missing source", ["convert", "{d}/missing.npz", "{d}/y.parquet"], "missing.npz"),
    ("convert FIFO source", ["convert", "{d}/fifo.npz", "{d}/y.parquet"], "FIFO"),
    ("convert to csv", ["convert", "{good}", "{d}/y.csv"], ".csv"),
    ("convert to a folder", ["convert", "{good}", "{d}/folder.parquet"], "folder"),
    ("convert under a file", ["convert", "{good}", "{d}/afile/y.parquet"], "afile"),
    ("convert read-only", ["convert", "{good}", "{d}/readonly/y.parquet"], "not writable"),
    ("convert chunk size 0", ["convert", "{good}", "{d}/y.pq", "--chunk-size", "0"], "--chunk"),
    ("convert corrupted source", ["convert", "{d}/flipped.npz", "{d}/y.npz"], "corrupted"),
    ("clean missing folder", ["clean", "{d}/nowhere"], "nowhere"),
    ("clean a file", ["clean", "{d}/afile"], "afile"),
    ("clean read-only", ["clean", "{d}/readonly"], "not writable"),
]


@pytest.mark.parametrize(("name", "argv", "phrase"), BAD, ids=[b[0] for b in BAD])
def test_bad_invocations_are_one_error_line(tmp_path, monkeypatch, name, argv, phrase):
    paths = _fixtures(tmp_path)
    readonly = str(tmp_path / "readonly")
    real_access = os.access
    # Tests run as root, for whom every folder is writable: the check is simulated.
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if str(p) == readonly else real_access(p, mode)
    )
    r = run(*[a.format(**paths) for a in argv])
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert isinstance(r.exception, SystemExit), r.exception  # not an uncaught exception
    assert "Traceback" not in r.output
    assert phrase in r.output, r.output
    if "Usage:" not in r.output:  # typer's own usage errors have their own frame
        lines = [line for line in r.output.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert not (tmp_path / "x.npz").exists()  # no work done


def test_out_is_checked_before_collecting(tmp_path, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("collected before checking --out")

    monkeypatch.setattr(lstdmu, "collect", never)
    r = run("collect", "CartPole-v1", "--out", str(tmp_path / "f" / "x.csv"))
    assert r.exit_code == 2 and ".csv" in r.output


@pytest.mark.parametrize("num_envs", [1, 3])
@pytest.mark.parametrize("unit", ["episodes", "transitions"])
def test_progress_counts_what_collect_records(num_envs, unit):
    import gymnasium as gym

    from lstdmu.cli.data import _progress_env

    env = gym.make_vec(GRID, num_envs=num_envs) if num_envs > 1 else gym.make(GRID)
    done = []
    counted = _progress_env(env, done.append, unit == "episodes")
    kwargs = {"n_episodes": 7} if unit == "episodes" else {"n_transitions": 150}
    data = lstdmu.collect(counted, "random", seed=4, **kwargs)
    env.close()
    if unit == "episodes":
        assert data.n_episodes == 7 and sum(done) >= 7  # idle sub-environments may end more
        assert data.truncations.sum() + data.terminations.sum() == 7
    else:
        assert len(data) == 150 and sum(done) >= 150
        if num_envs == 1:
            assert sum(done) == 150
    plain = lstdmu.collect(gym.make(GRID), "random", seed=4, **kwargs) if num_envs == 1 else None
    if plain is not None:  # the wrapper changes nothing of what is recorded
        np.testing.assert_array_equal(plain.observations, data.observations)


def test_collect_shows_a_progress_bar(tmp_path, monkeypatch):
    from lstdmu.cli import _common

    monkeypatch.setattr(_common.console, "_force_terminal", True)
    r = run(
        "collect", GRID, "--transitions", "300", "--out", str(tmp_path / "p.npz"),
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "collecting lstdmu/GridWorld-v0" in r.output and "300/300" in r.output


def test_clean_removes_stale_temporary_files(tmp_path):
    t = lstdmu.collect(GRID, "random", n_episodes=2, seed=0)
    sub = tmp_path / "a" / "b"
    lio.save(t, sub / "d.npz")
    stale = [sub / ".d.npz.0123456789abcdef.tmp", tmp_path / ".other.json.fedcba9876543210.tmp"]
    for p in stale:
        p.write_bytes(b"partial")
    keep = tmp_path / ".not-ours.tmp"
    keep.write_bytes(b"x")
    r = run("clean", str(tmp_path), "--dry-run")
    assert r.exit_code == 0, r.output
    assert all(p.exists() for p in stale) and "2 temporary file(s) would remove" in r.output
    r = run("clean", str(tmp_path))
    assert r.exit_code == 0, r.output
    assert not any(p.exists() for p in stale) and keep.exists()
    for p in stale:
        assert f"removed {p}" in r.output
    assert len(lio.load(sub / "d.npz")) == len(t)


def test_errors_are_reported_not_raised(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    r = run("info", str(bad))
    assert r.exit_code == 2 and "expected an .npz archive" in r.output
    r = run("collect", "NoSuchEnv-v0", "--out", str(tmp_path / "x.npz"))
    assert r.exit_code == 2 and "NoSuchEnv" in r.output
