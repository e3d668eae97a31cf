"""BLAS threads by problem size (lstdmu.threads): one thread for small systems, restored."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from threadpoolctl import threadpool_info, threadpool_limits

import lstdmu
from lstdmu.features import StateAction, Tabular
from lstdmu.td import statistics
from lstdmu.threads import BLAS_PARALLEL_MIN_SIZE, blas_threads_for

from .helpers import grid_data, grid_reward

_WATCHED: set[str] = set()  # the BLAS libraries the fixture could set to 2 threads


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["filepath"] in _WATCHED]


@pytest.fixture
def two_threads():
    """BLAS at 2 threads (the test suite may run with OPENBLAS_NUM_THREADS=1); watched are
    the libraries that took 2 (another package's single-threaded BLAS may be loaded too)."""
    with threadpool_limits(2, user_api="blas"):
        _WATCHED.clear()
        _WATCHED.update(
            i["filepath"]
            for i in threadpool_info()
            if i["user_api"] == "blas" and i["num_threads"] == 2
        )
        if not _WATCHED:
            pytest.skip("this BLAS cannot run 2 threads here")
        yield


def test_small_problems_run_on_one_thread_and_the_count_is_restored(two_threads):
    with blas_threads_for(150):
        assert _blas_threads() and set(_blas_threads()) == {1}
        with blas_threads_for(10):  # nested: still one, and the outer exit restores
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {1}
    assert min(_blas_threads()) == 2


def test_unknown_size_counts_as_small(two_threads):
    with blas_threads_for(None):
        assert set(_blas_threads()) == {1}
    assert min(_blas_threads()) == 2


def test_large_problems_keep_the_threads(two_threads):
    with blas_threads_for(BLAS_PARALLEL_MIN_SIZE):
        assert min(_blas_threads()) == 2


def test_restored_after_an_exception(two_threads):
    with pytest.raises(RuntimeError), blas_threads_for(5):
        raise RuntimeError("inside")
    assert min(_blas_threads()) == 2


def test_lstd_and_lspi_factor_and_sum_on_one_thread(two_threads, monkeypatch):
    """The LSTD solve and the LSTD-Q sums of a small problem see one BLAS thread, whatever
    the process has; the results are those of a 1-thread process (the same solve)."""
    seen = []
    real_getrf, real_cross = scipy.linalg.lapack.dgetrf, statistics.cross

    def getrf(a, *args, **kwargs):
        seen.append(("getrf", tuple(_blas_threads())))
        return real_getrf(a, *args, **kwargs)

    def cross(*args, **kwargs):
        seen.append(("cross", tuple(_blas_threads())))
        return real_cross(*args, **kwargs)

    monkeypatch.setattr(scipy.linalg.lapack, "dgetrf", getrf)
    monkeypatch.setattr(statistics, "cross", cross)
    data = grid_data(2_000, seed=1)
    psi_sa = StateAction(Tabular(25), 4)
    res = lstdmu.lspi(data, grid_reward, psi_sa, gamma=0.9)
    assert {name for name, _ in seen} == {"getrf", "cross"}
    assert all(set(threads) == {1} for _, threads in seen)
    assert min(_blas_threads()) == 2  # restored after
    with threadpool_limits(1, user_api="blas"):
        ref = lstdmu.lspi(data, grid_reward, psi_sa, gamma=0.9)
    np.testing.assert_array_equal(res.weights, ref.weights)
