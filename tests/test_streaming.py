"""Streaming: a chunked source gives the in-memory result (to 1e-10), in constant memory.

Every estimator accepts an iterable of ``Transitions`` chunks (LSPI a re-iterable
one) and adds the chunks' statistics; these tests cut the same data into uneven
chunks (sizes 1, 2, 997, ...), read it back from ``.npz`` and Parquet files in
chunks, and compare weights, start states, counts and condition numbers with the
in-memory call.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from lstdmu import (
    DataError,
    Transitions,
    concatenate,
    lspi,
    lstd,
    lstd_mu,
    lstd_mu_q,
    lstd_q,
    prepare,
)
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, StateAction, Tabular, grid
from lstdmu.policies import GreedyPolicy, TabularPolicy, UniformPolicy
from lstdmu.td.statistics import LSTDStatistics, lstd_statistics, row_blocks
from tests.helpers import (
    assert_close,
    assert_same_estimate,
    grid_data,
    grid_reward,
    pendulum_data,
    pendulum_reward,
)

GAMMA = 0.9
RTOL = 1e-10
PENDULUM_RBF = pendulum_features()[0]
PENDULUM_SA = StateAction(PENDULUM_RBF, 3)
GRID = Tabular(25)
GRID_SA = StateAction(GRID, 4)


class Slices:
    """A re-iterable source: uneven consecutive slices of ``t``, made afresh at each pass."""

    def __init__(self, t: Transitions, sizes: list[int]) -> None:
        self.t, self.cuts = t, np.cumsum(sizes)[:-1]
        assert sum(sizes) == len(t)
        self.passes = 0

    def __iter__(self):
        self.passes += 1
        lo = 0
        for hi in [*self.cuts.tolist(), len(self.t)]:
            yield self.t[lo:hi]
            lo = hi


def uneven(n: int) -> list[int]:
    """Chunk sizes 1, 2, 997, 5003, then about thirds of the rest (one above 2 * 16384 when
    n is large, so the row blocks are cut inside a chunk as well)."""
    head = [1, 2, 997, 5003]
    rest = n - sum(head)
    thirds = [rest // 3, rest // 3, rest - 2 * (rest // 3)]
    return head + thirds


DATA = {
    "pendulum": (pendulum_data, PENDULUM_RBF, PENDULUM_SA, pendulum_reward, 3),
    "grid": (grid_data, GRID, GRID_SA, grid_reward, 4),
}


@pytest.fixture(
    params=[(k, w) for k in DATA for w in (False, True)], ids=lambda p: f"{p[0]}-w{p[1]:d}"
)
def case(request):
    kind, weighted = request.param
    make, phi, sa, reward, n_actions = DATA[kind]
    t = make(40_000, 11, weighted=weighted)
    return t, Slices(t, uneven(len(t))), phi, sa, reward, n_actions


@pytest.mark.parametrize("tat", [False, True], ids=["bootstrap-trunc", "trunc-terminal"])
def test_lstd_mu_chunked_equals_in_memory(case, tat):
    t, chunks, phi, *_ = case
    want = lstd_mu(t, phi, phi, gamma=GAMMA, truncation_as_terminal=tat)
    got = lstd_mu(chunks, phi, phi, gamma=GAMMA, truncation_as_terminal=tat)
    assert_same_estimate(got, want)
    assert_close(got.at_start(), want.at_start())


def test_lstd_mu_other_phi_chunked(case):
    """phi not psi: the B term is computed from phi's own features."""
    t, chunks, psi, *_ = case
    phi = RBF(grid([0.0], [-1.0, 1.0])) if psi is PENDULUM_RBF else Tabular(25)
    assert_same_estimate(lstd_mu(chunks, phi, psi, gamma=GAMMA), lstd_mu(t, phi, psi, gamma=GAMMA))


def _policies(sa: StateAction, n_actions: int):
    rng = np.random.default_rng(5)
    out = [GreedyPolicy(rng.normal(size=sa.n_features), sa), UniformPolicy(n_actions)]
    if sa is GRID_SA:
        out.append(TabularPolicy(rng.integers(n_actions, size=25), n_actions))
    return out


