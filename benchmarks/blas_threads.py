"""BLAS threads by problem size: LU + solve and GEMM with 1 and 2 threads.

    python -m benchmarks.blas_threads [--sizes 50,100,...] [--budget 0.5] [--api N]

For each size ``n``: ``scipy.linalg.lu_factor`` + ``lu_solve`` of an ``n x n`` system with
``n`` right-hand sides (the LSTD solve ``A Xi = B``), and the GEMM ``X^T X`` of a
``(4 n) x n`` block (a Gram product), each timed with 1 and 2 OpenBLAS threads
(``threadpoolctl``) in turn, round robin, so that the machine's load hits both alike.
Prints medians and the ratio 2 threads / 1 thread; the sizes where 2 threads lose is what
``lstdmu.threads.BLAS_PARALLEL_MIN_SIZE`` is chosen from (see ``benchmarks/RESULTS.md``).

``--api N``: the Python API with the process's default BLAS threads, ``lstdmu.lspi`` on
``N`` pendulum-shaped transitions (the paper's 30 state-action features) and on the
GridWorld (100), as the library runs it (one thread below the threshold) and with the
threshold set to 0 (the threads left as they are, as before), interleaved.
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


def api(n: int, repeats: int) -> None:
    from threadpoolctl import threadpool_info

    import lstdmu
    import lstdmu.threads as threads
    from benchmarks._common import (
        gridworld_chunk,
        gridworld_features,
        gridworld_reward,
        pendulum_chunk,
        pendulum_features,
        pendulum_reward,
    )

    print(f"BLAS threads of the process: {[i['num_threads'] for i in threadpool_info()]}")
    problems = {
        "pendulum": (pendulum_chunk(n, 0), pendulum_features()[1], pendulum_reward),
        "gridworld": (gridworld_chunk(n, 0), gridworld_features()[1], gridworld_reward),
    }
    for name, (data, psi_sa, reward) in problems.items():
        prepared = lstdmu.prepare(data, psi_sa)

        def run(threshold: int, prepared=prepared, psi_sa=psi_sa, reward=reward) -> None:
            threads.BLAS_PARALLEL_MIN_SIZE = threshold
            lstdmu.lspi(prepared, reward, psi_sa, gamma=0.9, eps=0.0, max_iter=5)

        saved = threads.BLAS_PARALLEL_MIN_SIZE
        times: dict[str, list[float]] = {"by size": [], "default": []}
        try:
            for _ in range(repeats):
                for label, threshold in (("by size", saved), ("default", 0)):
                    t0 = time.perf_counter()
                    run(threshold)
                    times[label].append(time.perf_counter() - t0)
        finally:
            threads.BLAS_PARALLEL_MIN_SIZE = saved
        med = {k: float(np.median(v)) for k, v in times.items()}
        top = {k: float(np.max(v)) for k, v in times.items()}
        print(
            f"lspi, {name}, {n} transitions, {psi_sa.n_features} features, 5 iterations: "
            f"by size median {med['by size'] * 1e3:.1f} ms (max {top['by size'] * 1e3:.1f}), "
            f"threads as they are {med['default'] * 1e3:.1f} ms (max {top['default'] * 1e3:.1f})"
            f", ratio of medians {med['by size'] / med['default']:.3f}, of totals "
            f"{sum(times['by size']) / sum(times['default']):.3f}",
            flush=True,
        )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--budget", type=float, default=0.5, help="seconds per size and kernel")
    ap.add_argument("--api", type=int, default=None, help="transitions of the API benchmark")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"load before: {os.getloadavg()}")
    if args.api:
        api(args.api, 31)
        print(f"load after: {os.getloadavg()}")
        return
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
