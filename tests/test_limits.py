"""Size bombs: declared decoded sizes are checked before anything is allocated."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from benchmarks import bombs

import lstdmu
from lstdmu import DataError
from lstdmu import io as lio
from lstdmu._limits import FREE_BYTES, MAX_COMPRESSION_RATIO, decoded_limit
from lstdmu.policies.serialize import load_policy

ROOT = Path(__file__).resolve().parents[1]
# A load refused before allocating grows the peak RSS by a few MB (the file, zipfile,
# pyarrow's footer); any of these bombs, decoded, would add 256 MiB or more.
GROWTH_BOUND_MB = 48

_CHILD = textwrap.dedent(
    """
    import json, resource, sys, warnings
    import lstdmu, pyarrow.parquet  # imported before the baseline is taken
    from lstdmu import io as lio
    from lstdmu.policies.serialize import load_policy
    from lstdmu.data import concatenate
    path, how = sys.argv[1], sys.argv[2]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if how == "policy":
                load_policy(path)
            elif how == "load":
                lio.load(path)
            else:
                concatenate(list(lio.read_chunks(path, 1000)))
        outcome = "loaded"
    except lstdmu.DataError as exc:
        outcome = "DataError: " + str(exc)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"outcome": outcome, "growth_mb": (after - before) / 1024}))
    """
)


def _load_in_child(path: Path, how: str) -> dict:
    env = {"PYTHONPATH": f"{ROOT / 'src'}:{ROOT}", "OPENBLAS_NUM_THREADS": "1", "PATH": ""}
    res = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), how],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "builder, hows",
    [
        (bombs.npz_lying_directory, ("load", "chunks")),
        (bombs.npz_deflate_bomb, ("load", "chunks")),
        (bombs.parquet_rle_bomb, ("load", "chunks")),
        (bombs.policy_bomb, ("policy",)),
    ],
    ids=["npz lying directory", "npz deflate", "parquet rle", "policy deflate"],
)
def test_a_bomb_is_refused_before_its_memory_is_allocated(tmp_path, builder, hows):
    path = builder(tmp_path)
    assert path.stat().st_size < 2 * 2**20  # small files all of them
    for how in hows:
        got = _load_in_child(path, how)
        assert got["growth_mb"] < GROWTH_BOUND_MB, got
        assert got["outcome"].startswith("DataError: "), got
        assert "once decompressed" in got["outcome"] and "decompression bomb" in got["outcome"]


def test_the_limit_is_the_larger_of_the_ratio_and_the_free_allowance():
    assert decoded_limit(10)[0] == FREE_BYTES
    assert decoded_limit(10**6)[0] == MAX_COMPRESSION_RATIO * 10**6
    assert decoded_limit(10**9, whole=False)[0] == MAX_COMPRESSION_RATIO * 10**9
    assert decoded_limit(10**9)[0] == 8 * 2**30  # the absolute cap, whole loads only


def test_the_caps_are_overridable_and_checked(tmp_path, monkeypatch):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=3000, seed=0)
    path = lio.save(t, tmp_path / "grid.parquet")
    monkeypatch.setattr("lstdmu._limits.FREE_BYTES", 1)  # only the ratio now
    monkeypatch.setenv("LSTDMU_MAX_COMPRESSION_RATIO", "2")
    with pytest.raises(DataError, match=r"grid\.parquet: expected at most \d+ bytes.*= 2 x the"):
        lio.load(path)
    monkeypatch.setenv("LSTDMU_MAX_COMPRESSION_RATIO", "1000")
    assert len(lio.load(path)) == 3000
    monkeypatch.setenv("LSTDMU_MAX_DECOMPRESSED_BYTES", "1000")
    with pytest.raises(DataError, match=r"1000 bytes .*\(LSTDMU_MAX_DECOMPRESSED_BYTES = 1000\)"):
        lio.load(path)
    assert len(lio.read_chunks(path, 100).read_all()) == 3000  # chunks: the ratio only
    monkeypatch.setenv("LSTDMU_MAX_DECOMPRESSED_BYTES", "lots")
    with pytest.raises(DataError, match="LSTDMU_MAX_DECOMPRESSED_BYTES: expected a positive"):
        lio.load(path)


def test_genuine_files_load_under_the_default_caps(tmp_path):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=2000, seed=1)
    np.savez_compressed(tmp_path / "c.npz", **{k: getattr(t, k) for k in
                        ("observations", "actions", "next_observations", "terminations",
                         "truncations", "episode_starts", "rewards")})  # fmt: skip
    for path in (lio.save(t, tmp_path / "g.parquet"), lio.save(t, tmp_path / "g.npz"),
                 tmp_path / "c.npz"):  # fmt: skip
        np.testing.assert_array_equal(lio.load(path).observations, t.observations)


def test_a_policy_whose_npy_header_disagrees_with_the_archive_is_refused(tmp_path):
    path = bombs.policy_bomb(tmp_path, nbytes=2**10)
    header = bombs._npy_header((10**9,), "<i8")  # 8 GB declared in the header alone
    data, crc, size = bombs._deflate([header, b"\0" * 64])
    blob = bombs.zip_bytes([("table.npy", data, crc, size)])
    bombs.rewrite_policy_arrays(path, blob)
    with pytest.raises(
        DataError, match=r"member table\.npy: expected 64 bytes of data.*8000000000"
    ):
        load_policy(path)


def test_the_size_check_survives_a_damaged_column_chunk_footer(tmp_path):
    """Found by the fuzz: pyarrow aborts the process on this file's column metadata."""
    from benchmarks.fuzz_io import write_valid

    _, path = write_valid(tmp_path / "v")["parquet"]
    blob = bytearray(path.read_bytes())
    for at, bit in ((772, 2), (2658, 8)):  # the fuzz's case 2098 (seed 0), pyarrow 26
        blob[at] ^= bit
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(bytes(blob))
    code = "import sys, lstdmu.io as l\ntry: l.load(sys.argv[1])\nexcept lstdmu.DataError: pass"
    res = subprocess.run(
        [sys.executable, "-c", "import lstdmu\n" + code, str(bad)],
        capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": f"{ROOT / 'src'}:{ROOT}", "PATH": ""},
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-500:]
