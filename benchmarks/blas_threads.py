"""BLAS threads by problem size: LU + solve and GEMM with 1 and 2 threads.

    python -m benchmarks.blas_threads [--sizes 50,100,...] [--budget 0.5]

For each size ``n``: ``scipy.linalg.lu_factor`` + ``lu_solve`` of an ``n x n`` system with
``n`` right-hand sides (the LSTD solve ``A Xi = B``), and the GEMM ``X^T X`` of a
``(4 n) x n`` block (a Gram product), each timed with 1 and 2 OpenBLAS threads
(``threadpoolctl``) in turn, round robin, so that the machine's load hits both alike.
Prints medians and the ratio 2 threads / 1 thread; the sizes where 2 threads lose is what
``lstdmu.threads.BLAS_PARALLEL_MIN_SIZE`` is chosen from (see ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import argparse
import gc
import os
import time

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

SIZES = (50, 100, 150, 200, 300, 500, 750, 1000, 1500, 2000, 3000)


def _lu(a: np.ndarray, b: np.ndarray) -> None:
    lu, piv = sla.lu_factor(a, check_finite=False)
    sla.lu_solve((lu, piv), b, check_finite=False)


def _gemm(x: np.ndarray) -> None:
    x.T @ x


def _medians(fn, budget: float) -> dict[int, float]:
    """Median time of ``fn`` with 1 and 2 threads, alternated, within about ``budget`` s."""
    with threadpool_limits(1):
        fn()  # warm-up
        t0 = time.perf_counter()
        fn()
        one = time.perf_counter() - t0
    repeats = int(min(max(budget / max(one, 1e-6) / 2, 3), 51))
    times: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeats):
        for threads in (1, 2):
            with threadpool_limits(threads):
                gc.collect()
                t0 = time.perf_counter()
                fn()
                times[threads].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--budget", type=float, default=0.5, help="seconds per size and kernel")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"load before: {os.getloadavg()}")
    print("| n | LU+solve 1 thr (ms) | 2 thr (ms) | 2/1 | GEMM 1 thr (ms) | 2 thr (ms) | 2/1 |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for n in (int(s) for s in args.sizes.split(",")):
        a = rng.normal(size=(n, n)) + n * np.eye(n)
        b = rng.normal(size=(n, n))
        x = rng.normal(size=(4 * n, n))
        lu = _medians(lambda a=a, b=b: _lu(a, b), args.budget)
        mm = _medians(lambda x=x: _gemm(x), args.budget)
        print(
            f"| {n} | {lu[1] * 1e3:.2f} | {lu[2] * 1e3:.2f} | {lu[2] / lu[1]:.2f} "
            f"| {mm[1] * 1e3:.2f} | {mm[2] * 1e3:.2f} | {mm[2] / mm[1]:.2f} |",
            flush=True,
        )
    print(f"load after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
