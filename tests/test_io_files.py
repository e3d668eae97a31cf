"""lstdmu.io files: .npz / Parquet round trips, chunked reading, robustness, atomic writes."""

from __future__ import annotations

import re
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings

import lstdmu
from lstdmu import DataError, Transitions
from lstdmu import io as lio
from lstdmu.data import FIELDS
from lstdmu.experiments import pendulum_features
from lstdmu.features import StateAction, Tabular
from tests.helpers import assert_same_transitions
from tests.test_data import GOOD, NAN_OBS, N, make, transitions


@pytest.fixture(scope="module")
def grid_data() -> Transitions:
    return lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=157, seed=3)


@pytest.fixture(scope="module")
def pendulum_data() -> Transitions:
    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=211, seed=4)
    w = np.random.default_rng(0).uniform(0.5, 2.0, len(t))
    return t.replace(weights=w)


def image_like() -> Transitions:
    rng = np.random.default_rng(1)
    obs = rng.random((12, 2, 3)).astype(np.float32)
    return Transitions(
        observations=obs,
        actions=rng.integers(0, 2, 12),
        next_observations=np.roll(obs, -1, axis=0),
        terminations=np.eye(12, dtype=bool)[5],
        truncations=np.zeros(12, dtype=bool),
    )


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("ext", ["npz", "parquet", "pq"])
@pytest.mark.parametrize("which", ["grid", "pendulum", "image"])
def test_round_trip_is_exact(tmp_path, ext, which, grid_data, pendulum_data):
    t = {"grid": grid_data, "pendulum": pendulum_data, "image": image_like()}[which]
    path = tmp_path / f"data.{ext}"
    lio.save(t, path)
    assert_same_transitions(lio.load(path), t)


@pytest.mark.parametrize("ext", ["npz", "parquet"])
@pytest.mark.parametrize("chunk", [1, 7, 50, 10_000])
def test_chunks_rebuild_the_file_and_restart_at_each_iter(tmp_path, ext, chunk, pendulum_data):
    path = tmp_path / f"d.{ext}"
    lio.save(pendulum_data, path)
    reader = lio.read_chunks(path, chunk)
    assert reader.n_transitions == len(pendulum_data)
    first = list(reader)
    second = list(reader)  # re-iterable: starts again from the first row
    assert [len(c) for c in first] == [len(c) for c in second]
    assert all(len(c) <= chunk for c in first)
    assert_same_transitions(lstdmu.concatenate(first), pendulum_data)
    assert_same_transitions(lstdmu.concatenate(second), pendulum_data)


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_episode_starts_survive_chunk_boundaries_without_a_starts_field(tmp_path, ext):
    # Episodes of lengths 3, 4, 5; no episode_starts stored: they come from the ends.
    n = 12
    ends = np.zeros(n, dtype=bool)
    ends[[2, 6, 11]] = True
    obs = np.arange(n, dtype=np.float64)[:, None]
    t = Transitions(
        observations=obs,
        actions=np.zeros(n, dtype=np.int64),
        next_observations=obs + 1,
        terminations=ends,
        truncations=np.zeros(n, dtype=bool),
    )
    path = tmp_path / f"d.{ext}"
    if ext == "npz":
        np.savez(
            path,
            observations=obs,
            actions=t.actions,
            next_observations=obs + 1,
            terminations=ends,
            truncations=t.truncations,
        )
    else:
        table = lio.parquet._parquet_table(t).drop_columns(["episode_start"])
        pq.write_table(table, path)
    for chunk in (1, 2, 3, 5):
        starts = np.concatenate([c.episode_starts for c in lio.read_chunks(path, chunk)])
        np.testing.assert_array_equal(starts, t.episode_starts)
        assert starts.sum() == 3


def test_parquet_episode_id_column_gives_the_starts(tmp_path):
    n = 9
    table = pa.table(
        {
            "obs_0": np.arange(n, dtype=np.float64),
            "next_obs_0": np.arange(n, dtype=np.float64) + 1,
            "action": np.zeros(n, dtype=np.int32),
            "terminated": np.zeros(n, dtype=bool),
            "truncated": np.zeros(n, dtype=bool),
            "episode_id": np.array([7, 7, 7, 2, 2, 9, 9, 9, 9]),
            "unrelated": ["x"] * n,  # other columns are ignored
        }
    )
    pq.write_table(table, tmp_path / "e.parquet")
    for chunk in (1, 2, 4, 100):
        c = lstdmu.concatenate(lio.read_chunks(tmp_path / "e.parquet", chunk))
        np.testing.assert_array_equal(np.flatnonzero(c.episode_starts), [0, 3, 5])


