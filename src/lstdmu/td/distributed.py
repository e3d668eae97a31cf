"""LSTD statistics sharded over a Dask cluster (extra ``lstd-mu[dask]``).

The matrices of every LSTD system are sums over transitions, so a dataset split
into partitions gives, partition by partition, pieces ``A_i`` and ``B_i`` (computed
by :func:`lstdmu.td.statistics.lstd_statistics`, the implementation behind every
serial estimator too) that add up to ``A`` and ``B``. Here each partition's
pieces are computed by a task on the worker that holds the partition (Dask places
a task where its input future lives), only the small ``q x q`` and ``q x p``
matrices travel, and the client adds them in partition order and solves. The
result equals the single-process one on the partitions joined in order (to
rounding: about 1e-15 relative in ``A`` and ``B``), start states included.

Partitions may be

- ``distributed.Future`` objects (data already on the workers, e.g. from
  ``client.submit(load, ...)`` or ``client.scatter``), each giving ``Transitions``
  or an iterable of them;
- ``dask.delayed`` objects producing them (computed once, kept on the workers);
- file paths (``.npz`` / Parquet), read on the workers in chunks with
  :func:`lstdmu.io.read_chunks` (the files must be visible to every worker);
- in-memory ``Transitions``, scattered to the workers first.

:func:`lspi_distributed` runs LSPI with, at every iteration, one task per
partition computing that partition's ``A`` for the current greedy policy; with
``persist=True`` (default) each partition's policy-independent part (features,
Gram matrix) is computed once and kept in the worker's memory, as
:func:`lstdmu.prepare` does in one process; with ``persist=False`` partitions (file
paths) are streamed again at each iteration, so worker memory stays at one chunk.

Worker processes: Dask's nanny starts them with ``MALLOC_TRIM_THRESHOLD_=65536``,
which turns off glibc's dynamic mmap threshold: every temporary array above
128 KiB is then mapped and page-faulted afresh, which makes these estimators (many
cache-sized temporaries) 2-2.5x slower on the workers than in a plain process.
Start the cluster under :func:`worker_config` to restore heap reuse::

    with dask.config.set(lstdmu.td.distributed.worker_config()):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1)
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from ..data import Transitions, iter_chunks
from ..errors import DataError, LstdmuError
from ..features.maps import FeatureMap, StateAction, as_feature_map, known_n_features
from ..policies.base import GreedyPolicy
from .lspi import LSPIResult, check_lspi_params, lspi_iterations
from .lstd import (
    FeatureExpectation,
    QEstimate,
    StateActionFeatureExpectation,
    ValueEstimate,
    from_statistics,
)
from .statistics import (
    LSTDStatistics,
    PreparedData,
    Reward,
    check_params,
    check_state_action,
    feature_targets,
    lstd_statistics,
    prepare,
    reward_targets,
    state_map,
)

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "WORKER_ENVIRONMENT",
    "WorkerLostError",
    "lspi_distributed",
    "lstd_distributed",
    "lstd_mu_distributed",
    "lstd_mu_q_distributed",
    "lstd_q_distributed",
    "statistics_distributed",
    "worker_config",
]

DEFAULT_CHUNK_SIZE = 1 << 16  # transitions per chunk when a worker reads a file

Partition = Any  # Future | Delayed | str | os.PathLike | Transitions

# glibc: temporaries up to 32 MiB come from the heap (reused), not from fresh mappings
WORKER_ENVIRONMENT = {"MALLOC_MMAP_THRESHOLD_": 1 << 25}


def worker_config() -> dict[str, Any]:
    """Dask configuration adding :data:`WORKER_ENVIRONMENT` to the environment the nanny
    gives new worker processes; pass it to ``dask.config.set`` around the cluster's start."""
    return {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in WORKER_ENVIRONMENT.items()}


# ----------------------------------------------------------- on the workers
def _load(part: Any, chunk_size: int) -> Any:
    """A partition as a data source: a file path is read in chunks, anything else is data."""
    if isinstance(part, str | os.PathLike):
        from ..io import read_chunks

        return read_chunks(part, chunk_size)
    return part


def _partition_statistics(
    part: Any,
    psi: Any,
    targets: FeatureMap | None,
    gamma: float,
    policy: Any,
    truncation_as_terminal: bool,
    chunk_size: int,
    with_b: bool,
) -> LSTDStatistics:
    return lstd_statistics(
        _load(part, chunk_size),
        targets,
        psi,
        gamma=gamma,
        policy=policy,
        truncation_as_terminal=truncation_as_terminal,
        with_b=with_b,
    )


def _first_observation(part: Any, chunk_size: int) -> np.ndarray:
    return next(iter_chunks(_load(part, chunk_size))).observations[:1]


def _prepare_partition(
    part: Any, psi_sa: StateAction, truncation_as_terminal: bool, chunk_size: int
) -> PreparedData:
    return prepare(_load(part, chunk_size), psi_sa, truncation_as_terminal=truncation_as_terminal)


