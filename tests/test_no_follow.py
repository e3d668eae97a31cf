"""Nothing lstdmu writes goes through a symlink: the lock, temporary files, outputs."""

from __future__ import annotations

import os

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError
from lstdmu import io as lio
from lstdmu._atomic import atomic_open, atomic_path
from lstdmu.cli import app
from lstdmu.experiments import sweep
from lstdmu.policies import TabularPolicy
from lstdmu.policies.serialize import save_policy

PRECIOUS = b"precious: must survive every write\n"


@pytest.fixture
def precious(tmp_path):
    path = tmp_path / "home" / "precious"
    path.parent.mkdir()
    path.write_bytes(PRECIOUS)
    yield path
    assert path.read_bytes() == PRECIOUS  # the link's target is never written


def test_a_symlinked_lock_is_refused_by_name(tmp_path, precious):
    out = tmp_path / "D"
    out.mkdir()
    (out / sweep.LOCK_NAME).symlink_to(precious)
    with pytest.raises(DataError, match=r"\.lstdmu\.lock: expected a regular lock file.*symlink"):
        with sweep.folder_lock(out):
            pass
    assert os.path.islink(out / sweep.LOCK_NAME)  # left for the user to look at


def test_a_hard_linked_or_fifo_lock_is_refused(tmp_path, precious):
    out = tmp_path / "D"
    out.mkdir()
    os.link(precious, out / sweep.LOCK_NAME)
    with pytest.raises(DataError, match="a hard link .a file with 2 names"):
        with sweep.folder_lock(out):
            pass
    (out / sweep.LOCK_NAME).unlink()
    os.mkfifo(out / sweep.LOCK_NAME)
    with pytest.raises(DataError, match="got a FIFO"):
        with sweep.folder_lock(out):
            pass


def test_a_dangling_symlinked_lock_creates_nothing(tmp_path):
    out = tmp_path / "D"
    out.mkdir()
    (out / sweep.LOCK_NAME).symlink_to(tmp_path / "made-through-the-link")
    with pytest.raises(DataError, match="symlink"):
        with sweep.folder_lock(out):
            pass
    assert not (tmp_path / "made-through-the-link").exists()


def test_cli_reproduce_refuses_a_symlinked_lock(tmp_path, precious):
    out = tmp_path / "D"
    out.mkdir()
    (out / sweep.LOCK_NAME).symlink_to(precious)
    r = CliRunner().invoke(app, ["reproduce", "fig1", "--runs", "1", "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert r.output.startswith("error:") and "symlink" in r.output
    assert "Traceback" not in r.output


def _arrays_name(policy, tmp_path):
    """The (content-addressed) name of the arrays file of ``policy`` saved as ``pol``."""
    import json

    (tmp_path / "scratch").mkdir(exist_ok=True)
    save_policy(policy, tmp_path / "scratch" / "pol")
    return json.loads((tmp_path / "scratch" / "pol.json").read_text())["arrays"]


def _writers(tmp_path):
    t = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_episodes=2, seed=0)
    policy = TabularPolicy(np.zeros(25, dtype=np.int64), n_actions=4)
    return {
        "atomic_open text": ("f.txt", lambda p: atomic_open(p).__enter__().write("x")),
        "npz": ("t.npz", lambda p: lio.save(t, p)),
        "parquet": ("t.parquet", lambda p: lio.save(t, p)),
        "policy json": ("pol.json", lambda p: save_policy(policy, p.with_suffix(""))),
        "policy arrays": (
            _arrays_name(policy, tmp_path),
            lambda p: save_policy(policy, p.parent / "pol"),
        ),
        "table": ("table.csv", lambda p: sweep.write_table([{"metric": "m", "value": 1.0}], p)),
    }


@pytest.mark.parametrize("kind", ["npz", "parquet", "policy json", "policy arrays", "table"])
def test_an_output_that_is_a_symlink_is_replaced_not_written_through(tmp_path, precious, kind):
    name, write = _writers(tmp_path)[kind]
    target = tmp_path / "out" / name
    target.parent.mkdir()
    target.symlink_to(precious)
    write(target)
    assert not target.is_symlink() and target.is_file()
    assert target.read_bytes() != PRECIOUS


def test_a_planted_temporary_name_is_skipped(tmp_path, precious, monkeypatch):
    names = iter(["0" * 16, "1" * 16])
    monkeypatch.setattr("lstdmu._atomic.secrets.token_hex", lambda n: next(names))
    target = tmp_path / "f.txt"
    (tmp_path / f".f.txt.{'0' * 16}.tmp").symlink_to(precious)
    with atomic_open(target) as fh:
        fh.write("new")
    assert target.read_text() == "new"
    assert (tmp_path / f".f.txt.{'0' * 16}.tmp").is_symlink()


def test_a_temporary_file_swapped_for_a_link_is_not_renamed(tmp_path, precious):
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(DataError, match="expected the temporary file lstdmu created"):
        with atomic_path(target) as tmp:
            tmp.unlink()
            tmp.symlink_to(precious)
    assert target.read_text() == "old"
