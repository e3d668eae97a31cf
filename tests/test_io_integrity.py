"""What a load reads is what was written: checksums, regular files only, honest actions,
atomic writes that survive a kill and leave nothing stale behind."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from lstdmu import DataError, LinearReward, Transitions
from lstdmu import io as lio
from lstdmu._atomic import atomic_path, clean_temporary
from lstdmu.features import RBF, StateAction, grid
from lstdmu.policies import GreedyPolicy
from lstdmu.policies.serialize import load_policy, load_reward, save_policy, save_reward
from tests.helpers import assert_same_transitions, pendulum_data

SRC = str(Path(__file__).resolve().parents[1] / "src")


@pytest.fixture(scope="module")
def data() -> Transitions:
    return pendulum_data(60, seed=3, weighted=True)


def _load_both(path: Path) -> None:
    """A whole load and a chunked one; both must raise for a corrupted file."""
    lio.load(path)
    list(lio.read_chunks(path, 7))


# ------------------------------------------------------------- npz CRC-32
def _member_span(blob: bytes, info: zipfile.ZipInfo) -> tuple[int, int]:
    """Byte range of the member's stored (maybe compressed) data in the archive."""
    at = info.header_offset
    n_name, n_extra = struct.unpack("<HH", blob[at + 26 : at + 30])
    start = at + 30 + n_name + n_extra
    return start, start + info.compress_size


def _npz_members(tmp_path: Path, data: Transitions, compressed: bool) -> Path:
    path = tmp_path / ("c.npz" if compressed else "s.npz")
    if compressed:
        from lstdmu.data import FIELDS

        np.savez_compressed(path, **{k: getattr(data, k) for k in FIELDS})
    else:
        lio.save(data, path)
    return path


