"""Sweeps of many seeded runs: resumable, parallel, bit-for-bit reproducible.

An experiment is a list of :class:`Task` s, one per run. :func:`run_sweep` runs every
task that is not already done and returns the long-form result rows of all of them::

    tasks = [Task(f"fig1/lstd/x={x}/run={r:03d}", "lstdmu.experiments:fig1_run",
                  {"x": x, "run": r}, seed=1000 * x + r) for x in xs for r in range(100)]
    rows = run_sweep(tasks, "results/fig1", jobs=-1)
    write_table(rows, "results/fig1/table.csv", "results/fig1/table.parquet")

Contract of a task function
    ``fn`` names a module-level function as ``"package.module:function"``; it must be
    importable in the worker processes (so not ``__main__`` or a test folder that is
    not on the workers' ``sys.path``). It is called as ``fn(params, seed)`` and returns
    a list of flat row dicts (values ``str``, ``int``, ``float``, ``bool`` or ``None``;
    NumPy scalars are converted with ``.item()``). The rows are used as returned:
    ``run_sweep`` adds no column. ``params`` is handed to the function as a fresh copy
    decoded from its JSON text (tuples arrive as lists), the very value recorded on
    disk, so a run depends on nothing but what its run file records. Floats are written
    with ``repr`` and so round-trip exactly; ``nan`` and ``inf`` are written as Python's
    ``json`` writes them (``NaN``, ``Infinity``).

Layout of the output folder
    Each finished run is ``out_dir/runs/<key>.json``; the ``/`` of a key become
    sub-folders (``"fig1/lstd/x=10/run=003"`` -> ``runs/fig1/lstd/x=10/run=003.json``).
    A key is one or more ``/``-separated segments of ``A-Z a-z 0-9 . _ = + , @ -``;
    a segment does not start or end with ``.`` (at most 200 characters). The file holds
    ``{"key", "fn", "params", "seed", "config_hash", "rows", "nonfinite", "elapsed_s",
    "finished_at", "digest"}``: ``config_hash`` is the SHA-256 of the canonical JSON of
    ``{"fn", "params"}``, ``nonfinite`` lists the ``[row, column]`` cells whose float is
    NaN or infinite, ``finished_at`` is UTC ISO 8601 and ``digest`` is the SHA-256 of the
    canonical JSON of all the other fields. It is written to ``.<name>.<random>.tmp`` in
    the same folder, fsynced and renamed with :func:`os.replace`, so a kill at any moment
    leaves either no run file or a complete one; a leftover ``.*.tmp`` never counts as
    done and may be deleted. While a sweep runs, ``out_dir/.lstdmu.lock`` holds the
    folder (:func:`folder_lock`): a second sweep on the same folder is refused.

Resuming and integrity
    A rerun with the same tasks and folder loads the finished runs instead of running
    them, after verifying each file: a regular file, valid JSON with every field, the
    digest of its content, its task identity (key, ``config_hash`` of its own fn and
    params, seed), rows that are dicts of ``str``, ``int``, ``float``, ``bool`` or
    ``None`` with the required ``columns``, and floats finite except the cells listed in
    ``nonfinite``. A file that fails (a changed value, a flipped digit, ``rows: []``, a
    directory in place of the file, a file of an older lstdmu without a digest, ...) is
    never used: it is renamed to ``<name>.json.corrupt`` (kept for inspection), the run
    is recomputed, and ``notify`` (default: a :class:`SweepWarning`) gets one message
    per file naming it and the reason. A verified run file whose ``fn``, ``params``
    (compared as canonical JSON, so ``10`` and ``10.0`` differ) or ``seed`` differ from
    the task's is the result of another config: :class:`~lstdmu.errors.DataError` is
    raised before anything runs, naming the key and the differing fields. Use another
    folder (or delete this one) to recompute.

Backends
    ``jobs == 1`` and no ``scheduler``: in this process, in task order. ``jobs > 1`` (or
    negative, joblib's convention: ``-1`` = all cores): joblib's ``loky`` processes.
    ``scheduler`` (an address such as ``"tcp://host:8786"``, or a
    ``distributed.Client``): tasks are submitted to that Dask cluster and ``jobs`` is
    ignored; an address that does not answer within ``connect_timeout`` seconds is a
    :class:`~lstdmu.errors.DataError` naming it. In every case the run files are written
    by this process as the results arrive, and the returned rows are in task order,
    identical whatever the backend.

BLAS threads
    Runs are parallel across processes, so each run should use one BLAS thread (also
    the condition for bit-for-bit equal results across backends, as a multi-threaded
    BLAS may sum in another order). ``blas_threads=1`` (the default) sets
    ``OMP/OPENBLAS/MKL/BLIS/VECLIB/NUMEXPR_NUM_THREADS`` in joblib's workers before they
    import NumPy (joblib's ``inner_max_num_threads``); Dask's nannies set
    ``OMP/MKL/OPENBLAS_NUM_THREADS=1`` in their workers by default
    (``distributed.nanny.pre-spawn-environ``). When ``threadpoolctl`` is installed,
    every run (serial ones too) is also wrapped in ``threadpool_limits(blas_threads)``.
    Without it, a serial sweep uses the BLAS threads of the calling process: set
    ``OMP_NUM_THREADS=1`` before starting Python to compare serial results bit for bit
    with parallel ones on a machine whose BLAS is not deterministic across threads.

Failures
    An exception in a task stops the sweep (pending tasks are cancelled) and is raised
    again as :class:`TaskError`, whose message names the task key; the original
    exception is its ``__cause__`` and the worker's traceback is added as a note.
    Finished runs stay on disk, so the next call resumes. An interrupt (Ctrl-C, or
    SIGTERM turned into :class:`KeyboardInterrupt` by the caller) stops the pending tasks
    and shuts joblib's worker processes down before it propagates. A killed calling
    process (SIGKILL) cannot do that: joblib's workers notice that their parent is gone
    and exit within a second. A Dask worker lost while running tasks (killed, out of
    memory) stops the sweep with :class:`~lstdmu.td.distributed.WorkerLostError`.

Warnings
    A warning raised by a task in a worker process (joblib or Dask) is sent back with
    the result and raised again in this process, so it shows as the caller shows its
    own (once per distinct message), not in the worker's raw format.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import importlib
import io
import json
import math
import os
import pickle
import re
import socket
import stat
import sys
import time
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_open, create_nofollow
from ._json import loads_limited
from .errors import DataError, LstdmuError

__all__ = [
    "LOCK_NAME",
    "TABLE_COLUMNS",
    "SweepWarning",
    "Task",
    "TaskError",
    "folder_lock",
    "read_table",
    "run_path",
    "run_sweep",
    "validate_tasks",
    "write_table",
]

#: Leading columns of a tidy table, in this order, when present; the others follow sorted.
TABLE_COLUMNS = ("figure", "variant", "x", "run", "seed", "metric", "value")

_RUN_FIELDS = (
    "key",
    "fn",
    "params",
    "seed",
    "config_hash",
    "rows",
    "nonfinite",
    "elapsed_s",
    "finished_at",
    "digest",
)
_MAX_MESSAGES = 10  # run files named one by one; the others are counted
#: The lock file of an output folder (see :func:`folder_lock`).
LOCK_NAME = ".lstdmu.lock"
_SEGMENT = re.compile(r"[A-Za-z0-9_=+,@-](?:[A-Za-z0-9._=+,@-]{0,198}[A-Za-z0-9_=+,@-])?")
_FN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")


@dataclass(frozen=True)
class Task:
    """One seeded run of a sweep.

    ``key``: unique, filesystem-safe id (``/`` make sub-folders), e.g.
    ``"fig1/lstd/x=10/run=003"``. ``fn``: ``"module:function"`` of a module-level
    function importable in the workers. ``params``: JSON-serialisable configuration of
    the run. ``seed``: the run's seed (a non-negative ``int``), recorded with it.
    """

    key: str
    fn: str
    params: dict[str, Any]
    seed: int


class SweepWarning(UserWarning):
    """A message of a sweep: a run file set aside as corrupt, a stale lock taken over."""


class TaskError(LstdmuError, RuntimeError):
    """A task of a sweep raised; ``key`` names it and ``__cause__`` is the original error."""

    def __init__(self, message: str, key: str = "", fn: str = "") -> None:
        super().__init__(message)
        self.key = key
        self.fn = fn

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.key, self.fn))


# ----------------------------------------------------------------------------- validation
def _check_json(value: Any, where: str) -> None:
    """A JSON value: dict with str keys, list/tuple, str, int, float, bool or None."""
    if value is None or isinstance(value, str | int | float):  # bool is an int
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise DataError(f"{where}: expected str keys, got key {k!r}")
            _check_json(v, f"{where}[{k!r}]")
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_json(v, f"{where}[{i}]")
        return
    raise DataError(
        f"{where}: expected a JSON value (dict, list, str, int, float, bool, None), got "
        f"{type(value).__name__} {value!r:.80}"
    )


@functools.cache
def _resolve(fn: str) -> Callable[..., Any]:
    """The function named by ``"module:function"`` (``function`` may be dotted)."""
    module_name, sep, attr = fn.partition(":")
    if not sep or not _FN.fullmatch(module_name) or not _FN.fullmatch(attr):
        raise DataError(f"expected fn as 'package.module:function', got {fn!r}")
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # ImportError, or any error raised while importing it
        raise DataError(f"fn {fn!r}: cannot import module {module_name!r}: {exc}") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError as exc:
            raise DataError(f"fn {fn!r}: module {module_name!r} has no {attr!r}") from exc
    if not callable(obj):
        raise DataError(f"fn {fn!r}: expected a function, got {type(obj).__name__}")
    return obj


def _canonical(params: Mapping[str, Any]) -> str:
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def validate_tasks(tasks: Sequence[Task]) -> None:
    """Check every task (key, fn, params, seed; keys unique) without running anything.

    Raises :class:`~lstdmu.errors.DataError` (a ``ValueError``) naming the task.
    """
    seen: dict[str, str] = {}
    for i, task in enumerate(tasks):
        if not isinstance(task, Task):
            raise DataError(f"tasks[{i}]: expected a Task, got {type(task).__name__}")
        name = f"task {task.key!r} (tasks[{i}])"
        if not isinstance(task.key, str) or not task.key:
            raise DataError(f"tasks[{i}]: expected a non-empty str key, got {task.key!r}")
        for segment in task.key.split("/"):
            if not _SEGMENT.fullmatch(segment):
                raise DataError(
                    f"{name}: key is not filesystem-safe: segment {segment!r}; expected "
                    "'/'-separated segments of A-Z a-z 0-9 . _ = + , @ - (1-200 characters, "
                    "not starting or ending with '.')"
                )
        folded = task.key.casefold()
        if folded in seen:
            other = seen[folded]
            what = (
                "duplicate key" if other == task.key else f"key differs only in case from {other!r}"
            )
            raise DataError(f"{name}: {what} (keys name run files, so they must be unique)")
        seen[folded] = task.key
        if not isinstance(task.fn, str):
            raise DataError(f"{name}: expected fn as a 'module:function' str, got {task.fn!r}")
        try:
            _resolve(task.fn)
        except DataError as exc:
            raise DataError(f"{name}: unknown fn: {exc}") from exc
        if not isinstance(task.params, Mapping):
            raise DataError(f"{name}: expected params as a dict, got {type(task.params).__name__}")
        try:
            _check_json(task.params, "params")
            json.dumps(task.params)
        except (DataError, TypeError, ValueError) as exc:
            raise DataError(f"{name}: params are not JSON-serialisable: {exc}") from exc
        if type(task.seed) is not int or task.seed < 0:
            raise DataError(f"{name}: expected seed as a non-negative int, got {task.seed!r}")


# ----------------------------------------------------------------------------- files
def run_path(out_dir: str | os.PathLike[str], key: str) -> Path:
    """The run file of ``key`` in ``out_dir``: ``out_dir/runs/<key>.json``."""
    *folders, name = key.split("/")
    return Path(out_dir, "runs", *folders, name + ".json")


def _sha256(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def config_hash(fn: str, params: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``{"fn": fn, "params": params}``: a task's config."""
    return _sha256({"fn": fn, "params": json.loads(json.dumps(params))})


