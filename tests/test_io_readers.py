"""File formats are readers in the registry: a new one is one class, registered where it is
defined, and then loads, saves, streams and works from the CLI like the built-in ones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError, registry
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.io import Reader
from lstdmu.io.files import file_format, reader_for
from tests.helpers import assert_same_transitions

runner = CliRunner()


class CsvReader(Reader):
    """A toy format: one transition per line, ``obs_*, action, next_obs_*, terminated,
    truncated``, read in chunks (the whole file parsed each pass: it is a toy)."""

    suffixes = (".csv",)
    what = "a CSV file of transitions"

    def _rows(self) -> tuple[list[str], np.ndarray]:
        with open(self.path) as fh:
            header = fh.readline().strip().split(",")
            rows = np.loadtxt(fh, delimiter=",", ndmin=2)
        return header, rows

    def open(self, whole: bool) -> tuple[int, set[str]]:
        header, rows = self._rows()
        if "action" not in header:
            raise DataError(f"{self.source}: expected a column 'action', got {header}")
        return len(rows), {"terminations", "truncations"}

    def chunks(self, chunk_size):
        header, rows = self._rows()
        step = chunk_size or len(rows)
        obs = [i for i, h in enumerate(header) if h.startswith("obs_")]
        nxt = [i for i, h in enumerate(header) if h.startswith("next_obs_")]
        for lo in range(0, len(rows), step):
            part = rows[lo : lo + step]
            yield (
                lo,
                {
                    "observations": part[:, obs],
                    "actions": part[:, header.index("action")].astype(np.int64),
                    "next_observations": part[:, nxt],
                    "terminations": part[:, header.index("terminated")].astype(np.int64),
                    "truncations": part[:, header.index("truncated")].astype(np.int64),
                },
            )

    def save(self, data, **options):
        t = data if isinstance(data, lstdmu.Transitions) else lstdmu.data.concatenate(data)
        d = t.obs_shape[0]
        header = [f"obs_{j}" for j in range(d)] + ["action"]
        header += [f"next_obs_{j}" for j in range(d)] + ["terminated", "truncated"]
        table = np.column_stack(
            [t.observations, t.actions, t.next_observations, t.terminations, t.truncations]
        )
        np.savetxt(self.path, table, delimiter=",", header=",".join(header), comments="")
        return Path(self.path)


@pytest.fixture
def csv_reader(monkeypatch):
    """``CsvReader`` registered as ``"csv"`` for one test (the registry restored after)."""
    for table in (registry._TABLE, registry._NAMES):
        monkeypatch.setitem(table, "reader", dict(table["reader"]))
    registry.register("reader", "csv")(CsvReader)
    return CsvReader


@pytest.fixture(scope="module")
def cartpole() -> lstdmu.Transitions:
    return lstdmu.collect("CartPole-v1", "random", n_episodes=6, seed=2)


def test_the_built_in_formats_are_registered_readers():
    assert {"npz", "parquet", "minari"} <= set(registry.names("reader"))
    assert file_format("a.NPZ") == "npz"
    assert file_format("a.pq") == file_format("b.parquet") == "parquet"
    assert file_format("minari:me/grid-v0") == "minari"
    assert isinstance(reader_for("x.npz"), registry.get("reader", "npz"))


def test_a_registered_reader_loads_streams_and_saves(tmp_path, csv_reader, cartpole):
    path = lio.save(cartpole, tmp_path / "c.csv")  # through CsvReader.save
    assert file_format(path) == "csv"
    t = lio.load(path, n_actions=2, obs_shape=(4,))
    np.testing.assert_allclose(t.observations, cartpole.observations, rtol=1e-15)
    np.testing.assert_array_equal(t.actions, cartpole.actions)
    np.testing.assert_array_equal(t.episode_starts, cartpole.episode_starts)  # from the ends
    chunks = list(lio.read_chunks(path, 7))
    assert len(chunks) == -(-len(cartpole) // 7)
    assert_same_transitions(lstdmu.data.concatenate(chunks), t)
    with pytest.raises(DataError, match=r"c\.csv.*actions.*\[0, 1\)"):
        lio.load(path, n_actions=1)  # the shared checks apply to every format


def test_a_registered_reader_works_from_the_cli(tmp_path, csv_reader, cartpole):
    src = lio.save(cartpole, tmp_path / "c.npz")
    r = runner.invoke(app, ["convert", str(src), str(tmp_path / "c.csv")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["info", str(tmp_path / "c.csv"), "--chunk-size", "5", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["n_transitions"] == len(cartpole) and s["n_episodes"] == cartpole.n_episodes
    assert s["terminated"] == int(cartpole.terminations.sum())


def test_an_unknown_extension_lists_the_registered_suffixes(tmp_path, csv_reader, cartpole):
    with pytest.raises(DataError) as exc:
        lio.load(tmp_path / "d.txt")
    message = str(exc.value)
    assert "expected a path ending in .csv, .npz, .parquet or .pq (or 'minari:DATASET_ID')" in (
        message
    )
    assert "got the extension '.txt'" in message
    src = lio.save(cartpole, tmp_path / "d.csv")
    r = runner.invoke(app, ["convert", str(src), str(tmp_path / "d.txt")])
    assert r.exit_code == 2 and ".csv, .npz" in r.output and "Traceback" not in r.output


def test_two_readers_of_one_suffix_are_refused_by_name(tmp_path, csv_reader):
    class Other(CsvReader):
        pass

    registry.register("reader", "csv2")(Other)
    with pytest.raises(DataError, match=r"one reader for the extension '\.csv', got \['csv', "):
        lio.load(tmp_path / "d.csv")


def test_a_format_read_whole_is_refused_by_read_chunks():
    with pytest.raises(DataError, match=r"read_chunks reads the formats \[.*'npz'.*not minari"):
        lio.read_chunks("minari:me/grid-v0", 10)


def test_a_read_only_format_refuses_save(tmp_path, csv_reader, cartpole):
    class ReadOnly(Reader):
        suffixes = (".ro",)

    registry.register("reader", "ro")(ReadOnly)
    with pytest.raises(DataError, match=r"d\.ro: expected a format lstdmu can write"):
        lio.save(cartpole, tmp_path / "d.ro")
    assert not (tmp_path / "d.ro").exists()
