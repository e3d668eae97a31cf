"""BLAS threads by problem size: one thread below :data:`BLAS_PARALLEL_MIN_SIZE` unknowns.

On a shared machine a multithreaded BLAS spins on cores other processes hold: measured on
the project's 2-core machine at load 9-12 (``python -m benchmarks.blas_threads``,
``benchmarks/RESULTS.md``), 2 OpenBLAS threads against 1 made a 150x150 LU + solve 400x
slower and a 300-column Gram product 7.6x, and still lost 1.05-1.7x on LU up to
3000x3000 (1.1-1.3x on GEMM). Below that size the possible gain on an idle machine is
small against what a busy one costs, so :func:`blas_threads_for` runs smaller problems
on one thread; from it on the threads are left as the process has them (the default,
``OPENBLAS_NUM_THREADS``, or a caller's ``threadpoolctl`` limit). It never raises the
count, and one thread is what :func:`lstdmu.experiments.sweep.run_sweep` gives each run anyway.

Every LSTD system (its sums, its solve) and so every LSPI iteration, estimator and
apprenticeship step goes through it (:mod:`lstdmu.td.statistics`). Results agree across
thread counts to rounding (BLAS may sum in another order), not bit for bit.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["BLAS_PARALLEL_MIN_SIZE", "blas_threads_for"]

BLAS_PARALLEL_MIN_SIZE = 3000
"""Unknowns (the columns of the LSTD system) from which BLAS keeps its threads."""

_lock = threading.Lock()
_state: dict[str, Any] = {"libs": None, "depth": 0, "saved": []}


def _blas_libs() -> list[Any]:
    """The BLAS libraries loaded (found once, after numpy and scipy.linalg have loaded
    theirs); empty without threadpoolctl."""
    if _state["libs"] is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - a dependency; tolerated when missing
            _state["libs"] = []
        else:
            import scipy.linalg  # noqa: F401  (loads scipy's BLAS, to be found with numpy's)

            _state["libs"] = list(ThreadpoolController().select(user_api="blas").lib_controllers)
    return _state["libs"]


@contextmanager
def blas_threads_for(n: int | None) -> Iterator[None]:
    """One BLAS thread inside the block when ``n`` (unknowns; None: not known) is below
    :data:`BLAS_PARALLEL_MIN_SIZE`; otherwise the threads as they are. Nested and
    thread-safe: the first limiting entry sets one thread, the last exit restores."""
    if n is not None and n >= BLAS_PARALLEL_MIN_SIZE:
        yield
        return
    with _lock:
        if _state["depth"] == 0:
            libs = _blas_libs()
            _state["saved"] = [(lib, lib.get_num_threads()) for lib in libs]
            for lib, threads in _state["saved"]:
                if threads != 1:
                    lib.set_num_threads(1)
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                for lib, threads in _state["saved"]:
                    if threads != 1:
                        lib.set_num_threads(threads)
                _state["saved"] = []