def test_parquet_schema_is_flat_columns(tmp_path, pendulum_data, grid_data):
    lio.save(pendulum_data, tmp_path / "p.parquet")
    names = pq.read_schema(tmp_path / "p.parquet").names
    assert names == [
        "obs_0",
        "obs_1",
        "next_obs_0",
        "next_obs_1",
        "action",
        "terminated",
        "truncated",
        "episode_start",
        "reward",
        "weight",
    ]
    lio.save(grid_data.replace(rewards=None), tmp_path / "g.parquet")
    assert pq.read_schema(tmp_path / "g.parquet").names[:3] == ["obs", "next_obs", "action"]


def test_uncompressed_npz_chunks_are_memory_mapped(tmp_path, pendulum_data, monkeypatch):
    path = lio.save(pendulum_data, tmp_path / "d.npz")
    calls = []
    real = np.memmap

    def spy(*args, **kwargs):
        calls.append(kwargs.get("offset"))
        return real(*args, **kwargs)

    monkeypatch.setattr(np, "memmap", spy)
    list(lio.read_chunks(path, 50))
    assert len(calls) == len(zipfile.ZipFile(path).namelist()) == 8  # one map per stored field
    assert all(isinstance(o, int) and o > 0 for o in calls)


def test_compressed_npz_is_streamed_in_order(tmp_path, pendulum_data):
    t = pendulum_data
    arrays = {f: getattr(t, f) for f in FIELDS}
    np.savez_compressed(tmp_path / "c.npz", **arrays)
    assert_same_transitions(lstdmu.concatenate(lio.read_chunks(tmp_path / "c.npz", 13)), t)
    assert_same_transitions(lio.load(tmp_path / "c.npz"), t)


def test_save_parquet_streams_an_iterable_of_chunks(tmp_path, pendulum_data):
    lio.save(lio.read_chunks(lio.save(pendulum_data, tmp_path / "a.npz"), 17), tmp_path / "b.pq")
    assert_same_transitions(lio.load(tmp_path / "b.pq"), pendulum_data)
    assert pq.ParquetFile(tmp_path / "b.pq").metadata.num_row_groups == 13  # one per chunk
    lio.save(pendulum_data, tmp_path / "c.pq", row_group_size=50)
    assert pq.ParquetFile(tmp_path / "c.pq").metadata.num_row_groups == 5
    with pytest.raises(DataError, match="expected no options for an .npz file"):
        lio.save(pendulum_data, tmp_path / "c.npz", row_group_size=50)


