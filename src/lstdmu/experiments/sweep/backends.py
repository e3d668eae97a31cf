"""Where the tasks run: in this process, in joblib's loky processes, or on a Dask cluster.

Each backend yields ``(index, outcome)`` pairs as tasks finish; :func:`_execute` makes the
outcome of one task (``("ok", rows, seconds, warnings)`` or ``("error", exc, traceback)``).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import time
import traceback
import uuid
import warnings
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from ...errors import DataError
from .tasks import Task, _resolve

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

    from ...td.distributed import WorkerLostError, is_worker_loss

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
                if is_worker_loss(exc):
                    lost = f"while it ran task {keys[index]!r}"
                    raise
                outcome = ("error", exc, None)
            future.release()
            yield index, outcome
    except Exception as exc:
        if not is_worker_loss(exc):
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
