"""Running a sweep: :func:`run_sweep` ties the tasks, the store, the lock and the backends."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..._lock import folder_lock
from ...errors import DataError, LstdmuError
from .backends import _connect, _dask, _joblib, _serial
from .progress import _progress_bar
from .store import _load_done, _notify_default, _write_run, run_path
from .tasks import Task, TaskError, validate_tasks

__all__ = ["run_sweep"]


def _raise_task_error(task: Task, exc: BaseException, tb: str | None = None) -> None:
    err = TaskError(
        f"task {task.key!r} ({task.fn}, seed {task.seed}) failed: {type(exc).__name__}: {exc}",
        key=task.key,
        fn=task.fn,
    )
    if tb:
        err.add_note(f"Traceback of the failed task {task.key!r}:\n{tb.rstrip()}")
    raise err from exc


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
    folder is held with :func:`folder_lock` while the sweep runs. See
    :mod:`lstdmu.experiments.sweep` for the layout of ``out_dir``, integrity checks, resuming
    and failures.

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
        results, pending = _load_done(tasks, out_dir, columns, say)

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