@pytest.mark.parametrize("tat", [False, True], ids=["bootstrap-trunc", "trunc-terminal"])
def test_lstd_mu_q_chunked_equals_in_memory(case, tat):
    t, chunks, phi, sa, _, n_actions = case
    for policy in _policies(sa, n_actions):
        want = lstd_mu_q(t, policy, phi, sa, gamma=GAMMA, truncation_as_terminal=tat)
        got = lstd_mu_q(chunks, policy, phi, sa, gamma=GAMMA, truncation_as_terminal=tat)
        assert_same_estimate(got, want)
        assert_close(got.at_start(), want.at_start())


def test_lstd_and_lstd_q_chunked_equal_in_memory(case):
    t, chunks, phi, sa, reward, n_actions = case
    for r in (reward, None):  # a state reward, and the recorded rewards
        assert_same_estimate(lstd(chunks, r, phi, gamma=GAMMA), lstd(t, r, phi, gamma=GAMMA))
        for policy in _policies(sa, n_actions):
            assert_same_estimate(
                lstd_q(chunks, policy, r, sa, gamma=GAMMA),
                lstd_q(t, policy, r, sa, gamma=GAMMA),
            )


def _probe(sa: StateAction) -> np.ndarray:
    if sa is GRID_SA:
        return np.arange(25)
    rng = np.random.default_rng(3)
    return np.column_stack([rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)])


@pytest.mark.parametrize("tat", [False, True], ids=["bootstrap-trunc", "trunc-terminal"])
def test_lspi_chunked_equals_in_memory(case, tat):
    t, chunks, _, sa, reward, _ = case
    kw = dict(gamma=GAMMA, eps=0.01, max_iter=8, truncation_as_terminal=tat)
    want = lspi(t, reward, sa, **kw)
    got = lspi(chunks, reward, sa, **kw)
    assert chunks.passes == got.n_iterations  # read once per iteration
    assert got.n_iterations == want.n_iterations
    assert got.converged == want.converged
    assert_close(got.weights, want.weights)
    np.testing.assert_allclose(got.history, want.history, rtol=1e-8)
    probe = _probe(sa)
    np.testing.assert_array_equal(got.policy(probe), want.policy(probe))
    # and on prepared chunks (features computed once)
    prepared = lspi(prepare(chunks, sa, truncation_as_terminal=tat), reward, sa, **kw)
    assert_close(prepared.weights, want.weights)


def test_lspi_rejects_a_one_shot_generator():
    t = pendulum_data(1000, 1)
    with pytest.raises(DataError, match="one-shot iterator"):
        lspi((c for c in t.iter_chunks(100)), pendulum_reward, PENDULUM_SA, gamma=GAMMA)


def test_statistics_of_pieces_add_up_to_the_whole():
    t = pendulum_data(30_000, 4, weighted=True)
    policy = GreedyPolicy(np.random.default_rng(2).normal(size=30), PENDULUM_SA)
    pieces = [t[:7], t[7:12_345], t[12_345:]]
    for psi, pol in ((PENDULUM_RBF, None), (PENDULUM_SA, policy)):
        whole = lstd_statistics(t, PENDULUM_RBF, psi, gamma=GAMMA, policy=pol)
        parts = [lstd_statistics(p, PENDULUM_RBF, psi, gamma=GAMMA, policy=pol) for p in pieces]
        total = LSTDStatistics.total(parts)
        added = parts[0] + parts[1] + parts[2]
        for s in (total, added):
            assert s.n == whole.n == len(t)
            assert_close(s.a, whole.a, 1e-13)
            assert_close(s.b, whole.b, 1e-13)
            np.testing.assert_array_equal(s.start_observations, whole.start_observations)
        a_only = lstd_statistics(t, PENDULUM_RBF, psi, gamma=GAMMA, policy=pol, with_b=False)
        assert a_only.b.shape == (whole.a.shape[0], 0)
        np.testing.assert_array_equal(a_only.a, whole.a)