def test_estimators_stream_over_a_file(tmp_path, pendulum_data):
    path = lio.save(pendulum_data, tmp_path / "d.parquet")
    phi = pendulum_features()[0]
    whole = lstdmu.lstd_mu(pendulum_data, phi, phi, gamma=0.9)
    streamed = lstdmu.lstd_mu(lio.read_chunks(path, 20), phi, phi, gamma=0.9)
    np.testing.assert_allclose(streamed.weights, whole.weights, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(streamed.at_start(), whole.at_start(), rtol=1e-10)
    # LSPI reads a re-iterable source once per iteration.
    psi = StateAction(phi, 3)
    reward = lambda s: -(np.abs(s[:, 0]) > np.pi / 2).astype(float)  # noqa: E731
    a = lstdmu.lspi(pendulum_data, reward, psi, gamma=0.9, max_iter=4)
    b = lstdmu.lspi(lio.read_chunks(path, 33), reward, psi, gamma=0.9, max_iter=4)
    np.testing.assert_allclose(b.weights, a.weights, rtol=1e-8, atol=1e-10)


# ------------------------------------------------------------------- robustness
def write_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def base_arrays(n: int = 6) -> dict[str, np.ndarray]:
    obs = np.arange(2 * n, dtype=np.float64).reshape(n, 2)
    return {
        "observations": obs,
        "actions": np.arange(n) % 3,
        "next_observations": obs + 1,
        "terminations": np.zeros(n, dtype=bool),
        "truncations": np.zeros(n, dtype=bool),
    }


def write_parquet(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    cols = {
        "obs_0": arrays["observations"][:, 0],
        "obs_1": arrays["observations"][:, 1],
        "next_obs_0": arrays["next_observations"][:, 0],
        "next_obs_1": arrays["next_observations"][:, 1],
    }
    names = {"actions": "action", "terminations": "terminated", "truncations": "truncated"}
    cols.update({names[k]: v for k, v in arrays.items() if k in names})
    pq.write_table(pa.table(cols), path)
    return path


def check_error(exc: pytest.ExceptionInfo, *needles: str) -> None:
    msg = str(exc.value)
    for needle in needles:
        assert needle in msg, (needle, msg)


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_missing_field(tmp_path, ext):
    arrays = base_arrays()
    del arrays["actions"]
    path = tmp_path / f"m.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    with pytest.raises(DataError) as exc:
        lio.load(path)
    check_error(exc, str(path), "action", "expected", "found")


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_wrong_dtype(tmp_path, ext):
    arrays = base_arrays()
    arrays["actions"] = arrays["actions"].astype(np.float64) + 0.5
    path = tmp_path / f"d.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    with pytest.raises(DataError) as exc:
        lio.load(path)
    check_error(exc, str(path), "action", "expected", "integer")
    assert "float64" in str(exc.value) or "double" in str(exc.value)


def test_wrong_dtype_of_terminal_flags_and_observations(tmp_path):
    arrays = base_arrays()
    arrays["terminations"] = np.full(6, 0.5)
    with pytest.raises(DataError) as exc:
        lio.load(write_npz(tmp_path / "t.npz", **arrays))
    check_error(exc, "t.npz", "terminations", "expected booleans", "float64")
    table = pa.table(
        {"obs": ["a", "b"], "next_obs": ["b", "c"], "action": [0, 1], "terminated": [0, 1]}
    )
    pq.write_table(table, tmp_path / "s.parquet")
    with pytest.raises(DataError) as exc:
        lio.load(tmp_path / "s.parquet")
    check_error(exc, "s.parquet", "column 'obs'", "expected integers or floats", "string")


def test_arrays_of_different_lengths(tmp_path):
    arrays = base_arrays()
    arrays["terminations"] = arrays["terminations"][:-1]
    with pytest.raises(DataError) as exc:
        lio.load(write_npz(tmp_path / "l.npz", **arrays))
    check_error(exc, "l.npz", "terminations", "expected 6 rows", "got 5")


@pytest.mark.parametrize("ext", ["npz", "parquet"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values(tmp_path, ext, bad):
    arrays = base_arrays()
    arrays["next_observations"][4, 1] = bad
    path = tmp_path / f"n.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    with pytest.raises(DataError) as exc:
        lio.load(path)
    check_error(exc, str(path), "next_observations", "finite", "index 4")
    with pytest.raises(DataError) as exc:  # in chunks, the rows are named
        list(lio.read_chunks(path, 2))
    check_error(exc, str(path), "rows 4..5", "finite")


def test_parquet_nulls_are_rejected(tmp_path):
    table = pa.table(
        {"obs": [0, 1, None], "next_obs": [1, 2, 3], "action": [0, 1, 0], "terminated": [0, 0, 1]}
    )
    pq.write_table(table, tmp_path / "null.parquet")
    with pytest.raises(DataError) as exc:
        lio.load(tmp_path / "null.parquet")
    check_error(exc, "column 'obs'", "null at row 2")


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_actions_outside_the_action_space(tmp_path, ext):
    arrays = base_arrays()  # actions 0, 1, 2
    path = tmp_path / f"a.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    assert len(lio.load(path, n_actions=3)) == 6
    for kwargs in ({"n_actions": 2}, {"action_space": gym.spaces.Discrete(2)}):
        with pytest.raises(DataError) as exc:
            lio.load(path, **kwargs)
        check_error(exc, str(path), "actions", "expected actions in [0, 2)", "got 2")
        with pytest.raises(DataError):
            list(lio.read_chunks(path, 4, **kwargs))


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_observations_of_the_wrong_shape(tmp_path, ext):
    arrays = base_arrays()
    path = tmp_path / f"s.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    assert lio.load(path, obs_shape=(2,)).obs_shape == (2,)
    with pytest.raises(DataError) as exc:
        lio.load(path, obs_shape=(4,))
    check_error(exc, str(path), "observations", "expected shape (n, 4)", "(6, 2)")


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_empty_dataset(tmp_path, ext):
    arrays = {k: v[:0] for k, v in base_arrays().items()}
    path = tmp_path / f"e.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    with pytest.raises(DataError) as exc:
        lio.load(path)
    check_error(exc, str(path), "expected at least one transition", "empty")


def test_file_that_is_not_what_its_extension_says(tmp_path, pendulum_data):
    npz = lio.save(pendulum_data, tmp_path / "real.npz")
    parquet = lio.save(pendulum_data, tmp_path / "real.parquet")
    fake_npz, fake_pq = tmp_path / "fake.npz", tmp_path / "fake.parquet"
    fake_npz.write_bytes(parquet.read_bytes())
    fake_pq.write_bytes(npz.read_bytes())
    with pytest.raises(DataError) as exc:
        lio.load(fake_npz)
    check_error(exc, str(fake_npz), "expected an .npz archive")
    with pytest.raises(DataError) as exc:
        lio.load(fake_pq)
    check_error(exc, str(fake_pq), "expected a Parquet file")
    (tmp_path / "text.npz").write_text("observations,actions\n1,2\n")
    with pytest.raises(DataError):
        lio.read_chunks(tmp_path / "text.npz", 10)
    with pytest.raises(DataError) as exc:
        lio.load(tmp_path / "data.csv")
    check_error(exc, "expected a path ending in .npz, .parquet", ".csv")
    with pytest.raises(FileNotFoundError):
        lio.load(tmp_path / "missing.npz")


def test_npz_with_object_arrays_or_other_members_is_refused(tmp_path):
    arrays = base_arrays()
    with zipfile.ZipFile(tmp_path / "o.npz", "w") as zf:
        for k, v in arrays.items():
            with zf.open(f"{k}.npy", "w") as fh:
                np.lib.format.write_array(fh, v)
        with zf.open("rewards.npy", "w") as fh:
            np.lib.format.write_array(fh, np.array([None] * 6, dtype=object), allow_pickle=True)
    with pytest.raises(DataError) as exc:
        lio.load(tmp_path / "o.npz")
    check_error(exc, "rewards", "object", "pickle")
    arrays["notes"] = np.zeros(6)
    with pytest.raises(DataError) as exc:
        lio.load(write_npz(tmp_path / "u.npz", **arrays))
    check_error(exc, "expected only the fields", "notes")


def test_truncated_npz_is_refused_before_reading(tmp_path, pendulum_data):
    path = lio.save(pendulum_data, tmp_path / "t.npz")
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DataError):
        lio.read_chunks(path, 10)


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_no_terminal_information_warns_and_says_how_it_is_read(tmp_path, ext):
    arrays = base_arrays()
    del arrays["terminations"], arrays["truncations"]
    path = tmp_path / f"w.{ext}"
    write_npz(path, **arrays) if ext == "npz" else write_parquet(path, arrays)
    with pytest.warns(lio.NoTerminalInfoWarning, match="no transition terminates") as record:
        t = lio.load(path)
    assert record[0].filename == __file__  # the warning points at the caller's line
    assert not t.terminations.any() and not t.truncations.any()
    assert t.n_episodes == 1
    with warnings.catch_warnings():  # one missing flag alone is read as all False, silently
        warnings.simplefilter("error")
        arrays["terminations"] = np.eye(6, dtype=bool)[2]
        path2 = tmp_path / f"one.{ext}"
        write_npz(path2, **arrays) if ext == "npz" else write_parquet(path2, arrays)
        t = lio.load(path2)
    np.testing.assert_array_equal(np.flatnonzero(t.episode_starts), [0, 3])


# ----------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_interrupted_save_leaves_the_old_file(tmp_path, ext, monkeypatch, grid_data):
    old = grid_data[:40]
    path = tmp_path / f"d.{ext}"
    lio.save(old, path)
    before = path.read_bytes()

    class Boom(RuntimeError):
        pass

    if ext == "npz":
        real = np.savez

        def failing(file, **arrays):  # writes part of the archive, then fails
            real(file, observations=arrays["observations"])
            raise Boom("disk full")

        monkeypatch.setattr(np, "savez", failing)
    else:
        real = pq.ParquetWriter.write_table

        def failing(self, table, *args, **kwargs):
            real(self, table.slice(0, 3), *args, **kwargs)
            raise Boom("disk full")

        monkeypatch.setattr(pq.ParquetWriter, "write_table", failing)
    with pytest.raises(Boom):
        lio.save(grid_data, path)
    assert path.read_bytes() == before
    assert_same_transitions(lio.load(path), old)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left


def test_save_to_a_new_path_that_fails_leaves_nothing(tmp_path, monkeypatch, grid_data):
    def failing(self, table, *args, **kwargs):
        raise OSError("no space left on device")

    monkeypatch.setattr(pq.ParquetWriter, "write_table", failing)
    with pytest.raises(OSError):
        lio.save(grid_data, tmp_path / "new.parquet")
    assert list(tmp_path.iterdir()) == []


def test_tabular_features_accept_loaded_integer_states(tmp_path, grid_data):
    t = lio.load(lio.save(grid_data, tmp_path / "g.parquet"))
    mu = lstdmu.lstd_mu(t, Tabular(25), Tabular(25), gamma=0.9)
    ref = lstdmu.lstd_mu(grid_data, Tabular(25), Tabular(25), gamma=0.9)
    np.testing.assert_array_equal(mu.weights, ref.weights)


# ------------------------------------------- npz save/load (was Transitions.save/load)
@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(t=transitions())
def test_save_load_round_trip_exact(t, tmp_path):
    path = lio.save_npz(t, tmp_path / "d.npz")
    back = lio.load(path)
    assert_same_transitions(back, t)
    with np.load(path, allow_pickle=False) as npz:
        assert set(npz.files) == {k for k in FIELDS if getattr(t, k) is not None}


def test_save_suffix_and_atomic(tmp_path):
    t = make(4)
    assert lio.save_npz(t, tmp_path / "a").name == "a.npz"
    assert lio.save_npz(t, tmp_path / "b.data").name == "b.data.npz"
    assert lio.save_npz(t, tmp_path / "sub" / "c.npz").exists()
    assert not list(tmp_path.glob(".*.tmp"))
    assert_same_transitions(lio.load(tmp_path / "a.npz"), t)


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_load_rejects_object_arrays(tmp_path):
    good = {k: v for k, v in GOOD.items()}
    path = _write(
        tmp_path / "obj.npz",
        **{**good, "observations": np.array([[0.0], [1, 2]] * 2, dtype=object)},
    )
    with pytest.raises(DataError) as info:
        lio.load(path)
    assert "obj.npz" in str(info.value) and "plain numeric array" in str(info.value)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"drop": "actions"}, ["missing ['actions']", "expected the fields"]),
        ({"observations": NAN_OBS}, ["observations", "expected finite", "nan"]),
        ({"actions": np.zeros(N)}, ["actions", "expected an integer array", "float64"]),
        ({"extra_field": np.zeros(N)}, ["expected only the fields", "extra_field"]),
    ],
)
def test_load_rejects_bad_files_naming_the_file(tmp_path, change, words):
    arrays = dict(GOOD)
    if "drop" in change:
        del arrays[change["drop"]]
    else:
        arrays.update(change)
    path = _write(tmp_path / "bad_file.npz", **arrays)
    with pytest.raises(DataError) as info:
        lio.load(path)
    msg = str(info.value)
    assert "bad_file.npz" in msg
    for word in words:
        assert word in msg, (word, msg)