def _digest(record: Mapping[str, Any]) -> str:
    return _sha256({k: v for k, v in record.items() if k != "digest"})


class _Corrupt(Exception):
    """A run file that must not be used (the message says why)."""


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _check_rows(record: Mapping[str, Any], columns: Sequence[str]) -> list[dict[str, Any]]:
    """The rows of a parsed run file, after checking types, finiteness and columns."""
    rows, nonfinite = record["rows"], record["nonfinite"]
    if not isinstance(rows, list):
        raise _Corrupt(f"rows: expected a list of row dicts, got {type(rows).__name__}")
    if not isinstance(nonfinite, list) or not all(
        isinstance(c, list) and len(c) == 2 and type(c[0]) is int and isinstance(c[1], str)
        for c in nonfinite
    ):
        raise _Corrupt("nonfinite: expected a list of [row, column] pairs")
    declared = {(i, k) for i, k in nonfinite}
    seen = set()
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise _Corrupt(f"row {i}: expected a dict, got {type(row).__name__}")
        missing = [c for c in columns if c not in row]
        if missing:
            raise _Corrupt(f"row {i}: expected the columns {list(columns)}, missing {missing}")
        for k, v in row.items():
            if v is not None and type(v) not in (str, bool, int, float):
                raise _Corrupt(
                    f"row {i}, column {k!r}: expected str, int, float, bool or null, "
                    f"got {type(v).__name__}"
                )
            if type(v) is float and not math.isfinite(v):
                if (i, k) not in declared:
                    raise _Corrupt(f"row {i}, column {k!r}: {v!r} where a finite number was stored")
                seen.add((i, k))
    if seen != declared:
        i, k = sorted(declared - seen)[0]
        raise _Corrupt(f"row {i}, column {k!r}: expected a non-finite float, as recorded")
    return rows


