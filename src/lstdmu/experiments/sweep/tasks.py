"""The tasks of a sweep: :class:`Task`, their validation, and the hash of a task's config."""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ...errors import DataError, LstdmuError

__all__ = ["Task", "TaskError", "config_hash", "validate_tasks"]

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


class TaskError(LstdmuError, RuntimeError):
    """A task of a sweep raised; ``key`` names it and ``__cause__`` is the original error."""

    def __init__(self, message: str, key: str = "", fn: str = "") -> None:
        super().__init__(message)
        self.key = key
        self.fn = fn

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.key, self.fn))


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


def _sha256(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def config_hash(fn: str, params: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``{"fn": fn, "params": params}``: a task's config."""
    return _sha256({"fn": fn, "params": json.loads(json.dumps(params))})
