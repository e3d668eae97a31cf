"""Sharded over Dask: 2 worker processes against one process, on the same partitions.

The partitions (pendulum transitions, :func:`benchmarks._common.pendulum_chunk`) are
generated on the workers, where they stay; the single-process baseline generates the
same partitions in this process and passes them to the serial estimator as chunks.
Timed: ``lstd_mu`` (features + statistics + solve) and LSPI with a fixed number of
iterations (``eps=0``), which includes preparing the features once (``persist=True``
on the workers, :func:`lstdmu.prepare` in one process). The worker processes run
BLAS on one thread each (Dask's nanny sets ``OMP_NUM_THREADS=1`` and the like);
the single process uses BLAS as configured. The cluster is started under
:func:`lstdmu.td.distributed.worker_config` (without it, Dask's
``MALLOC_TRIM_THRESHOLD_`` makes every task 2-2.5x slower; see that module).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._common import (
    GAMMA,
    interleaved_medians,
    pendulum_chunk,
    pendulum_features,
    pendulum_reward,
)

LSPI_ITERATIONS = 3


@dataclass
class Speedup:
    estimator: str
    n: int
    partitions: int
    serial: float
    distributed: float
    rel_diff: float
    runs: int

    @property
    def speedup(self) -> float:
        return self.serial / self.distributed


def _sizes(n: int, partitions: int) -> list[int]:
    base = n // partitions
    return [base] * (partitions - 1) + [n - base * (partitions - 1)]


def run(n: int, partitions: int, runs: int) -> list[Speedup]:
    import cloudpickle
    import dask
    from distributed import Client, LocalCluster, wait

    from lstdmu import lspi, lstd_mu, prepare
    from lstdmu.td.distributed import lspi_distributed, lstd_mu_distributed, worker_config

    from . import _common

    cloudpickle.register_pickle_by_value(_common)  # workers need not import benchmarks
    f, sa = pendulum_features()
    sizes = _sizes(n, partitions)
    seeds = [(5, i) for i in range(partitions)]
    local = [pendulum_chunk(m, s) for m, s in zip(sizes, seeds, strict=True)]
    with dask.config.set(worker_config()):  # heap reuse in the workers (see lstdmu.td.distributed)
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    client = Client(cluster)
    try:
        futures = client.map(pendulum_chunk, sizes, seeds, pure=False)
        wait(futures)
        kw = dict(gamma=GAMMA, eps=0.0, max_iter=LSPI_ITERATIONS)

        def serial_mu():
            return lstd_mu(local, f, f, gamma=GAMMA)

        def dist_mu():
            return lstd_mu_distributed(client, futures, f, f, gamma=GAMMA)

        def serial_lspi():
            return lspi(prepare(local, sa), pendulum_reward, sa, **kw)

        def dist_lspi():
            return lspi_distributed(client, futures, pendulum_reward, sa, **kw)

        out = []
        for name, s_fn, d_fn in (("lstd_mu", serial_mu, dist_mu), ("lspi", serial_lspi, dist_lspi)):
            s_res, d_res = s_fn(), d_fn()
            rel = float(np.abs(d_res.weights - s_res.weights).max() / np.abs(s_res.weights).max())
            med = interleaved_medians({"serial": s_fn, "dask": d_fn}, runs, warmup=False)
            ts, td = med["serial"], med["dask"]
            label = name if name == "lstd_mu" else f"lspi ({LSPI_ITERATIONS} iterations)"
            out.append(Speedup(label, n, partitions, ts, td, rel, runs))
        return out
    finally:
        client.close()
        cluster.close()