def _verify(path: Path, task: Task, columns: Sequence[str]) -> tuple[str, Any]:
    """``("ok", rows)``, ``("corrupt", reason)`` or ``("other", diffs)`` (another config)."""
    try:
        mode = os.lstat(path).st_mode
        if not stat.S_ISREG(mode):
            raise _Corrupt(f"{_file_kind(mode)} where a run file should be")
        try:
            record = loads_limited(path.read_bytes(), "run file")  # bounded nesting and size
        except OSError as exc:
            raise _Corrupt(f"cannot be read ({exc.strerror or exc})") from exc
        except DataError as exc:
            raise _Corrupt(f"not valid JSON ({str(exc).removeprefix('run file: ')})") from exc
        if not isinstance(record, dict):
            raise _Corrupt(f"expected a JSON object, got {type(record).__name__}")
        missing = [f for f in _RUN_FIELDS if f not in record]
        if "digest" in missing:
            raise _Corrupt(
                "no digest (written by hand, or by an lstdmu older than run-file digests)"
            )
        if missing:
            raise _Corrupt(f"expected the fields {list(_RUN_FIELDS)}, missing {missing}")
        if record["digest"] != _digest(record):
            raise _Corrupt("its content does not match its digest (changed after it was written)")
        if not isinstance(record["params"], dict) or not isinstance(record["fn"], str):
            raise _Corrupt("expected fn as a str and params as an object")
        if record["config_hash"] != config_hash(record["fn"], record["params"]):
            raise _Corrupt("its config_hash does not match its fn and params")
        if record["key"] != task.key:
            raise _Corrupt(f"it is the run file of task {record['key']!r}, not of {task.key!r}")
        diffs = []
        if record["fn"] != task.fn:
            diffs.append(f"fn: stored {record['fn']!r}, task {task.fn!r}")
        if _canonical(record["params"]) != _canonical(task.params):
            diffs.extend(
                _param_diffs(record["params"], json.loads(json.dumps(task.params)), "params")
            )
        if record["seed"] != task.seed or type(record["seed"]) is not int:
            diffs.append(f"seed: stored {record['seed']!r}, task {task.seed!r}")
        if diffs:
            return "other", diffs
        return "ok", _check_rows(record, columns)
    except _Corrupt as exc:
        return "corrupt", str(exc)