@pytest.mark.parametrize("compressed", [False, True], ids=["stored", "compressed"])
def test_a_bit_flipped_in_any_npz_member_is_caught(tmp_path, data, compressed):
    path = _npz_members(tmp_path, data, compressed)
    blob = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
    assert len(infos) == 8
    for info in infos:
        start, end = _member_span(blob, info)
        # stored: in the .npy header, the data's last byte; compressed: early and midway
        # (the last byte of a deflate stream may hold unused padding bits)
        for at in (start + 20, (start + end) // 2 if compressed else end - 1):
            bad = bytearray(blob)
            bad[at] ^= 0x04
            target = tmp_path / f"bad-{info.filename}-{at}.npz"
            target.write_bytes(bytes(bad))
            if not compressed:  # the flip really changes what numpy would read
                with np.load(target) as raw, pytest.raises(zipfile.BadZipFile):
                    raw[info.filename[:-4]]
            for read in (lio.load, lambda p: list(lio.read_chunks(p, 7))):
                with pytest.raises(DataError) as exc:
                    read(target)
                msg = str(exc.value)
                assert str(target) in msg and repr(info.filename[:-4]) in msg, msg


def test_a_flipped_crc_in_the_directory_is_caught_too(tmp_path, data):
    path = _npz_members(tmp_path, data, compressed=False)
    blob = bytearray(path.read_bytes())
    # the actions entry of the central directory, then its CRC field (offset 16)
    cd = blob.find(b"actions.npy", blob.find(b"PK\x01\x02")) - 46
    assert blob[cd : cd + 4] == b"PK\x01\x02"
    blob[cd + 16] ^= 0x01
    path.write_bytes(bytes(blob))
    with pytest.raises(DataError, match="'actions'.*CRC-32"):
        lio.load(path)


def test_a_member_hidden_by_a_damaged_directory_is_caught(tmp_path, data):
    path = _npz_members(tmp_path, data, compressed=False)
    blob = bytearray(path.read_bytes())
    # a comment length in the directory entry of 'truncations' made huge: zipfile stops there
    eocd = blob.rfind(b"PK\x05\x06")
    (offset_cd,) = struct.unpack("<I", blob[eocd + 16 : eocd + 20])
    entry = blob.find(b"truncations.npy", offset_cd) - 46
    assert blob[entry : entry + 4] == b"PK\x01\x02"
    blob[entry + 33] = 0x80
    path.write_bytes(bytes(blob))
    with zipfile.ZipFile(path) as zf:  # zipfile itself sees 5 members, silently
        assert len(zf.infolist()) == 5 and "weights.npy" not in zf.namelist()
    with pytest.raises(DataError, match="expected the 8 members"):
        lio.load(path)


def test_memory_mapped_chunks_check_the_crc_once_per_change(tmp_path, data, monkeypatch):
    from lstdmu.io import npz

    path = lio.save(data, tmp_path / "d.npz")
    calls = []
    real = npz._verify_npz
    monkeypatch.setattr(npz, "_verify_npz", lambda *a: calls.append(1) or real(*a))
    reader = lio.read_chunks(path, 9)
    for _ in range(3):
        assert_same_transitions(reader.read_all(), data)
    assert len(calls) == 1  # checked when opened, not on every pass
    # the file changes under the reader (same size): the next pass checks it again
    blob = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        start, end = _member_span(bytes(blob), zf.getinfo("rewards.npy"))
    blob[end - 1] ^= 0x01
    path.write_bytes(bytes(blob))
    os.utime(path, ns=(time.time_ns(), time.time_ns() + 10**9))
    with pytest.raises(DataError, match="'rewards'.*CRC-32"):
        reader.read_all()
    assert len(calls) == 2


# ------------------------------------------------------ Parquet page CRCs
def test_parquet_is_written_with_page_checksums(tmp_path, data):
    path = lio.save(data, tmp_path / "d.parquet")
    meta = pq.ParquetFile(path).schema_arrow.metadata
    assert meta[b"lstdmu.format"] == b"transitions/2"
    names = [c for c, _ in json.loads(meta[b"lstdmu.columns"])]
    assert names == pq.ParquetFile(path).schema.names and names[:2] == ["obs_0", "obs_1"]


def test_a_bit_flipped_in_any_parquet_data_page_is_caught(tmp_path, data):
    path = lio.save(data, tmp_path / "d.parquet")
    blob = path.read_bytes()
    md = pq.ParquetFile(path).metadata
    rg = md.row_group(0)
    for i in range(rg.num_columns):
        col = rg.column(i)
        name = col.path_in_schema
        start = col.data_page_offset
        end = (col.dictionary_page_offset or start) + col.total_compressed_size
        bad = bytearray(blob)
        bad[end - 1] ^= 0x01  # the last byte of the column's last data page
        target = tmp_path / f"bad-{name}.parquet"
        target.write_bytes(bytes(bad))
        with pytest.raises(DataError) as exc:
            _load_both(target)
        assert f"column {name!r}" in str(exc.value), str(exc.value)


def test_a_renamed_parquet_column_is_caught(tmp_path, data):
    path = lio.save(data, tmp_path / "d.parquet")
    blob = path.read_bytes()
    (footer_len,) = struct.unpack("<I", blob[-8:-4])
    at = blob.find(b"terminated", len(blob) - 8 - footer_len)  # the schema, first in the footer
    bad = bytearray(blob)
    bad[at + len("terminated") - 1] ^= 0x01  # "terminatee": an unknown, ignored column
    target = tmp_path / "renamed.parquet"
    target.write_bytes(bytes(bad))
    with pytest.raises(DataError, match="lstdmu.columns"):
        lio.load(target)


def test_dropping_columns_of_a_written_file_on_purpose_still_loads(tmp_path, data):
    path = lio.save(data, tmp_path / "d.parquet")
    table = pq.read_table(path).drop_columns(["weight"])  # pyarrow keeps the metadata
    pq.write_table(table, tmp_path / "e.parquet")
    assert lio.load(tmp_path / "e.parquet").weights is None


# --------------------------------------------------------- special files
def _in_thread(fn, timeout: float = 20.0):
    """Run ``fn`` in a daemon thread; return its exception (the test never hangs)."""
    out: dict[str, BaseException | None] = {"exc": None}

    def target():
        try:
            fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            out["exc"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout)
    return th.is_alive(), out["exc"]


def _unblock(fifo: Path) -> None:
    """Free a reader stuck on the FIFO (if the code under test opened it)."""
    try:
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    except OSError:
        return
    os.close(fd)


@pytest.mark.parametrize("name", ["x.npz", "x.parquet", "x.pq"])
@pytest.mark.parametrize("how", ["load", "read_chunks"])
def test_a_fifo_is_refused_without_blocking(tmp_path, name, how):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    read = lio.load if how == "load" else (lambda p: lio.read_chunks(p, 5))
    hung, exc = _in_thread(lambda: read(fifo))
    if hung:
        _unblock(fifo)
    assert not hung, "the loader blocked on a FIFO"
    assert isinstance(exc, DataError) and "FIFO" in str(exc) and str(fifo) in str(exc)


def test_a_fifo_policy_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "p.json"
    os.mkfifo(fifo)
    hung, exc = _in_thread(lambda: load_policy(fifo))
    if hung:
        _unblock(fifo)
    assert not hung and isinstance(exc, DataError) and "FIFO" in str(exc)


@pytest.mark.parametrize("name", ["z.npz", "z.parquet"])
def test_dev_zero_behind_a_symlink_is_refused(tmp_path, name):
    link = tmp_path / name
    link.symlink_to("/dev/zero")
    hung, exc = _in_thread(lambda: _load_both(link))
    assert not hung
    assert isinstance(exc, DataError) and "character device" in str(exc), exc


def test_a_folder_named_like_a_dataset_is_refused(tmp_path):
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(DataError, match="got a folder"):
        lio.load(tmp_path / "d.npz")
    with pytest.raises(FileNotFoundError):
        lio.load(tmp_path / "missing.npz")


# ------------------------------------------------------------ uint64 actions
def _u64_arrays() -> dict[str, np.ndarray]:
    n = 4
    return {
        "observations": np.arange(n),
        "actions": np.array([0, 1, 2**63, 3], dtype=np.uint64),
        "next_observations": np.arange(n) + 1,
        "terminations": np.zeros(n, dtype=bool),
        "truncations": np.zeros(n, dtype=bool),
    }


def test_uint64_actions_at_or_above_2_63_are_refused():
    arrays = _u64_arrays()
    assert arrays["actions"].astype(np.int64)[2] < 0  # what a cast would silently give
    with pytest.raises(DataError, match=r"below 2\*\*63, got 9223372036854775808"):
        Transitions(**arrays)


@pytest.mark.parametrize("ext", ["npz", "parquet"])
def test_uint64_actions_in_files_are_refused(tmp_path, ext):
    import pyarrow as pa

    arrays = _u64_arrays()
    path = tmp_path / f"u.{ext}"
    if ext == "npz":
        np.savez(path, **arrays)
    else:
        cols = {"obs": arrays["observations"], "next_obs": arrays["next_observations"]}
        cols |= {"action": arrays["actions"], "terminated": arrays["terminations"]}
        cols["truncated"] = arrays["truncations"]
        pq.write_table(pa.table(cols), path)
    for read in (
        lambda: lio.load(path, n_actions=4),
        lambda: list(lio.read_chunks(path, 2, n_actions=4)),
    ):
        with pytest.raises(DataError, match=str(2**63)) as exc:
            read()
        assert str(path) in str(exc.value)


INT_DTYPES = ["int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    dtype=st.sampled_from(INT_DTYPES),
    values=st.lists(st.integers(-(2**63), 2**64 - 1), min_size=1, max_size=6),
    n_actions=st.integers(1, 10),
)
def test_actions_are_accepted_exactly_when_they_fit(dtype, values, n_actions):
    info = np.iinfo(dtype)
    assume(all(info.min <= v <= info.max for v in values))
    n = len(values)
    arrays = {
        "observations": np.zeros(n),
        "actions": np.array(values, dtype=dtype),
        "next_observations": np.zeros(n),
        "terminations": np.zeros(n, dtype=bool),
        "truncations": np.zeros(n, dtype=bool),
    }
    valid = all(0 <= v < 2**63 for v in values)
    if not valid:
        with pytest.raises(DataError):
            Transitions(**arrays)
        return
    t = Transitions(**arrays)
    assert t.actions.tolist() == values  # no value changed by the cast to int64
    fits = all(v < n_actions for v in values)
    if fits:
        t.check_actions(n_actions)
    else:
        with pytest.raises(DataError):
            t.check_actions(n_actions)


# ------------------------------------------------------ stale temporary files
def test_the_next_write_removes_stale_temporary_files_of_its_target(tmp_path, data):
    target = tmp_path / "d.npz"
    stale = tmp_path / ".d.npz.00112233445566ff.tmp"
    stale.write_bytes(b"left by a killed save")
    other = tmp_path / ".e.npz.00112233445566ff.tmp"  # another target's: not touched
    other.write_bytes(b"x")
    lio.save(data, target)
    assert not stale.exists() and other.exists()
    assert_same_transitions(lio.load(target), data)


def test_a_temporary_file_that_a_live_writer_holds_is_kept(tmp_path, data):
    held = tmp_path / ".d.parquet.aaaaaaaaaaaaaaaa.tmp"
    held.write_bytes(b"being written")
    with open(held, "rb") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # as atomic_path holds its own while writing
        lio.save(data, tmp_path / "d.parquet")
        assert held.exists()
        assert clean_temporary(tmp_path) == []
    assert clean_temporary(tmp_path, dry_run=True) == [held] and held.exists()
    assert clean_temporary(tmp_path) == [held] and not held.exists()


def test_clean_does_not_follow_symlinked_folders(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / ".x.json.0123456789abcdef.tmp").write_bytes(b"x")
    inside = tmp_path / "in"
    inside.mkdir()
    (inside / "link").symlink_to(outside, target_is_directory=True)
    assert clean_temporary(inside) == []
    assert (outside / ".x.json.0123456789abcdef.tmp").exists()


def test_atomic_path_holds_a_lock_while_writing(tmp_path):
    with atomic_path(tmp_path / "f.txt") as tmp:
        tmp.write_text("half")
        assert clean_temporary(tmp_path) == []  # a live write is never cleaned
        assert tmp.exists()
    assert (tmp_path / "f.txt").read_text() == "half"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


# --------------------------------------------- writes interrupted, kills
def _policy_and_reward(scale: float) -> tuple[GreedyPolicy, LinearReward]:
    phi = RBF(grid([-1, 0, 1], [-1, 0, 1]))
    psi = StateAction(phi, 3)
    w = scale * np.arange(psi.n_features, dtype=float)
    return GreedyPolicy(w, psi), LinearReward(scale * np.ones(phi.n_features), phi)


@pytest.mark.parametrize("kind", ["policy", "reward"])
def test_interrupted_policy_or_reward_save_leaves_the_old_pair(tmp_path, monkeypatch, kind):
    save, load = (save_policy, load_policy) if kind == "policy" else (save_reward, load_reward)
    old, new = (_policy_and_reward(s)[kind == "reward"] for s in (1.0, 2.0))
    save(old, tmp_path / "p")
    before = sorted(p.name for p in tmp_path.iterdir())
    real = Path.write_text

    def failing(self, text, *args, **kwargs):  # half the JSON, then the disk is full
        real(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", failing)
    with pytest.raises(OSError):
        save(new, tmp_path / "p")
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing new, nothing stale
    got = load(tmp_path / "p")
    want_w = old.weights if kind == "policy" else old.theta
    got_w = got.weights if kind == "policy" else got.theta
    np.testing.assert_array_equal(got_w, want_w)


_CHILD = textwrap.dedent(
    """
    import os, sys, time
    from pathlib import Path
    import numpy as np
    kind, target, ready = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])

    def stall():  # the write is under way: say so, then wait to be killed
        ready.write_text("writing")
        time.sleep(600)

    from lstdmu import io as lio
    from tests.helpers import pendulum_data
    from tests.test_io_integrity import _policy_and_reward

    if kind == "npz":
        import numpy.lib.format as fmt
        real = fmt.write_array
        count = [0]
        def slow(fp, array, *a, **k):
            real(fp, array, *a, **k)
            count[0] += 1
            if count[0] == 2:
                fp.flush()
                stall()
        fmt.write_array = slow
        lio.save(pendulum_data(5000, seed=9), target)
    elif kind == "parquet":
        def chunks():
            yield pendulum_data(5000, seed=9)
            stall()
        lio.save(chunks(), target, row_group_size=1000)
    else:
        from lstdmu.policies.serialize import save_policy, save_reward
        real = Path.write_text
        def slow(self, text, *a, **k):
            real(self, text[: len(text) // 2], *a, **k)
            stall()
        Path.write_text = slow
        policy, reward = _policy_and_reward(2.0)
        (save_policy if kind == "policy" else save_reward)(
            policy if kind == "policy" else reward, target
        )
    """
)


@pytest.mark.parametrize("kind", ["npz", "parquet", "policy", "reward"])
def test_a_writer_killed_mid_write_leaves_the_old_file(tmp_path, kind):
    root = Path(__file__).resolve().parents[1]
    if kind in ("npz", "parquet"):
        old = pendulum_data(50, seed=1)
        target = tmp_path / f"d.{kind}"
        lio.save(old, target)
    else:
        policy, reward = _policy_and_reward(1.0)
        target = tmp_path / "p.json"
        (save_policy if kind == "policy" else save_reward)(
            policy if kind == "policy" else reward, target
        )
    before = sorted(p.name for p in tmp_path.iterdir())
    ready = tmp_path / "ready"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, str(root)])}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, kind, str(target), str(ready)], env=env, cwd=root
    )
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert child.poll() is None, "the writer ended before it was killed"
            assert time.monotonic() < deadline, "the writer never started writing"
            time.sleep(0.05)
        stale = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        assert stale and any(p.stat().st_size > 0 for p in stale)  # a partial file exists
        os.kill(child.pid, signal.SIGKILL)
        child.wait(60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(60)
    ready.unlink()
    after = {p.name for p in tmp_path.iterdir() if not p.name.endswith(".tmp")}
    # a policy's new arrays file may be complete already: no JSON refers to it
    assert after - set(before) <= {p.name for p in tmp_path.glob("p.*.npz")}
    assert set(before) <= after
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if kind in ("npz", "parquet"):
            assert_same_transitions(lio.load(target), old)
            lio.save(old[:10], target)  # the next write removes the killed one's leftovers
            assert len(lio.load(target)) == 10
        elif kind == "policy":
            np.testing.assert_array_equal(load_policy(target).weights, policy.weights)
            save_policy(policy, target)
        else:
            np.testing.assert_array_equal(load_reward(target).theta, reward.theta)
            save_reward(reward, target)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing stale left


# --------------------------------------------------------------- small fuzz
@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(kind=st.sampled_from(["npz", "parquet"]), seed=st.integers(0, 2**32 - 1))
def test_flipped_bits_never_load_as_other_data(tmp_path_factory, kind, seed):
    d = tmp_path_factory.mktemp("fuzz")
    t = pendulum_data(20, seed=0, weighted=True)
    blob = bytearray(lio.save(t, d / f"v.{kind}").read_bytes())
    rng = np.random.default_rng(seed)
    for i in rng.integers(0, len(blob) * 8, size=int(rng.integers(1, 4))):
        blob[i // 8] ^= 1 << (i % 8)
    path = d / f"m.{kind}"
    path.write_bytes(bytes(blob))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", lio.NoTerminalInfoWarning)
        for read in (lio.load, lambda p: lio.read_chunks(p, 6).read_all()):
            try:
                got = read(path)
            except DataError:
                continue
            assert_same_transitions(got, t)  # loaded: then it is the data written
