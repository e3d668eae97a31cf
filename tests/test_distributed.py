"""LSTD statistics sharded over Dask: equal to the single-process result (1e-10 relative).

One ``LocalCluster`` (2 worker processes, one thread each) serves the whole module
and is closed at the end. Partitions are generated on the workers (futures), made
by ``dask.delayed``, read from files on the workers, or scattered from memory.
"""

from __future__ import annotations

import contextlib
import sys

import numpy as np
import pytest

pytest.importorskip("distributed")
import cloudpickle  # noqa: E402  (installed with distributed)
import dask  # noqa: E402
from distributed import Client, LocalCluster, wait  # noqa: E402

import tests.helpers  # noqa: E402
from lstdmu import (  # noqa: E402
    DataError,
    concatenate,
    lspi,
    lstd,
    lstd_mu,
    lstd_mu_q,
    lstd_q,
)
from lstdmu.experiments import pendulum_features
from lstdmu.features import StateAction, Tabular  # noqa: E402
from lstdmu.policies import GreedyPolicy, UniformPolicy  # noqa: E402
from lstdmu.td.distributed import (  # noqa: E402
    lspi_distributed,
    lstd_distributed,
    lstd_mu_distributed,
    lstd_mu_q_distributed,
    lstd_q_distributed,
    statistics_distributed,
    worker_config,
)
from lstdmu.td.statistics import lstd_statistics  # noqa: E402
from tests.helpers import (  # noqa: E402
    assert_close,
    assert_same_estimate,
    grid_data,
    grid_reward,
    pendulum_data,
    pendulum_reward,
)

# the workers unpickle this module's functions by value (it is not importable there)
cloudpickle.register_pickle_by_value(sys.modules[__name__])
cloudpickle.register_pickle_by_value(tests.helpers)

GAMMA = 0.9
RTOL = 1e-10
RBF10 = pendulum_features()[0]
SA30 = StateAction(RBF10, 3)
SIZES = [(4_000, 1), (1_234, 2), (6_000, 3)]


@pytest.fixture(scope="module")
def client():
    with dask.config.set(worker_config()):
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


@pytest.fixture(scope="module")
def parts(client):
    """Pendulum partitions generated on the workers, and the same data in this process."""
    futures = [client.submit(pendulum_data, n, s, pure=False) for n, s in SIZES]
    local = [pendulum_data(n, s) for n, s in SIZES]
    return futures, local


def test_partitions_stay_on_the_workers(client, parts):
    futures, _ = parts
    wait(futures)
    holders = client.who_has(futures)
    assert all(holders[f.key] for f in futures)
    assert set().union(*map(set, holders.values())) <= set(client.scheduler_info()["workers"])


def test_lstd_mu_distributed_equals_single_process(client, parts):
    futures, local = parts
    whole = concatenate(local)
    assert_same_estimate(
        lstd_mu_distributed(client, futures, RBF10, RBF10, gamma=GAMMA),
        lstd_mu(whole, RBF10, RBF10, gamma=GAMMA),
    )
    # the same on the partitions as chunks of one stream
    assert_same_estimate(
        lstd_mu_distributed(
            client, futures, RBF10, RBF10, gamma=GAMMA, truncation_as_terminal=True
        ),
        lstd_mu(local, RBF10, RBF10, gamma=GAMMA, truncation_as_terminal=True),
    )


def test_lstd_mu_q_lstd_lstd_q_distributed(client, parts):
    futures, local = parts
    whole = concatenate(local)
    rng = np.random.default_rng(4)
    for policy in (GreedyPolicy(rng.normal(size=30), SA30), UniformPolicy(3)):
        assert_same_estimate(
            lstd_mu_q_distributed(client, futures, policy, RBF10, SA30, gamma=GAMMA),
            lstd_mu_q(whole, policy, RBF10, SA30, gamma=GAMMA),
        )
        for reward in (pendulum_reward, None):
            assert_same_estimate(
                lstd_q_distributed(client, futures, policy, reward, SA30, gamma=GAMMA),
                lstd_q(whole, policy, reward, SA30, gamma=GAMMA),
            )
    assert_same_estimate(
        lstd_distributed(client, futures, pendulum_reward, RBF10, gamma=GAMMA),
        lstd(whole, pendulum_reward, RBF10, gamma=GAMMA),
    )


def test_statistics_distributed_equal_the_sum(client, parts):
    futures, local = parts
    got = statistics_distributed(client, futures, RBF10, RBF10, gamma=GAMMA)
    want = lstd_statistics(local, RBF10, RBF10, gamma=GAMMA)
    assert got.n == want.n
    assert_close(got.a, want.a)
    assert_close(got.b, want.b)