def _other_config(out_dir: Path, path: Path, task: Task, diffs: list[str]) -> DataError:
    return DataError(
        f"{out_dir} holds results of another config: run {task.key!r} ({path}) was done "
        f"with different {', '.join(d.split(':', 1)[0] for d in diffs)}: "
        + "; ".join(diffs)
        + ". Use another output folder, or delete this one to recompute."
    )


def _set_aside(path: Path) -> Path:
    """Rename a bad run file (or whatever is in its place) to ``<name>.corrupt``."""
    aside = path.with_name(path.name + ".corrupt")
    n = 1
    while os.path.lexists(aside):
        n += 1
        aside = path.with_name(f"{path.name}.{n}.corrupt")
    try:
        os.rename(path, aside)
    except OSError as exc:
        raise DataError(
            f"run file {path} failed verification and cannot be moved aside "
            f"({exc.strerror or exc}): expected a writable output folder"
        ) from exc
    return aside


def _notify_default(message: str) -> None:
    warnings.warn(message, SweepWarning, stacklevel=4)


def _param_diffs(stored: dict[str, Any], wanted: dict[str, Any], prefix: str) -> list[str]:
    out = []
    for k in sorted(set(stored) | set(wanted)):
        name = f"{prefix}.{k}"
        if k not in wanted:
            out.append(f"{name}: stored {stored[k]!r}, absent from the task")
        elif k not in stored:
            out.append(f"{name}: absent from the run file, task {wanted[k]!r}")
        elif isinstance(stored[k], dict) and isinstance(wanted[k], dict):
            out.extend(_param_diffs(stored[k], wanted[k], name))
        elif json.dumps(stored[k], sort_keys=True) != json.dumps(wanted[k], sort_keys=True):
            out.append(f"{name}: stored {stored[k]!r}, task {wanted[k]!r}")
    return out or [f"{prefix}: stored {stored!r}, task {wanted!r}"]


def _write_run(path: Path, task: Task, rows: list[dict[str, Any]], elapsed: float) -> list:
    """Write the run file atomically; return the rows as read back from its text."""
    record = {
        "key": task.key,
        "fn": task.fn,
        "params": task.params,
        "seed": task.seed,
        "config_hash": config_hash(task.fn, task.params),
        "rows": rows,
        "nonfinite": [
            [i, k]
            for i, row in enumerate(rows)
            for k, v in row.items()
            if type(v) is float and not math.isfinite(v)
        ],
        "elapsed_s": elapsed,
        "finished_at": datetime.now(UTC).isoformat(timespec="milliseconds"),
    }
    record = json.loads(json.dumps(record))  # the digest is of the text as it reads back
    record["digest"] = _digest(record)
    text = json.dumps(record, indent=1) + "\n"
    with atomic_open(path) as fh:
        fh.write(text)
    return json.loads(text)["rows"]


# ----------------------------------------------------------------------------- lock
try:  # POSIX advisory locks: released by the kernel when the holder dies
    import fcntl as _fcntl
except ImportError:  # pragma: no cover - Windows
    _fcntl = None

_HELD: dict[str, int] = {}  # folders this process holds, with the nesting depth


