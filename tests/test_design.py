"""Structured feature products (``lstdmu.features.design``) and the linear solve.

``cross(X, Y, w, rows)`` must equal the dense ``X[rows]^T diag(w[rows]) Y`` for every
kind of operand (dense, one-hot, action blocks with one action or a distribution
per row), with unit weights given as ``None``, with row subsets, and through the
shortcuts taken when both operands are the same features. The solve uses one LU
factorisation for all right-hand sides, no inverse, and reports the condition
number, large for an ill-posed system.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import scipy.linalg

from lstdmu import SingularSystemError, Transitions, lstd_mu
from lstdmu.features import as_feature_map
from lstdmu.features.design import Blocks, Dense, OneHot, cross, matmul, to_dense
from lstdmu.policies import TIE_TOLERANCE, greedy_actions
from lstdmu.td.statistics import _greedy_rows, lstd_statistics, solve_system

KINDS = [
    "dense",
    "onehot",
    "blocks-dense-actions",
    "blocks-dense-probs",
    "blocks-onehot-actions",
    "blocks-onehot-probs",
]


def make(kind: str, n: int, rng: np.random.Generator, k: int = 4, n_actions: int = 3):
    if kind == "dense":
        return Dense(rng.normal(size=(n, k)))
    if kind == "onehot":
        return OneHot(rng.integers(k, size=n), k)
    base = Dense(rng.normal(size=(n, k))) if "dense" in kind else OneHot(rng.integers(k, size=n), k)
    if kind.endswith("actions"):
        return Blocks(base, n_actions, actions=rng.integers(n_actions, size=n))
    p = rng.random((n, n_actions))
    p[rng.random((n, n_actions)) < 0.3] = 0.0  # partial support
    p[:, 0] += 1e-3
    return Blocks(base, n_actions, probs=p / p.sum(axis=1, keepdims=True))


def reference(x, y, w=None, rows=None) -> np.ndarray:
    xd = to_dense(x)
    ww = np.ones(x.n_rows) if w is None else w
    if rows is not None:
        xd, ww = xd[rows], ww[rows]
    return xd.T @ (ww[:, None] * to_dense(y))


def assert_close(got, want, tol=1e-12):
    scale = max(1.0, np.abs(want).max()) if want.size else 1.0
    assert got.shape == want.shape
    assert np.abs(got - want).max(initial=0.0) <= tol * scale


@pytest.mark.parametrize("kx", KINDS)
@pytest.mark.parametrize("ky", KINDS)
@pytest.mark.parametrize("n", [1, 7, 70_000])  # 70_000: several cache blocks
def test_cross_equals_the_dense_product(kx, ky, n):
    rng = np.random.default_rng(zlib.crc32(f"{kx}|{ky}|{n}".encode()))
    x, y = make(kx, n, rng), make(ky, n, rng, k=5)
    for w in (None, rng.uniform(0.0, 2.0, n)):
        assert_close(cross(x, y, w), reference(x, y, w))


@pytest.mark.parametrize("kx", KINDS)
@pytest.mark.parametrize("ky", KINDS)
def test_cross_on_a_subset_of_rows(kx, ky):
    rng = np.random.default_rng(zlib.crc32(f"{kx}|{ky}".encode()))
    n = 40_000
    x = make(kx, n, rng)
    rows = np.sort(rng.choice(n, size=30_000, replace=False))
    y = make(ky, len(rows), rng, k=5)
    for w in (None, rng.uniform(0.0, 2.0, n)):
        assert_close(cross(x, y, w, rows=rows), reference(x, y, w, rows))
    # repeated, unsorted rows too
    rows = rng.integers(n, size=500)
    y = make(ky, 500, rng, k=5)
    assert_close(cross(x, y, None, rows=rows), reference(x, y, None, rows))


@pytest.mark.parametrize("kind", KINDS)
def test_cross_of_features_with_themselves_and_their_base(kind):
    """The Gram and ``psi(s, a)^T base(s)`` shortcuts (one gather, diagonal bincount)."""
    rng = np.random.default_rng(1)
    x = make(kind, 20_000, rng)
    w = rng.uniform(0.5, 1.5, x.n_rows)
    for ww in (None, w):
        assert_close(cross(x, x, ww), reference(x, x, ww))
        if isinstance(x, Blocks):
            assert_close(cross(x, x.base, ww), reference(x, x.base, ww))


def test_onehot_same_index_different_sizes():
    idx = np.array([0, 1, 1, 2])
    x, y = OneHot(idx, 3), OneHot(idx, 5)
    assert_close(cross(x, y), reference(x, y))
    assert_close(cross(y, x), reference(y, x))


def test_cross_empty_and_mismatched():
    rng = np.random.default_rng(0)
    x = make("blocks-dense-actions", 0, rng)
    assert cross(x, x).shape == (12, 12) and not cross(x, x).any()
    with pytest.raises(ValueError, match="equal rows"):
        cross(make("dense", 3, rng), make("dense", 4, rng))
    with pytest.raises(ValueError, match="rows"):
        cross(make("dense", 3, rng), make("dense", 4, rng), rows=np.arange(3))


def test_many_actions_use_wider_keys():
    rng = np.random.default_rng(2)
    n = 5_000
    x = Blocks(Dense(rng.normal(size=(n, 2))), 300, actions=rng.integers(300, size=n))
    y = Blocks(Dense(rng.normal(size=(n, 2))), 300, actions=rng.integers(300, size=n))
    assert_close(cross(x, y), reference(x, y))  # 90_000 action pairs: 64-bit sort keys


@pytest.mark.parametrize("kind", KINDS)
def test_matmul_and_to_dense(kind):
    rng = np.random.default_rng(3)
    x = make(kind, 1_000, rng)
    m = rng.normal(size=(x.size, 2))
    assert_close(matmul(x, m), to_dense(x) @ m)


@pytest.mark.parametrize("n_actions", [1, 2, 3, 5, 8, 9])
def test_greedy_actions_and_rows_equal_the_plain_rule(n_actions):
    rng = np.random.default_rng(n_actions)
    q = rng.integers(-2, 3, size=(50_000, n_actions)).astype(float)  # many exact ties
    q[::3] += rng.normal(size=q[::3].shape) * 1e-12  # near ties, within the tolerance
    best = q.max(axis=1, keepdims=True)
    plain = np.argmax(q >= best - TIE_TOLERANCE * np.maximum(1.0, np.abs(best)), axis=1)
    np.testing.assert_array_equal(greedy_actions(q), plain)
    base = Dense(rng.normal(size=(40_000, 4)))
    w = rng.normal(size=(4, n_actions))
    w[:, -1] = w[:, 0]  # exact ties between the first and last actions
    np.testing.assert_array_equal(_greedy_rows(base, w), greedy_actions(base.values @ w))
    states = OneHot(rng.integers(6, size=1_000), 6)
    wt = rng.integers(-1, 2, size=(6, n_actions)).astype(float)
    np.testing.assert_array_equal(_greedy_rows(states, wt), greedy_actions(wt[states.index]))


# ------------------------------------------------------------------ the solve
def _transitions(obs: np.ndarray, nxt: np.ndarray) -> Transitions:
    n = len(obs)
    return Transitions(
        observations=obs,
        actions=np.zeros(n, dtype=np.int64),
        next_observations=nxt,
        terminations=np.zeros(n, dtype=bool),
        truncations=np.zeros(n, dtype=bool),
    )


def test_solve_one_lu_for_all_columns_and_no_inverse(monkeypatch):
    calls = []
    real = scipy.linalg.lapack.dgetrf

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    def forbidden(*args, **kwargs):
        raise AssertionError("an explicit inverse was computed")

    monkeypatch.setattr(scipy.linalg.lapack, "dgetrf", counting)
    monkeypatch.setattr(scipy.linalg, "inv", forbidden)
    monkeypatch.setattr(np.linalg, "inv", forbidden)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30)) + 30 * np.eye(30)
    b = rng.normal(size=(30, 10))
    x, cond = solve_system(a, b)
    assert len(calls) == 1
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-12, atol=1e-13)
    assert cond == pytest.approx(np.linalg.cond(a, 1), rel=0.5)  # dgecon's estimate
    obs = rng.normal(size=(500, 3))
    psi = as_feature_map(lambda o: np.column_stack([np.ones(len(o)), o]))
    est = lstd_mu(_transitions(obs, obs[::-1].copy()), psi, psi, gamma=0.9)
    assert len(calls) == 2 and est.weights.shape == (4, 4)  # one LU for all 4 columns of B


def test_badly_conditioned_system_reports_a_large_condition_number():
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(2_000, 1))
    nxt = rng.normal(size=(2_000, 1))
    well = as_feature_map(lambda o: np.column_stack([np.ones(len(o)), o[:, 0]]))
    # two features that differ by 1e-6 of the second: nearly collinear
    bad = as_feature_map(lambda o: np.column_stack([o[:, 0], o[:, 0] * (1 + 1e-6) + 1e-6]))
    t = _transitions(obs, nxt)
    good = lstd_mu(t, well, well, gamma=0.9, ridge=0.0)
    poor = lstd_mu(t, bad, bad, gamma=0.9, ridge=0.0)
    assert good.condition_number < 1e2
    assert poor.condition_number > 1e9
    a, _ = lstd_statistics(t, bad, bad, gamma=0.9).system(0.0)
    assert poor.condition_number == pytest.approx(np.linalg.cond(a, 1), rel=0.5)
    # the ridge repairs it
    assert lstd_mu(t, bad, bad, gamma=0.9, ridge=0.1).condition_number < 1e6


def test_singular_system_raises_with_the_condition_number():
    obs = np.zeros((10, 1))
    never = as_feature_map(lambda o: np.column_stack([np.ones(len(o)), np.zeros(len(o))]))
    with pytest.raises(SingularSystemError, match="condition number"):
        lstd_mu(_transitions(obs, obs), never, never, gamma=0.9, ridge=0.0)
    with pytest.raises(SingularSystemError, match="finite"):
        solve_system(np.array([[np.nan]]), np.ones((1, 1)))


@pytest.mark.parametrize("with_rows", [False, True])
def test_buffered_gathers_equal_fresh_gathers_bit_for_bit(monkeypatch, with_rows):
    """The grouped product gathers each piece's rows into one reused buffer: the same
    values, so the same products as gathering into a new array per piece, over several
    pieces of rows (the buffer reused, later pieces shorter or longer than earlier ones)."""
    import lstdmu.features.design as design

    rng = np.random.default_rng(7)
    n, k = 5000, 40
    monkeypatch.setattr(design, "_block_rows", lambda x, y: 1100)  # 5 pieces, the last short
    x = Blocks(Dense(rng.normal(size=(n, k))), 3, actions=rng.integers(3, size=n))
    rows = np.sort(rng.choice(n, size=3000, replace=False)) if with_rows else None
    m = n if rows is None else len(rows)
    y = Blocks(Dense(rng.normal(size=(m, k))), 3, actions=rng.integers(3, size=m))
    w = rng.uniform(0.5, 2.0, size=n)
    buffered = cross(x, y, w, rows=rows)
    monkeypatch.setattr(design._GatherBuffer, "take", lambda self, d, idx: design._gather(d, idx))
    fresh = cross(x, y, w, rows=rows)
    np.testing.assert_array_equal(buffered, fresh)
    xd = to_dense(x) if rows is None else to_dense(x)[rows]
    wd = w if rows is None else w[rows]
    np.testing.assert_allclose(buffered, xd.T @ (wd[:, None] * to_dense(y)), rtol=1e-12, atol=1e-12)