def _lspi_partition(
    part: Any,
    weights: np.ndarray | None,
    policy: Any,
    psi_sa: StateAction,
    targets: FeatureMap | None,
    gamma: float,
    truncation_as_terminal: bool,
    chunk_size: int,
    with_b: bool,
) -> LSTDStatistics:
    """One partition's share of an LSPI iteration: the greedy policy in ``weights`` (or
    ``policy``) is rebuilt on the worker's own copy of the basis, the one the prepared
    partition was made with, so the prepared features are reused."""
    if isinstance(part, PreparedData):
        psi_sa = part.psi_sa
    else:
        part = _load(part, chunk_size)
    pol = GreedyPolicy(weights, psi_sa) if policy is None else policy
    return lstd_statistics(
        part,
        targets,
        psi_sa,
        gamma=gamma,
        policy=pol,
        truncation_as_terminal=truncation_as_terminal,
        with_b=with_b,
    )


# --------------------------------------------------------------- on the client
def _futures(client: Any, partitions: Sequence[Partition]) -> list[Any]:
    """Futures (or file paths) for the partitions, in order; data is never pulled to the client."""
    from dask import is_dask_collection
    from distributed import Future

    if isinstance(partitions, Transitions | str | os.PathLike) or not isinstance(
        partitions, Sequence
    ):
        raise DataError(
            "partitions: expected a list of futures, delayed objects, file paths or Transitions, "
            f"got {type(partitions).__name__}"
        )
    if len(partitions) == 0:
        raise DataError("partitions: expected at least one partition, got none")
    out: list[Any] = [None] * len(partitions)
    to_scatter: list[int] = []
    for i, part in enumerate(partitions):
        if isinstance(part, Future):
            out[i] = part
        elif is_dask_collection(part):
            out[i] = client.compute(part)
        elif isinstance(part, str | os.PathLike):
            out[i] = os.fspath(part)
        elif isinstance(part, Transitions):
            to_scatter.append(i)
        else:
            raise DataError(
                f"partitions[{i}]: expected a distributed.Future, a dask.delayed object, a file "
                f"path or Transitions, got {type(part).__name__}"
            )
    if to_scatter:
        with _worker_loss("while in-memory Transitions were scattered to it"):
            scattered = client.scatter([partitions[i] for i in to_scatter])
        for i, fut in zip(to_scatter, scattered, strict=True):
            out[i] = fut
    return out


class WorkerLostError(LstdmuError):
    """A worker holding scattered data died: that data is gone from the cluster."""


_ADVICE = "Pass file paths or dask.delayed loads as partitions: the cluster can recompute those"


def is_worker_loss(exc: BaseException) -> bool:
    """distributed's errors for a worker gone: a closed connection, a task whose workers
    kept dying, a future cancelled or forgotten with its data."""
    from distributed import KilledWorker
    from distributed.comm.core import CommClosedError

    return (
        isinstance(exc, CommClosedError | KilledWorker)
        or "Cancelled" in type(exc).__name__
        or "forgotten" in str(exc)
    )


@contextlib.contextmanager
def _worker_loss(when: str) -> Iterator[None]:
    """A lost worker as :class:`WorkerLostError` with advice; other errors unchanged."""
    try:
        yield
    except Exception as exc:
        if not is_worker_loss(exc):
            raise
        raise WorkerLostError(
            f"Dask: a worker died or its connection closed {when} ({type(exc).__name__}: "
            f"{exc}); data it held (in-memory Transitions or futures) are gone. {_ADVICE}"
        ) from exc


def _sum(client: Any, futures: list[Any]) -> LSTDStatistics:
    """Gather the partitions' statistics (small matrices) and add them in partition order."""
    with _worker_loss("while the partitions' statistics were computed"):
        parts = client.gather(futures)
    return LSTDStatistics.total(parts)


def statistics_distributed(
    client: Any,
    partitions: Sequence[Partition],
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray] | None,
    psi: FeatureMap | StateAction | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    policy: Any = None,
    truncation_as_terminal: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    with_b: bool = True,
) -> LSTDStatistics:
    """:func:`lstdmu.td.statistics.lstd_statistics` over partitions, one task per partition.

    Parameters
    ----------
    client : distributed.Client
    partitions : list of futures, delayed objects, file paths or Transitions
    phi, psi, gamma, policy, truncation_as_terminal, with_b
        As in :func:`lstdmu.td.statistics.lstd_statistics`.
    chunk_size : int
        Transitions per chunk when a worker reads a file.
    """
    gamma, _ = check_params(gamma, 0.0)
    targets = None if phi is None else as_feature_map(phi)
    parts = _futures(client, partitions)
    futures = client.map(
        _partition_statistics,
        parts,
        psi=psi,
        targets=targets,
        gamma=gamma,
        policy=policy,
        truncation_as_terminal=bool(truncation_as_terminal),
        chunk_size=int(chunk_size),
        with_b=with_b,
        pure=False,
    )
    return _sum(client, futures)