def _pid_alive(pid: Any) -> bool:
    if type(pid) is not int or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def _read_lock(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode("utf-8", "replace")
        info = loads_limited(text, "lock file") if text.strip() else {}
    except (OSError, DataError):
        return {"unreadable": True}
    return info if isinstance(info, dict) else {"unreadable": True}


def _describe_holder(info: Mapping[str, Any]) -> str:
    if info.get("unreadable") or not info:
        return "another process"
    cmd = " ".join(map(str, info.get("command") or [])) or "?"
    return (
        f"process {info.get('pid')} on {info.get('host')} (started {info.get('started_at')}, "
        f"settings {json.dumps(info.get('settings'))}, command: {cmd})"
    )


def _try_lock(fd: int) -> bool:
    if _fcntl is None:  # pragma: no cover - no flock: the pid in the file decides
        info = _read_lock(fd)
        return not (
            info and _pid_alive(info.get("pid")) and info.get("host") == socket.gethostname()
        )
    try:
        _fcntl.flock(fd, _fcntl.LOCK_EX | _fcntl.LOCK_NB)
    except OSError:
        return False
    return True


@contextlib.contextmanager
def folder_lock(
    out_dir: str | os.PathLike[str],
    settings: Mapping[str, Any] | None = None,
    *,
    notify: Callable[[str], None] | None = None,
) -> Iterator[Path]:
    """Hold ``out_dir`` for this process while the block runs (``out_dir/.lstdmu.lock``).

    The lock file records the holder's pid, host, start time, command line and
    ``settings``. Another process asking for the folder gets a
    :class:`~lstdmu.errors.DataError` naming the holder. A lock left by a process that
    died (the kernel released its ``flock``) is taken over, and ``notify`` (default: a
    :class:`SweepWarning`) says so. Re-entrant in the same process. The lock file is
    removed on exit. A symlink (or anything but a regular file) at the lock's name is
    refused with a :class:`~lstdmu.errors.DataError`: nothing is written through it.
    """
    out = Path(out_dir)
    key = str(out.resolve())
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield out / LOCK_NAME
        finally:
            _HELD[key] -= 1
        return
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    while True:
        try:  # never through a symlink: it could point to any file of the user's
            fd = create_nofollow(path, "lock file")
        except OSError as exc:
            raise DataError(
                f"{out}: expected a writable output folder, cannot create its lock file "
                f"{path} ({exc.strerror or exc})"
            ) from exc
        if not _try_lock(fd):
            info = _read_lock(fd)
            os.close(fd)
            raise DataError(
                f"{out}: expected an output folder no other lstdmu process is using, got one "
                f"held by {_describe_holder(info)}. Wait for it to finish (rerunning then "
                f"resumes), or use another output folder. The lock is {path}"
            )
        try:  # the file may have been removed by its last holder between open and flock
            same = os.path.samestat(os.lstat(path), os.fstat(fd))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        previous = _read_lock(fd)
        if previous:
            state = "no longer holds it" if _pid_alive(previous.get("pid")) else "is not running"
            (notify or _notify_default)(
                f"{out}: took over the stale lock of {_describe_holder(previous)}: "
                f"that process {state}"
            )
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": list(sys.argv),
            "settings": json.loads(json.dumps(settings or {}, default=str)),
        }
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(info) + "\n").encode())
        os.fsync(fd)
        _HELD[key] = 1
        try:
            yield path
        finally:
            del _HELD[key]
            with contextlib.suppress(OSError):
                path.unlink()  # while still locked, so no one holds a removed file
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------- execution
try:  # optional: limits BLAS threads inside a process that already loaded them
    from threadpoolctl import threadpool_limits as _threadpool_limits
except ImportError:  # pragma: no cover - depends on the environment
    _threadpool_limits = None


def _normalise_rows(result: Any) -> list[dict[str, Any]]:
    if not isinstance(result, list | tuple):
        raise DataError(f"expected the task to return a list of row dicts, got {type(result)}")
    rows = []
    for i, row in enumerate(result):
        if not isinstance(row, Mapping):
            raise DataError(f"row {i}: expected a dict, got {type(row).__name__}")
        clean = {}
        for k, v in row.items():
            if not isinstance(k, str):
                raise DataError(f"row {i}: expected str column names, got {k!r}")
            if isinstance(v, np.generic):
                v = v.item()
            if v is not None and type(v) not in (str, bool, int, float):
                raise DataError(
                    f"row {i}, column {k!r}: expected str, int, float, bool or None, "
                    f"got {type(v).__name__} {v!r:.80}"
                )
            clean[k] = v
        rows.append(clean)
    return rows


def _portable_warnings(caught: list[warnings.WarningMessage]) -> list[tuple[type, str]]:
    """Distinct ``(category, message)`` of warnings caught in a worker, picklable."""
    out: list[tuple[type, str]] = []
    for w in caught:
        category = w.category
        try:
            pickle.loads(pickle.dumps(category))
        except Exception:  # a class the caller could not import
            category = UserWarning
        item = (category, str(w.message))
        if item not in out:
            out.append(item)
    return out


def _execute(
    fn: str, params_json: str, seed: int, blas_threads: int | None, portable: bool = True
) -> tuple:
    """Run one task (in a worker); never raises: returns ``("ok", rows, s, warnings)`` or an
    error. ``portable`` (another process): the task's warnings are returned, not shown."""
    start = time.perf_counter()
    try:
        func = _resolve(fn)
        limits = (
            _threadpool_limits(limits=blas_threads)
            if _threadpool_limits is not None and blas_threads is not None
            else contextlib.nullcontext()
        )
        record = warnings.catch_warnings(record=True) if portable else contextlib.nullcontext()
        with limits, record as caught:
            rows = _normalise_rows(func(json.loads(params_json), seed))
        shown = _portable_warnings(caught) if portable else []
        return ("ok", rows, time.perf_counter() - start, shown)
    except Exception as exc:  # reported with the task key by the caller
        tb = "".join(traceback.format_exception(exc))
        if portable:  # the outcome goes back to another process
            try:
                pickle.loads(pickle.dumps(exc))
            except Exception:  # an exception that does not travel between processes
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        return ("error", exc, tb)


def _raise_task_error(task: Task, exc: BaseException, tb: str | None = None) -> None:
    err = TaskError(
        f"task {task.key!r} ({task.fn}, seed {task.seed}) failed: {type(exc).__name__}: {exc}",
        key=task.key,
        fn=task.fn,
    )
    if tb:
        err.add_note(f"Traceback of the failed task {task.key!r}:\n{tb.rstrip()}")
    raise err from exc


