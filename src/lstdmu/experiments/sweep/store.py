"""The run files of a sweep, one per task: written atomically, verified, set aside when bad."""

from __future__ import annotations

import json
import math
import os
import stat
import warnings
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..._atomic import atomic_open
from ..._json import loads_limited
from ..._lock import SweepWarning
from ...errors import DataError
from .tasks import Task, _canonical, _sha256, config_hash

__all__ = ["run_path"]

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


def run_path(out_dir: str | os.PathLike[str], key: str) -> Path:
    """The run file of ``key`` in ``out_dir``: ``out_dir/runs/<key>.json``."""
    *folders, name = key.split("/")
    return Path(out_dir, "runs", *folders, name + ".json")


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


def _load_done(
    tasks: Sequence[Task], out_dir: Path, columns: Sequence[str], say: Callable[[str], None]
) -> tuple[list[list[dict[str, Any]] | None], list[tuple[int, Task, str]]]:
    """The rows of the tasks already done (``None`` for the others), and the pending tasks as
    ``(index, task, params_json)``. Bad run files are set aside (one message each to ``say``);
    a run file of another config raises before anything is moved."""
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
    return results, pending