def test_load_rejects_a_non_npz_file(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(DataError, match=re.escape(str(path))):
        lio.load(path)


def test_npz_fields_of_other_libraries_are_read_by_their_common_names(tmp_path):
    """d3rlpy's / Gymnasium's names (obs, acts, next_obs, terminals, timeouts) load as
    lstdmu's fields; 'dones' (ended or cut?) and a field given twice are refused by name."""
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, size=(20, 2))
    a = rng.integers(0, 2, size=20)
    timeouts = np.zeros(20, dtype=bool)
    timeouts[-1] = True
    ends = np.zeros(20, dtype=bool)
    np.savez(tmp_path / "d3.npz", obs=s, acts=a, next_obs=s[::-1], terminals=ends,
             timeouts=timeouts)  # fmt: skip
    t = lio.load(tmp_path / "d3.npz")
    np.testing.assert_array_equal(t.observations, s)
    np.testing.assert_array_equal(t.next_observations, s[::-1])
    np.testing.assert_array_equal(t.actions, a)
    np.testing.assert_array_equal(t.truncations, timeouts)
    assert not t.terminations.any()
    np.savez(tmp_path / "dones.npz", obs=s, actions=a, next_obs=s, dones=timeouts)
    with pytest.raises(DataError, match="'dones' mixes .* rename it 'terminations'"):
        lio.load(tmp_path / "dones.npz")
    np.savez(tmp_path / "twice.npz", obs=s, observations=s, actions=a, next_obs=s)
    with pytest.raises(DataError, match="field 'observations': expected one member, got two"):
        lio.load(tmp_path / "twice.npz")
    np.savez(tmp_path / "odd.npz", observations=s, actions=a, next_observations=s, foo=a)
    with pytest.raises(DataError, match="common aliases .* got also 'foo': rename it"):
        lio.load(tmp_path / "odd.npz")
