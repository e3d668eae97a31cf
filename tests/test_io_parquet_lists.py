"""Parquet files with one observation per row as a list column, as pyarrow and pandas write
them: read as the ``obs_0 .. obs_k`` form, whole or in chunks; ragged, null and nested lists
refused by column and row; the decompression caps still apply."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lstdmu
from lstdmu import DataError, Transitions
from lstdmu import io as lio
from lstdmu.data import concatenate
from tests.helpers import assert_same_transitions


def transitions(n: int, shape: tuple[int, ...], dtype=np.float64, seed: int = 0) -> Transitions:
    rng = np.random.default_rng(seed)
    if dtype == np.int64:
        obs = rng.integers(-5, 5, size=(n + 1, *shape))
    else:
        obs = rng.normal(size=(n + 1, *shape)).astype(dtype)
    ends = rng.random(n) < 0.2
    cut = ~ends & (rng.random(n) < 0.1)
    starts = np.concatenate([[True], (ends | cut)[:-1]])
    return Transitions(
        observations=obs[:-1],
        actions=rng.integers(0, 3, n),
        next_observations=obs[1:],
        terminations=ends,
        truncations=cut,
        episode_starts=starts,
        rewards=rng.normal(size=n),
        weights=rng.uniform(0.5, 2.0, n),
    )


def list_column(x: np.ndarray, kind: str) -> pa.Array:
    flat = x.reshape(len(x), -1)
    if kind == "fixed":
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])
    if kind == "large":
        return pa.array(list(flat), type=pa.large_list(pa.from_numpy_dtype(x.dtype)))
    return pa.array(list(flat))  # list<item: ...>, as pa.table({"obs": list(obs)}) makes


def list_table(t: Transitions, kind: str = "list", starts: bool = False) -> pa.Table:
    """What a user writes from pyarrow: obs / next_obs as lists, no lstdmu metadata."""
    cols = {
        "obs": list_column(t.observations, kind),
        "action": pa.array(t.actions),
        "next_obs": list_column(t.next_observations, kind),
        "terminated": pa.array(t.terminations),
        "truncated": pa.array(t.truncations),
        "reward": pa.array(t.rewards),
        "weight": pa.array(t.weights),
    }
    if starts:
        cols["episode_start"] = pa.array(t.episode_starts)
    table = pa.table(cols)
    if len(t.obs_shape) > 1:
        table = table.replace_schema_metadata(
            {b"lstdmu.obs_shape": json.dumps(list(t.obs_shape)).encode()}
        )
    return table


@pytest.fixture(scope="module")
def pendulum() -> Transitions:
    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=97, seed=4)
    return t.replace(weights=np.random.default_rng(0).uniform(0.5, 2.0, len(t)))


def test_obs_i_form_as_reference(tmp_path, pendulum):
    """The reference of the tests below: the ``obs_i`` form reads back ``pendulum``."""
    assert_same_transitions(lio.load(lio.save(pendulum, tmp_path / "ref.parquet")), pendulum)


@pytest.mark.parametrize("kind", ["list", "fixed", "large"])
def test_pyarrow_list_columns_load_as_the_obs_i_form(tmp_path, pendulum, kind):
    path = tmp_path / f"{kind}.parquet"
    pq.write_table(list_table(pendulum, kind), path)
    ref = lio.load(lio.save(pendulum, tmp_path / "ref.parquet"))
    t = lio.load(path, obs_shape=(2,))
    assert_same_transitions(t, ref)
    for chunk in (1, 10, 96, 500):
        assert_same_transitions(concatenate(lio.read_chunks(path, chunk)), ref)


@pytest.mark.parametrize("fixed", [False, True])
def test_pandas_list_columns_load_as_the_obs_i_form(tmp_path, pendulum, fixed):
    pd = pytest.importorskip("pandas")
    t = pendulum
    obs, nxt = list(t.observations), list(t.next_observations)
    if fixed:
        dtype = pd.ArrowDtype(pa.list_(pa.float64(), 2))
        obs, nxt = pd.Series(obs, dtype=dtype), pd.Series(nxt, dtype=dtype)
    frame = pd.DataFrame(
        {
            "obs": obs,
            "action": t.actions,
            "next_obs": nxt,
            "terminated": t.terminations,
            "truncated": t.truncations,
            "reward": t.rewards,
            "weight": t.weights,
        }
    )
    path = tmp_path / "pandas.parquet"
    frame.to_parquet(path)
    want = "fixed_size_list<element: double>[2]" if fixed else "list<element: double>"
    assert str(pq.read_schema(path).field("obs").type) == want  # what pandas writes
    ref = lio.load(lio.save(t, tmp_path / "ref.parquet"))
    assert_same_transitions(lio.load(path), ref)
    assert_same_transitions(concatenate(lio.read_chunks(path, 13)), ref)


def test_multi_dimensional_observations_take_the_recorded_shape(tmp_path):
    t = transitions(11, (2, 3), np.float32)
    path = tmp_path / "img.parquet"
    pq.write_table(list_table(t, starts=True), path)
    assert_same_transitions(lio.load(path), t)
    table = list_table(t).replace_schema_metadata({b"lstdmu.obs_shape": b"[4, 2]"})
    pq.write_table(table, path)
    with pytest.raises(DataError, match=r"obs'.*expected a list of 8 numbers.*of shape \(4, 2\)"):
        lio.load(path)


def write(path, **columns) -> None:
    base = {"action": np.zeros(4, dtype=np.int64), "terminated": np.zeros(4, dtype=bool)}
    pq.write_table(pa.table({**columns, **base}), path)


OK = [[0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [3.0, 4.0]]


@pytest.mark.parametrize(
    ("obs", "next_obs", "words"),
    [
        (
            [[0.0, 1.0], [1.0, 2.0], [2.0], [3.0, 4.0]],
            OK,
            r"column 'obs': expected a list of 2 numbers in every row \(as in row 0 of 'obs'\), "
            r"got 1 at row 2",
        ),
        (
            OK,
            [[0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [3.0, 4.0, 5.0]],
            r"column 'next_obs': expected a list of 2 numbers in every row \(as in row 0 of "
            r"'obs'\), got 3 at row 3",
        ),
        (
            [[0.0, 1.0], [1.0, 2.0], [2.0, None], [3.0, 4.0]],
            OK,
            r"column 'obs': expected a number at every place of every list, got a null in the "
            r"list at row 2",
        ),
        (
            OK,
            [[0.0, 1.0], None, [2.0, 3.0], [3.0, 4.0]],
            r"column 'next_obs': expected a value in every row, got null at row 1",
        ),
        (
            [[], [1.0], [2.0], [3.0]],
            [[1.0], [2.0], [3.0], [4.0]],
            r"column 'obs': expected a list of at least one number per row, got an empty list "
            r"at row 0",
        ),
        (
            [[[0.0], [1.0]], [[1.0], [2.0]], [[2.0], [3.0]], [[3.0], [4.0]]],
            [[[0.0], [1.0]], [[1.0], [2.0]], [[2.0], [3.0]], [[3.0], [4.0]]],
            r"column 'obs': expected one flat list of numbers per row .*lstdmu\.obs_shape\), "
            r"got nested lists \(list<\w+: list<\w+: double>>\) from row 0",
        ),
        (
            [["a"], ["b"], ["c"], ["d"]],
            [["a"], ["b"], ["c"], ["d"]],
            r"column 'obs': expected lists of integers or floats, got list<\w+: string>",
        ),
        (
            OK,
            [1, 2, 3, 4],
            r"column 'next_obs': expected the type of 'obs' \(list<\w+: double>\) for every "
            r"observation column, got int64",
        ),
        (
            OK,
            [[1, 2], [2, 3], [3, 4], [4, 5]],
            r"column 'next_obs': expected the type of 'obs' \(list<\w+: double>\) for every "
            r"observation column, got list<\w+: int64>",
        ),
    ],
    ids=[
        "ragged",
        "ragged next",
        "null inside",
        "null row",
        "empty",
        "nested",
        "strings",
        "list and int",
        "two types",
    ],  # fmt: skip
)
@pytest.mark.parametrize("how", ["load", "chunks"])
def test_bad_list_columns_are_refused_naming_column_and_row(tmp_path, obs, next_obs, words, how):
    path = tmp_path / "bad.parquet"
    write(path, obs=pa.array(obs), next_obs=pa.array(next_obs))
    with pytest.raises(DataError, match=r"bad\.parquet: " + words):
        if how == "load":
            lio.load(path)
        else:
            list(lio.read_chunks(path, 1))


def test_a_ragged_row_in_a_later_row_group_is_refused_when_streamed(tmp_path):
    t = transitions(40, (3,))
    table = list_table(t)
    bad = t.next_observations.tolist()
    bad[33] = bad[33][:2]
    table = table.set_column(table.schema.get_field_index("next_obs"), "next_obs", pa.array(bad))
    path = tmp_path / "late.parquet"
    pq.write_table(table, path, row_group_size=10)
    reader = lio.read_chunks(path, 10)  # the layout is fine: the rows are checked as read
    chunks = iter(reader)
    for _ in range(3):
        next(chunks)
    with pytest.raises(DataError, match=r"'next_obs'.*3 numbers.*as in row 0 of 'obs'.*row 33"):
        next(chunks)


def test_the_decompression_caps_apply_to_list_columns(tmp_path, monkeypatch):
    k, rows = 2**17, 40  # 2 x 40 x 128 Ki doubles = 80 MiB of zeros: a few kB of zstd
    zeros = pa.FixedSizeListArray.from_arrays(pa.array(np.zeros(rows * k)), k)
    path = tmp_path / "bomb.parquet"
    table = pa.table({"obs": zeros, "next_obs": zeros, "action": np.zeros(rows, dtype=np.int64)})
    pq.write_table(table, path, compression="zstd")
    assert path.stat().st_size < 2**20
    for read in (lio.load, lambda p: lio.read_chunks(p, 1)):
        with pytest.raises(DataError, match=r"bomb\.parquet: expected at most \d+ bytes once"):
            read(path)
    # variable-length lists: bounded by the row groups' sizes, whatever the rows' lengths
    small = tmp_path / "lists.parquet"
    pq.write_table(list_table(transitions(200, (50,))), small)
    assert lio.load(small).obs_shape == (50,)
    monkeypatch.setenv("LSTDMU_MAX_DECOMPRESSED_BYTES", str(100_000))
    with pytest.raises(
        DataError, match=r"lists\.parquet: .*LSTDMU_MAX_DECOMPRESSED_BYTES = 100000"
    ):
        lio.load(small)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(1, 30),
    shape=st.sampled_from([(1,), (3,), (2, 2), (1, 3, 2)]),
    dtype=st.sampled_from([np.float64, np.float32, np.int64]),
    kind=st.sampled_from(["list", "fixed", "large"]),
    chunk=st.integers(1, 31),
    seed=st.integers(0, 2**16),
)
def test_list_columns_round_trip_over_shapes(tmp_path, n, shape, dtype, kind, chunk, seed):
    t = transitions(n, shape, dtype, seed)
    path = tmp_path / "rt.parquet"
    pq.write_table(list_table(t, kind, starts=True), path, row_group_size=7)
    assert_same_transitions(lio.load(path, obs_shape=shape), t)
    assert_same_transitions(concatenate(lio.read_chunks(path, chunk)), t)