def _estimate(
    client: Any,
    partitions: Sequence[Partition],
    targets: FeatureMap | None,
    psi: FeatureMap | StateAction,
    *,
    gamma: float,
    ridge: float,
    policy: Any,
    scalar: bool,
    truncation_as_terminal: bool,
    chunk_size: int,
) -> Any:
    """The four estimators' one body: statistics over the partitions, then the solve."""
    gamma, ridge = check_params(gamma, ridge)
    stats = statistics_distributed(
        client,
        partitions,
        targets,
        psi,
        gamma=gamma,
        policy=policy,
        truncation_as_terminal=truncation_as_terminal,
        chunk_size=chunk_size,
    )
    return from_statistics(stats, psi, gamma=gamma, ridge=ridge, policy=policy, scalar=scalar)


def lstd_mu_distributed(
    client: Any,
    partitions: Sequence[Partition],
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    psi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> FeatureExpectation:
    """:func:`lstdmu.lstd_mu` over partitions held by (or read on) the workers."""
    return _estimate(
        client, partitions, feature_targets(phi), state_map("psi", psi), gamma=gamma,
        ridge=ridge, policy=None, scalar=False, truncation_as_terminal=truncation_as_terminal,
        chunk_size=chunk_size,
    )


def lstd_distributed(
    client: Any,
    partitions: Sequence[Partition],
    reward: Reward,
    psi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> ValueEstimate:
    """:func:`lstdmu.lstd` over partitions held by (or read on) the workers."""
    return _estimate(
        client, partitions, reward_targets(reward), state_map("psi", psi), gamma=gamma,
        ridge=ridge, policy=None, scalar=True, truncation_as_terminal=truncation_as_terminal,
        chunk_size=chunk_size,
    )


def lstd_mu_q_distributed(
    client: Any,
    partitions: Sequence[Partition],
    policy: Any,
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> StateActionFeatureExpectation:
    """:func:`lstdmu.lstd_mu_q` over partitions held by (or read on) the workers."""
    return _estimate(
        client, partitions, feature_targets(phi), check_state_action(psi_sa), gamma=gamma,
        ridge=ridge, policy=policy, scalar=False, truncation_as_terminal=truncation_as_terminal,
        chunk_size=chunk_size,
    )


def lstd_q_distributed(
    client: Any,
    partitions: Sequence[Partition],
    policy: Any,
    reward: Reward,
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> QEstimate:
    """:func:`lstdmu.lstd_q` over partitions held by (or read on) the workers."""
    return _estimate(
        client, partitions, reward_targets(reward), check_state_action(psi_sa), gamma=gamma,
        ridge=ridge, policy=policy, scalar=True, truncation_as_terminal=truncation_as_terminal,
        chunk_size=chunk_size,
    )


def lspi_distributed(
    client: Any,
    partitions: Sequence[Partition],
    reward: Reward,
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    eps: float = 0.1,
    max_iter: int = 20,
    initial_policy: Any = None,
    truncation_as_terminal: bool = False,
    persist: bool = True,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    stop: str = "relative",
) -> LSPIResult:
    """:func:`lstdmu.lspi` with every iteration's statistics mapped over the partitions.

    Per iteration, each worker computes its partitions' ``A`` for the current greedy
    policy (only its weights travel), the client adds them and solves; ``B`` is
    computed once, in the first iteration. Same stopping rule and result as
    :func:`lstdmu.lspi` on the partitions joined in order.

    Parameters
    ----------
    persist : bool
        Keep each partition's prepared features and Gram matrix in the workers' memory
        across iterations (fast; memory of :func:`lstdmu.prepare` on each worker). False:
        read and prepare every partition again at each iteration (file paths: memory of
        one chunk).
    Other parameters
        As in :func:`lstdmu.lspi` and :func:`statistics_distributed`.
    """
    gamma, ridge = check_params(gamma, ridge)
    psi_sa = check_state_action(psi_sa)
    check_lspi_params(eps, max_iter, stop)
    targets = reward_targets(reward)
    tat = bool(truncation_as_terminal)
    parts = _futures(client, partitions)
    if known_n_features(psi_sa) is None:  # a plain callable basis: its width from the data
        with _worker_loss("while the first observation was read"):
            first = client.submit(_first_observation, parts[0], int(chunk_size)).result()
        psi_sa.base.probe(first)
    prepared = None
    if persist:
        prepared = client.map(
            _prepare_partition,
            parts,
            psi_sa=psi_sa,
            truncation_as_terminal=tat,
            chunk_size=int(chunk_size),
            pure=False,
        )
    sources = parts if prepared is None else prepared

    def statistics(w: np.ndarray, policy: Any, with_b: bool) -> LSTDStatistics:
        # only the weights (or the first policy) travel; greedy policies are rebuilt there
        futures = client.map(
            _lspi_partition,
            sources,
            weights=w,
            policy=policy,
            psi_sa=psi_sa,
            targets=targets,
            gamma=gamma,
            truncation_as_terminal=tat,
            chunk_size=int(chunk_size),
            with_b=with_b,
            pure=False,
        )
        return _sum(client, futures)

    try:
        return lspi_iterations(
            statistics,
            psi_sa,
            ridge=ridge,
            eps=eps,
            max_iter=max_iter,
            initial_policy=initial_policy,
            stop=stop,
        )
    finally:
        if prepared is not None:
            client.cancel(prepared)