def test_large_in_memory_batch_is_cut_into_row_blocks_without_changing_the_sums():
    t = pendulum_data(100_000, 9)
    blocks = list(row_blocks(t, PENDULUM_RBF))
    assert len(blocks) > 1 and sum(len(b) for b in blocks) == len(t)
    assert len(list(row_blocks(grid_data(100_000, 1), GRID_SA))) == 1  # tabular: never cut
    assert np.shares_memory(blocks[1].observations, t.observations)  # views, not copies
    np.testing.assert_array_equal(
        np.concatenate([b.start_observations for b in blocks]), t.start_observations
    )
    # against the plain formula on dense features
    x = PENDULUM_RBF(t.observations)
    xn = PENDULUM_RBF(t.next_observations)
    c = ~t.terminations
    term = t.terminations
    a = x.T @ (x - GAMMA * c[:, None] * xn) + 0.1 * np.eye(10)
    b = x.T @ (x + GAMMA * term[:, None] * xn)
    assert_close(lstd_mu(t, PENDULUM_RBF, PENDULUM_RBF, gamma=GAMMA).weights, np.linalg.solve(a, b))


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_file_read_in_chunks_equals_in_memory(tmp_path, suffix):
    from lstdmu.io import read_chunks, save

    t = pendulum_data(25_000, 6)
    path = tmp_path / f"data{suffix}"
    save(t, path)
    reader = read_chunks(path, 3_333)
    assert_same_estimate(
        lstd_mu(reader, PENDULUM_RBF, PENDULUM_RBF, gamma=GAMMA),
        lstd_mu(t, PENDULUM_RBF, PENDULUM_RBF, gamma=GAMMA),
    )
    policy = GreedyPolicy(np.random.default_rng(1).normal(size=30), PENDULUM_SA)
    assert_same_estimate(
        lstd_mu_q(reader, policy, PENDULUM_RBF, PENDULUM_SA, gamma=GAMMA),
        lstd_mu_q(t, policy, PENDULUM_RBF, PENDULUM_SA, gamma=GAMMA),
    )
    kw = dict(gamma=GAMMA, eps=0.01, max_iter=6)
    got, want = (
        lspi(reader, pendulum_reward, PENDULUM_SA, **kw),
        lspi(t, pendulum_reward, PENDULUM_SA, **kw),
    )
    assert got.n_iterations == want.n_iterations
    assert_close(got.weights, want.weights)


class Generated:
    """``n`` pendulum transitions generated chunk by chunk, never all in memory."""

    def __init__(self, n: int, chunk: int) -> None:
        self.n, self.chunk = n, chunk

    def __iter__(self):
        for i, lo in enumerate(range(0, self.n, self.chunk)):
            yield pendulum_data(min(self.chunk, self.n - lo), 1000 + i)


def _heap_peak(n: int) -> tuple[int, int]:
    policy = GreedyPolicy(np.random.default_rng(1).normal(size=30), PENDULUM_SA)
    tracemalloc.start()
    try:
        lstd_mu(Generated(n, 10_000), PENDULUM_RBF, PENDULUM_RBF, gamma=GAMMA)
        lstd_mu_q(Generated(n, 10_000), policy, PENDULUM_RBF, PENDULUM_SA, gamma=GAMMA)
        return tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()


def test_streamed_memory_does_not_grow_with_the_number_of_transitions():
    """Python-heap peak (numpy arrays included) with 5x more transitions: below 1.3x (the
    start states kept for ``at_start`` are the only part that grows: 16 bytes per episode)."""
    _, small = _heap_peak(60_000)
    _, large = _heap_peak(300_000)
    assert large < 1.3 * small, (small, large)


def test_concatenated_chunks_equal_the_whole():
    t = grid_data(12_000, 2)
    again = concatenate(Slices(t, uneven(len(t))))
    np.testing.assert_array_equal(again.episode_starts, t.episode_starts)