@pytest.mark.parametrize("persist", [True, False], ids=["persist", "re-read"])
def test_lspi_distributed_equals_single_process(client, parts, persist):
    futures, local = parts
    kw = dict(gamma=GAMMA, eps=0.01, max_iter=8)
    got = lspi_distributed(client, futures, pendulum_reward, SA30, persist=persist, **kw)
    want = lspi(concatenate(local), pendulum_reward, SA30, **kw)
    assert got.n_iterations == want.n_iterations
    assert got.converged == want.converged
    assert_close(got.weights, want.weights)
    np.testing.assert_allclose(got.history, want.history, rtol=1e-8)
    probe = np.column_stack([np.linspace(-1.5, 1.5, 300), np.linspace(3, -3, 300)])
    np.testing.assert_array_equal(got.policy(probe), want.policy(probe))


def test_lspi_distributed_tabular_with_initial_policy(client):
    futures = [client.submit(grid_data, n, s, pure=False) for n, s in SIZES]
    local = [grid_data(n, s) for n, s in SIZES]
    sa = StateAction(Tabular(25), 4)
    kw = dict(gamma=GAMMA, eps=1e-6, max_iter=20, initial_policy=UniformPolicy(4))
    got = lspi_distributed(client, futures, grid_reward, sa, **kw)
    want = lspi(concatenate(local), grid_reward, sa, **kw)
    assert got.n_iterations == want.n_iterations
    assert_close(got.weights, want.weights)
    np.testing.assert_array_equal(got.policy(np.arange(25)), want.policy(np.arange(25)))


def test_delayed_files_and_scattered_partitions(client, parts, tmp_path):
    from lstdmu.io import save

    _, local = parts
    whole = concatenate(local)
    want = lstd_mu(whole, RBF10, RBF10, gamma=GAMMA)
    delayed = [dask.delayed(pendulum_data)(n, s) for n, s in SIZES]
    paths = []
    for i, t in enumerate(local):
        paths.append(tmp_path / f"part{i}.{'npz' if i % 2 else 'parquet'}")
        save(t, paths[-1])
    for partitions in (delayed, paths, [str(p) for p in paths], local):
        got = lstd_mu_distributed(client, partitions, RBF10, RBF10, gamma=GAMMA, chunk_size=999)
        assert_same_estimate(got, want)
    got = lspi_distributed(
        client, paths, pendulum_reward, SA30, gamma=GAMMA, eps=0.01, max_iter=3, persist=False
    )
    want_lspi = lspi(whole, pendulum_reward, SA30, gamma=GAMMA, eps=0.01, max_iter=3)
    assert_close(got.weights, want_lspi.weights)


def test_bad_partitions_are_refused(client):
    with pytest.raises(DataError, match="at least one partition"):
        lstd_mu_distributed(client, [], RBF10, RBF10, gamma=GAMMA)
    with pytest.raises(DataError, match="expected a list"):
        lstd_mu_distributed(client, pendulum_data(10, 0), RBF10, RBF10, gamma=GAMMA)
    with pytest.raises(DataError, match=r"partitions\[1\]"):
        lstd_mu_distributed(client, [pendulum_data(10, 0), 3], RBF10, RBF10, gamma=GAMMA)


def test_worker_config_reaches_the_worker_processes(client):
    import os

    env = client.run(lambda: os.environ.get("MALLOC_MMAP_THRESHOLD_"))
    assert set(env.values()) == {str(1 << 25)}


def _rbf10_plain(obs):
    return RBF10(obs)


def test_lspi_distributed_takes_a_plain_callable_basis(client, parts):
    futures, local = parts
    sa_plain = StateAction(_rbf10_plain, 3)  # width unknown until evaluated
    got = lspi_distributed(client, futures, pendulum_reward, sa_plain, gamma=GAMMA, max_iter=3)
    want = lspi(concatenate(local), pendulum_reward, SA30, gamma=GAMMA, max_iter=3)
    assert_close(got.weights, want.weights, RTOL)


def test_a_lost_worker_with_scattered_data_is_reported_with_advice():
    from lstdmu.td.distributed import WorkerLostError

    with dask.config.set(worker_config()):
        cluster = LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    with cluster, Client(cluster) as c:
        data = pendulum_data(500, 0)
        (fut,) = c.scatter([data])
        (addr,) = list(c.scheduler_info()["workers"])
        with contextlib.suppress(Exception):  # the worker dies mid-call
            c.run(lambda: __import__("os")._exit(1), workers=[addr])
        with pytest.raises(WorkerLostError, match="file paths or dask.delayed"):
            lstd_mu_distributed(c, [fut], RBF10, RBF10, gamma=GAMMA)
