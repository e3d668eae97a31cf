"""Fuzzing the .npz and Parquet loaders: they load or raise DataError, nothing else."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lstdmu
from lstdmu import DataError, Transitions
from lstdmu import io as lio

FUZZ = settings(
    max_examples=100,
    deadline=5000,  # ms per example: a hang fails the test instead of blocking it
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def valid() -> dict[str, bytes]:
    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=30, seed=0)
    t = t.replace(weights=np.linspace(0.5, 1.5, len(t)))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        out["npz"] = lio.save(t, Path(d) / "v.npz").read_bytes()
        out["parquet"] = lio.save(t, Path(d) / "v.parquet").read_bytes()
        fields = ("observations", "actions", "next_observations", "terminations", "truncations")
        np.savez_compressed(Path(d) / "c.npz", **{k: getattr(t, k) for k in fields})
        out["npz_compressed"] = (Path(d) / "c.npz").read_bytes()
    return out


def attempt(blob: bytes, ext: str) -> None:
    """Load whole and in chunks; only DataError may come out."""
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings():
        warnings.simplefilter("ignore", lio.NoTerminalInfoWarning)  # a corrupted field name
        path = Path(d) / f"f.{ext}"
        path.write_bytes(blob)
        try:
            assert isinstance(lio.load(path), Transitions)
        except DataError:
            pass
        try:
            chunks = list(lio.read_chunks(path, 7))
            assert all(isinstance(c, Transitions) and len(c) <= 7 for c in chunks)
        except DataError:
            pass


@pytest.mark.parametrize("ext", ["npz", "parquet"])
@FUZZ
@given(blob=st.binary(max_size=2000))
def test_random_bytes(ext, blob):
    attempt(blob, ext)


@pytest.mark.parametrize("kind", ["npz", "parquet", "npz_compressed"])
@FUZZ
@given(data=st.data())
def test_truncated_valid_files(valid, kind, data):
    blob = valid[kind]
    cut = data.draw(st.integers(0, len(blob) - 1))
    attempt(blob[:cut], "parquet" if kind == "parquet" else "npz")


@pytest.mark.parametrize("kind", ["npz", "parquet", "npz_compressed"])
@FUZZ
@given(data=st.data())
def test_corrupted_valid_files(valid, kind, data):
    blob = bytearray(valid[kind])
    n = data.draw(st.integers(1, 8))
    for _ in range(n):
        i = data.draw(st.integers(0, len(blob) - 1))
        blob[i] = data.draw(st.integers(0, 255))
    attempt(bytes(blob), "parquet" if kind == "parquet" else "npz")


def test_valid_files_do_load(valid):
    # The fuzz bases themselves: a check that "load or DataError" is not vacuous.
    for kind, ext in (("npz", "npz"), ("parquet", "parquet"), ("npz_compressed", "npz")):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"f.{ext}"
            path.write_bytes(valid[kind])
            assert len(lio.load(path)) == 30