def _serial(jobs_: list[tuple[int, Task, str]], blas_threads: int | None) -> Iterator[tuple]:
    for index, task, params_json in jobs_:
        yield index, _execute(task.fn, params_json, task.seed, blas_threads, portable=False)


def _indexed(index: int, *args: Any) -> tuple[int, tuple]:
    return index, _execute(*args)


def _exit_with_parent(parent: int, interval: float = 0.5) -> None:
    """loky worker initializer: exit when ``parent`` (the sweep's process) is gone.

    A SIGKILLed parent cannot shut its workers down; loky would keep them (and its
    resource tracker) idle for 300 s. A daemon thread polls the parent pid instead
    (``PR_SET_PDEATHSIG`` would follow the thread that started the worker, not the
    process)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="lstdmu-parent-watch", daemon=True).start()


def _joblib(
    jobs_: list[tuple[int, Task, str]], n_jobs: int, blas_threads: int | None
) -> Iterator[tuple]:
    from joblib import Parallel, delayed, parallel_config

    with parallel_config(
        backend="loky",
        inner_max_num_threads=blas_threads,
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    ):
        results = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(_indexed)(i, t.fn, p, t.seed, blas_threads) for i, t, p in jobs_
        )
        try:
            yield from results
        except BaseException:
            _shutdown_loky()  # an interrupt or an error: no worker outlives the sweep
            raise
        finally:
            with warnings.catch_warnings():  # "n tasks ... have been cancelled": on purpose
                warnings.simplefilter("ignore", UserWarning)
                results.close()  # on an error or an interrupt: abort the pending tasks


def _shutdown_loky() -> None:
    """Kill loky's reusable workers (they would otherwise idle for minutes)."""
    try:
        from joblib.externals.loky import reusable_executor
    except ImportError:  # pragma: no cover
        return
    executor = getattr(reusable_executor, "_executor", None)
    if executor is not None:
        with contextlib.suppress(Exception):
            executor.shutdown(wait=True, kill_workers=True)


def _connect(scheduler: Any, timeout: float) -> Any:
    """A ``distributed.Client`` on ``scheduler``; a DataError naming it when it does not answer."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise DataError(
            f"scheduler: expected the address of a running Dask scheduler, could not connect "
            f"to {scheduler!r} within {timeout:g} s ({type(exc).__name__}: {exc})"
        ) from exc


def _dask(
    jobs_: list[tuple[int, Task, str]], client: Any, blas_threads: int | None, own: bool
) -> Iterator[tuple]:
    """Tasks on a ``distributed.Client`` (closed at the end when ``own``)."""
    from distributed import as_completed

    from .td.distributed import WorkerLostError, _is_worker_loss

    token = uuid.uuid4().hex[:8]
    futures = {}
    lost = "while tasks were submitted"
    try:
        for i, task, params_json in jobs_:
            future = client.submit(
                _execute,
                task.fn,
                params_json,
                task.seed,
                blas_threads,
                key=f"lstdmu-{token}-{i}-{task.key}",
                pure=False,
            )
            futures[future] = i
        keys = {i: task.key for i, task, _ in jobs_}
        lost = "while tasks ran"
        for future in as_completed(list(futures)):
            index = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # the worker died, could not unpickle, ...
                if _is_worker_loss(exc):
                    lost = f"while it ran task {keys[index]!r}"
                    raise
                outcome = ("error", exc, None)
            future.release()
            yield index, outcome
    except Exception as exc:
        if not _is_worker_loss(exc):
            raise
        raise WorkerLostError(
            f"Dask: a worker died or its connection closed {lost} ({type(exc).__name__}: "
            f"{exc}); the runs finished so far are saved: run the same sweep again to "
            "resume (a task that keeps killing its worker, e.g. out of memory, needs more "
            "memory per worker)"
        ) from exc
    finally:
        if futures:
            client.cancel(list(futures))
        if own:
            client.close()


def _progress_bar(enabled: bool) -> Any:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
    )


def run_sweep(
    tasks: Sequence[Task],
    out_dir: str | os.PathLike[str],
    *,
    jobs: int = 1,
    scheduler: Any = None,
    progress: bool = True,
    description: str = "runs",
    blas_threads: int | None = 1,
    columns: Sequence[str] = (),
    notify: Callable[[str], None] | None = None,
    connect_timeout: float = 5.0,
) -> list[dict[str, Any]]:
    """Run every task not already done; return all rows of all tasks, in task order.

    ``jobs``: 1 runs in this process; > 1 (or -1 = all cores) runs in joblib/loky
    processes. ``scheduler``: address of a Dask scheduler (or a ``distributed.Client``)
    to run on instead; ``jobs`` is then ignored; ``connect_timeout`` (seconds) bounds the
    wait for it. ``progress``: show a rich progress bar on stderr (runs already done
    count as done from the start). ``blas_threads``: BLAS threads per run (``None``
    leaves them alone). ``columns``: columns every row must have (a task that returns a
    row without one fails; a run file without one is corrupt). ``notify``: receives one
    message per run file set aside as corrupt (default: a :class:`SweepWarning`). The
    folder is held with :func:`folder_lock` while the sweep runs. See the module
    docstring for the layout of ``out_dir``, integrity checks, resuming and failures.

    Raises :class:`~lstdmu.errors.DataError` for invalid tasks, an output folder that
    holds results of another config or is used by another process (before running
    anything), or a scheduler that does not answer; :class:`TaskError` when a task fails.
    """
    tasks = list(tasks)
    validate_tasks(tasks)
    if type(jobs) is not int or jobs == 0:
        raise DataError(f"jobs: expected a non-zero int (-1 = all cores), got {jobs!r}")
    if blas_threads is not None and (type(blas_threads) is not int or blas_threads < 1):
        raise DataError(f"blas_threads: expected a positive int or None, got {blas_threads!r}")
    columns = tuple(columns)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise DataError(f"out_dir: expected a folder, got the file {out_dir}")
    say = notify or _notify_default
    with folder_lock(out_dir, {"tasks": len(tasks)}, notify=notify):
        results: list[list[dict[str, Any]] | None] = [None] * len(tasks)
        pending: list[tuple[int, Task, str]] = []
        corrupt: list[tuple[Path, str]] = []
        for i, task in enumerate(tasks):
            path = run_path(out_dir, task.key)
            if os.path.lexists(path):
                verdict, value = _verify(path, task, columns)
                if verdict == "other":  # before anything is moved or run
                    raise _other_config(out_dir, path, task, value)
                if verdict == "ok":
                    results[i] = value
                    continue
                corrupt.append((path, value))
            pending.append((i, task, json.dumps(task.params)))
        for n, (path, reason) in enumerate(corrupt):
            aside = _set_aside(path)
            if n < _MAX_MESSAGES:
                say(f"run file {path} is not used: {reason}; kept aside as {aside.name}, rerun")
        if len(corrupt) > _MAX_MESSAGES:
            reasons = sorted({reason.split(" (")[0] for _, reason in corrupt[_MAX_MESSAGES:]})
            say(
                f"and {len(corrupt) - _MAX_MESSAGES} more run files in {out_dir / 'runs'} kept "
                f"aside as *.corrupt and recomputed: {'; '.join(reasons[:5])}"
            )

        client = None
        if pending and scheduler is not None:  # connect (or fail) before the progress bar
            from distributed import Client

            own = not isinstance(scheduler, Client)
            client = _connect(scheduler, connect_timeout) if own else scheduler
        with _progress_bar(progress) as bar:
            bar_task = bar.add_task(
                description, total=len(tasks), completed=len(tasks) - len(pending)
            )
            if pending:
                if client is not None:
                    stream = _dask(pending, client, blas_threads, own)
                elif jobs == 1:
                    stream = _serial(pending, blas_threads)
                else:
                    stream = _joblib(pending, jobs, blas_threads)
                try:
                    for index, outcome in stream:
                        task = tasks[index]
                        if outcome[0] != "ok":
                            _raise_task_error(task, outcome[1], outcome[2])
                        rows, elapsed = outcome[1], outcome[2]
                        for category, message in outcome[3]:  # a worker's: shown here
                            warnings.warn(message, category, stacklevel=1)
                        for r, row in enumerate(rows):
                            missing = [c for c in columns if c not in row]
                            if missing:
                                _raise_task_error(
                                    task,
                                    DataError(
                                        f"row {r}: expected the columns {list(columns)}, "
                                        f"missing {missing}"
                                    ),
                                )
                        path = run_path(out_dir, task.key)
                        results[index] = _write_run(path, task, rows, elapsed)
                        bar.advance(bar_task)
                finally:
                    stream.close()

    missing = [tasks[i].key for i, rows in enumerate(results) if rows is None]
    if missing:  # pragma: no cover - a backend that lost results
        raise LstdmuError(f"run_sweep: no result for {len(missing)} tasks, first {missing[0]!r}")
    return [row for rows in results for row in rows]  # type: ignore[union-attr]


# ----------------------------------------------------------------------------- tables
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(
    r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)",
    re.IGNORECASE,
)


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    names: set[str] = set()
    for row in rows:
        names.update(row)
    first = [c for c in TABLE_COLUMNS if c in names]
    return first + sorted(names - set(first))


def _cell(value: Any, where: str) -> str:
    if isinstance(value, np.generic):
        value = value.item()
    if value is None:
        return ""
    if type(value) is float:
        return repr(value)
    if type(value) in (str, bool, int):
        return str(value)
    raise DataError(f"{where}: expected str, int, float, bool or None, got {type(value).__name__}")


def _arrow_column(values: list[Any], name: str) -> Any:
    import pyarrow as pa

    values = [v.item() if isinstance(v, np.generic) else v for v in values]
    kinds = {type(v) for v in values if v is not None}
    if kinds == {bool}:
        return pa.array(values, pa.bool_())
    if kinds == {int}:
        if all(v is None or -(2**63) <= v < 2**63 for v in values):
            return pa.array(values, pa.int64())
    elif kinds and kinds <= {int, float}:
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else _cell(v, name) for v in values], pa.string())


def write_table(
    rows: Sequence[Mapping[str, Any]],
    path_csv: str | os.PathLike[str],
    path_parquet: str | os.PathLike[str] | None = None,
) -> list[str]:
    """Write the tidy table atomically as CSV (and Parquet if ``path_parquet`` is given).

    Columns: the union of the rows' keys, first those of ``TABLE_COLUMNS`` that are
    present (``figure, variant, x, run, seed, metric, value``), then the others sorted.
    CSV cells: floats as ``repr`` (exact round trip; ``nan``, ``inf``), ints and bools as
    ``str``, ``None`` (or a missing key) as an empty cell. Parquet column types: bool,
    int64, float64 (ints and floats mixed), else string (text, mixed types, ints beyond
    int64, cells written as in the CSV). Returns the columns.
    """
    columns = _columns(rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for i, row in enumerate(rows):
        writer.writerow([_cell(row.get(c), f"row {i}, column {c!r}") for c in columns])
    with atomic_open(Path(path_csv)) as fh:
        fh.write(buf.getvalue())
    if path_parquet is not None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({c: _arrow_column([row.get(c) for row in rows], c) for c in columns})
        with atomic_open(Path(path_parquet), "wb") as fh:
            pq.write_table(table, fh)
    return columns


def _parse_column(cells: list[str]) -> list[Any]:
    filled = [c for c in cells if c != ""]
    if filled and all(_FLOAT.fullmatch(c) for c in filled):
        return [
            None if c == "" else int(c) if _INT.fullmatch(c) else float(c)
            for c in cells  # ints stay ints, floats (written with repr) round-trip exactly
        ]
    if filled and all(c in ("True", "False") for c in filled):
        return [None if c == "" else c == "True" for c in cells]
    return [None if c == "" else c for c in cells]


def read_table(path_csv: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a table written by :func:`write_table` back into rows.

    A column whose non-empty cells all look numeric is parsed cell by cell (``int`` when
    the cell is an integer, else ``float``); one of only ``True``/``False`` as bools;
    others stay ``str``. Empty cells are ``None`` (so an empty string reads back as
    ``None``, and a text column of digits only reads back as numbers).
    """
    try:
        with open(path_csv, encoding="utf-8", newline="") as fh:
            lines = list(csv.reader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:  # not a table lstdmu wrote
        raise DataError(
            f"{path_csv}: expected a UTF-8 CSV table written by lstdmu, got one that does not "
            f"parse ({type(exc).__name__}: {exc})"
        ) from None
    if not lines:
        return []
    header, body = lines[0], lines[1:]
    for n, line in enumerate(body, start=2):
        if len(line) != len(header):
            raise DataError(f"{path_csv}, line {n}: expected {len(header)} cells, got {len(line)}")
    parsed = [_parse_column([line[j] for line in body]) for j in range(len(header))]
    return [dict(zip(header, values, strict=True)) for values in zip(*parsed, strict=True)]


# ----------------------------------------------------------------------------- demo task
def _demo_task(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """A small seeded NumPy run, for the tests and for smoke checks of a cluster.

    params (all optional): ``n`` (size of the linear system, 30), ``figure``, ``variant``,
    ``x``, ``run`` (copied into the rows), ``sleep`` (seconds), ``fail`` (raise),
    ``calls_dir`` (a folder where each call leaves a file, to count calls across
    processes), ``env`` (names of environment variables reported as extra rows),
    ``after`` (``[folder, n]``: first wait, at most a minute, until ``folder`` holds ``n``
    run files: an order across worker processes that no sleep guarantees under load),
    ``warn`` (a message raised as an :class:`~lstdmu.errors.LstdmuWarning`), ``exit``
    (end the process at once, as a worker killed by the system).
    """
    if params.get("exit"):
        os._exit(70)
    if params.get("warn"):
        from .errors import LstdmuWarning

        warnings.warn(str(params["warn"]), LstdmuWarning, stacklevel=2)
    if params.get("calls_dir"):
        Path(params["calls_dir"]).mkdir(parents=True, exist_ok=True)
        Path(params["calls_dir"], f"{seed}-{os.getpid()}-{uuid.uuid4().hex}").touch()
    if params.get("after"):
        folder, n = Path(params["after"][0]), int(params["after"][1])
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            done = [p for p in folder.rglob("*.json") if not p.name.startswith(".")]
            if len(done) >= n:
                break
            time.sleep(0.01)
    if params.get("sleep"):
        time.sleep(float(params["sleep"]))
    if params.get("fail"):
        raise RuntimeError(f"demo task asked to fail (seed {seed})")
    rng = np.random.default_rng(seed)
    n = int(params.get("n", 30))
    a = rng.standard_normal((n, n))
    b = rng.standard_normal(n)
    sol = np.linalg.solve(a @ a.T + n * np.eye(n), b)
    metrics: list[tuple[str, Any]] = [
        ("norm", float(np.linalg.norm(sol))),
        ("mean", float(sol.mean())),
        ("max_abs", float(np.abs(sol).max())),
        ("draws", int(rng.integers(0, 2**62))),
        ("third", math.fsum(sol.tolist()) / 3.0),
    ]
    metrics += [(f"env:{name}", os.environ.get(name)) for name in params.get("env", ())]
    base = {k: params.get(k, d) for k, d in (("figure", "demo"), ("variant", "demo"))}
    base |= {"x": params.get("x", 0), "run": params.get("run", 0), "seed": seed}
    return [base | {"metric": m, "value": v} for m, v in metrics]
