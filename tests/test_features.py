"""Feature maps and the structured products behind the estimators, against plain loops."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lstdmu import DataError
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, StateAction, Tabular, as_feature_map, from_description, grid
from lstdmu.features.design import Blocks, Dense, OneHot, cross, matmul, to_dense
from lstdmu.policies import GreedyPolicy
from tests.helpers import pendulum_data

PENDULUM_CENTERS = pendulum_features()[0].centers


def rbf_loop(obs, centers, sigma, bias=True):
    rows = []
    for s in obs:
        row = [1.0] if bias else []
        for c in centers:
            row.append(
                np.exp(-sum((s[j] - c[j]) ** 2 / (2 * sigma[j] ** 2) for j in range(len(c))))
            )
        rows.append(row)
    return np.array(rows)


def test_grid_is_the_cartesian_product():
    g = grid([1, 2], [10, 20, 30])
    assert g.shape == (6, 2) and g.dtype == np.float64
    assert g.tolist() == [[1, 10], [1, 20], [1, 30], [2, 10], [2, 20], [2, 30]]
    assert PENDULUM_CENTERS.shape == (9, 2)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), bias=st.booleans())
def test_rbf_equals_loop(seed, n, bias):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-2, 2, size=(n, 2))
    f = RBF(PENDULUM_CENTERS, 1.0, bias=bias)
    assert f.n_features == 9 + bias
    np.testing.assert_allclose(
        f(obs), rbf_loop(obs, PENDULUM_CENTERS, [1.0, 1.0], bias), rtol=1e-13
    )
    sigma = np.array([0.5, 2.0])
    g = RBF(PENDULUM_CENTERS, sigma, bias=bias)
    np.testing.assert_allclose(g(obs), rbf_loop(obs, PENDULUM_CENTERS, sigma, bias), rtol=1e-13)


def test_rbf_pendulum_basis_values():
    f = RBF(PENDULUM_CENTERS, 1.0)
    row = f(np.array([[0.0, 0.0]]))[0]
    assert f.n_features == 10 and row[0] == 1.0
    assert row[5] == 1.0  # the centre (0, 0)
    # the basis against SPEC 3 by hand: the centre (-pi/4, -1) seen from (0, 0)
    assert row[1] == pytest.approx(np.exp(-((np.pi / 4) ** 2 + 1) / 2))
    one_d = RBF(np.array([0.0, 1.0]), 1.0)
    np.testing.assert_allclose(one_d(np.array([0.5])), [[1.0, np.exp(-0.125), np.exp(-0.125)]])


def test_tabular_equals_loop():
    f = Tabular(6)
    s = np.array([0, 5, 2, 2])
    expected = np.array([[1.0 if j == i else 0.0 for j in range(6)] for i in s])
    np.testing.assert_array_equal(f(s), expected)
    np.testing.assert_array_equal(f(s[:, None]), expected)  # (n, 1) accepted
    assert f.n_features == 6


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 20), n_actions=st.integers(1, 4))
def test_state_action_equals_loop(seed, n, n_actions):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(n, 2))
    actions = rng.integers(0, n_actions, size=n)
    base = RBF(PENDULUM_CENTERS, 1.0)
    sa = StateAction(base, n_actions)
    assert sa.n_features == 10 * n_actions
    f = base(obs)
    want = np.array([np.kron(np.eye(n_actions)[a], f[i]) for i, a in enumerate(actions)])
    np.testing.assert_allclose(sa(obs, actions), want, rtol=1e-14)
    probs = rng.uniform(size=(n, n_actions)) * (rng.random((n, n_actions)) < 0.6)
    probs[probs.sum(axis=1) == 0, 0] = 1.0
    probs /= probs.sum(axis=1, keepdims=True)
    expect = np.array(
        [sum(probs[i, b] * np.kron(np.eye(n_actions)[b], f[i]) for b in range(n_actions))
         for i in range(n)]
    )  # fmt: skip
    np.testing.assert_allclose(to_dense(sa.design(obs, probs=probs)), expect, rtol=1e-14)
    # tabular base: one-hot over (a, s) pairs, index a * S + s
    tab = StateAction(Tabular(5), n_actions)
    s = rng.integers(0, 5, size=n)
    np.testing.assert_array_equal(tab(s, actions), np.eye(5 * n_actions)[actions * 5 + s])


def test_callable_feature_maps():
    f = as_feature_map(lambda o: np.asarray(o, dtype=float)[:, 0] * 2)
    np.testing.assert_array_equal(f(np.array([[1.0], [2.0]])), [[2.0], [4.0]])
    assert f.n_features == 1
    assert as_feature_map(f) is f
    g = as_feature_map(lambda o: np.ones((len(o), 3)))
    assert g(np.zeros((2, 2))).shape == (2, 3) and g.n_features == 3


@pytest.mark.parametrize(
    "fmap",
    [Tabular(7), RBF(PENDULUM_CENTERS, 1.0), RBF(np.array([[0.0], [1.0]]), [0.3], bias=False),
     StateAction(RBF(PENDULUM_CENTERS, 0.5), 3), StateAction(Tabular(4), 2)],
)  # fmt: skip
def test_describe_round_trip(fmap):
    again = from_description(fmap.describe())
    assert type(again) is type(fmap) and again.n_features == fmap.n_features
    if isinstance(fmap, StateAction):
        obs = np.zeros((3, 2)) if isinstance(fmap.base, RBF) else np.array([0, 1, 3])
        acts = np.array([0, 1, 1])
        np.testing.assert_array_equal(again(obs, acts), fmap(obs, acts))
    else:
        obs = (
            np.array([0, 3, 6])
            if isinstance(fmap, Tabular)
            else np.linspace(-1, 1, 6).reshape(3, -1)
        )
        if isinstance(fmap, RBF) and fmap.centers.shape[1] == 1:
            obs = obs.reshape(-1, 1)
        np.testing.assert_array_equal(again(obs), fmap(obs))


# -------------------------------------------------- structured products = dense
def _designs(rng: np.random.Generator, n: int):
    """Every kind of operand the estimators build, on the same n rows."""
    k = 3
    dense = Dense(rng.normal(size=(n, k)))
    onehot = OneHot(rng.integers(0, 4, size=n), 4)
    acts = rng.integers(0, 3, size=n)
    probs = rng.uniform(size=(n, 3)) * (rng.random((n, 3)) < 0.5)
    probs[probs.sum(axis=1) == 0, 1] = 1.0
    probs /= probs.sum(axis=1, keepdims=True)
    full = rng.uniform(0.1, 1, size=(n, 3))
    full /= full.sum(axis=1, keepdims=True)
    return {
        "dense": dense,
        "onehot": onehot,
        "blocks_dense_actions": Blocks(dense, 3, actions=acts),
        "blocks_dense_probs": Blocks(dense, 3, probs=probs),
        "blocks_dense_fullprobs": Blocks(dense, 3, probs=full),
        "blocks_onehot_actions": Blocks(onehot, 3, actions=acts),
        "blocks_onehot_probs": Blocks(onehot, 3, probs=probs),
        "blocks_dense_actions2": Blocks(Dense(rng.normal(size=(n, 2))), 2, actions=acts % 2),
    }


KINDS = list(_designs(np.random.default_rng(0), 2))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 25),
    kx=st.sampled_from(KINDS),
    ky=st.sampled_from(KINDS),
    weighted=st.booleans(),
)
def test_cross_and_matmul_equal_dense(seed, n, kx, ky, weighted):
    rng = np.random.default_rng(seed)
    designs = _designs(rng, n)
    x, y = designs[kx], designs[ky]
    w = rng.uniform(0, 2, size=n) if weighted else np.ones(n)
    dx, dy = to_dense(x), to_dense(y)
    np.testing.assert_allclose(cross(x, y, w), dx.T @ (w[:, None] * dy), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cross(x, x, w), dx.T @ (w[:, None] * dx), rtol=1e-12, atol=1e-12)
    rows = rng.integers(0, n, size=max(1, n // 2))
    np.testing.assert_allclose(
        cross(x.take(rows), y.take(rows), w[rows]),
        dx[rows].T @ (w[rows, None] * dy[rows]), rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    # unit weights given as None (no array of ones)
    np.testing.assert_allclose(cross(x, y, None), dx.T @ dy, rtol=1e-12, atol=1e-12)
    m = rng.normal(size=(x.size, 2))
    np.testing.assert_allclose(matmul(x, m), dx @ m, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(matmul(x, m[:, 0]), dx @ m[:, 0], rtol=1e-12, atol=1e-12)


def test_cross_on_many_rows_equals_dense():
    """Large enough for the blocked code paths (several row blocks)."""
    rng = np.random.default_rng(1)
    n = 70_000
    designs = _designs(rng, n)
    w = rng.uniform(0, 1, size=n)
    for kx, ky in [
        ("blocks_dense_actions", "blocks_dense_actions"),
        ("blocks_dense_actions", "blocks_dense_probs"),
        ("blocks_onehot_actions", "blocks_dense_actions2"),
        ("dense", "blocks_dense_actions"),
        ("onehot", "dense"),
    ]:
        x, y = designs[kx], designs[ky]
        want = to_dense(x).T @ (w[:, None] * to_dense(y))
        np.testing.assert_allclose(
            cross(x, y, w), want, rtol=1e-10, atol=1e-8, err_msg=f"{kx} {ky}"
        )
        unit = to_dense(x).T @ to_dense(y)
        np.testing.assert_allclose(cross(x, y), unit, rtol=1e-10, atol=1e-8, err_msg=f"{kx} {ky}")


@pytest.mark.skipif(
    "rows" not in inspect.signature(cross).parameters, reason="cross has no rows argument"
)
@pytest.mark.parametrize("n", [7, 30_000])
def test_cross_with_row_selection_equals_dense(n):
    """``cross(x, y, w, rows)`` = ``X[rows]^T diag(w[rows]) Y`` without copying ``x``."""
    rng = np.random.default_rng(n)
    designs = _designs(rng, n)
    pairs = [(kx, ky) for kx in KINDS for ky in KINDS]
    if n > 100:  # several row blocks: the operand pairs the estimators use
        pairs = [
            ("blocks_dense_actions", "blocks_dense_actions"),
            ("blocks_dense_actions", "blocks_dense_probs"),
            ("blocks_onehot_actions", "blocks_onehot_actions"),
            ("blocks_onehot_actions", "blocks_onehot_probs"),
            ("dense", "dense"),
            ("onehot", "onehot"),
        ]
    for kx, ky in pairs:
        x = designs[kx]
        rows = rng.integers(0, n, size=n)
        y = designs[ky].take(rows)
        w = rng.uniform(0, 2, size=n)
        want = to_dense(x)[rows].T @ (w[rows, None] * to_dense(y))
        got = cross(x, y, w, rows=rows)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10, err_msg=f"{kx} {ky}")
        got1 = cross(x, y, None, rows=rows)
        want1 = to_dense(x)[rows].T @ to_dense(y)
        np.testing.assert_allclose(got1, want1, rtol=1e-10, atol=1e-10, err_msg=f"{kx} {ky}")


def test_a_plain_callable_declares_or_probes_its_width():
    from lstdmu.features import known_n_features

    def fn(o):
        return np.c_[np.ones(len(o)), o]

    sa = StateAction(fn, 2)
    with pytest.raises(DataError, match="never evaluated; declare it"):
        _ = sa.n_features
    with pytest.raises(DataError, match="never evaluated"):
        GreedyPolicy(np.zeros(4), sa)
    assert known_n_features(sa) is None
    assert sa.base.probe(np.array([[0.5]])) == 2 and sa.n_features == 4
    declared = StateAction(fn, 3, n_features=2)
    assert declared.n_features == 6
    GreedyPolicy(np.zeros(6), declared)  # no evaluation needed
    with pytest.raises(DataError, match="n_features: expected a positive integer, got 0"):
        as_feature_map(fn, n_features=0)
    with pytest.raises(DataError, match="expected 3 features, got 2"):
        as_feature_map(fn, n_features=3)(np.zeros((4, 1)))


def test_lspi_on_chunks_with_a_plain_callable_basis():
    from lstdmu import lspi

    data = pendulum_data(400, 0)
    rbf = RBF(grid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]), 1.0)
    want = lspi(data, lambda o: -np.abs(o[:, 0]), StateAction(rbf, 3), gamma=0.9, max_iter=3)
    got = lspi(
        list(data.iter_chunks(150)), lambda o: -np.abs(o[:, 0]), StateAction(rbf.__call__, 3),
        gamma=0.9, max_iter=3,
    )
    np.testing.assert_allclose(got.weights, want.weights, rtol=1e-10, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1), d=st.integers(4, 7), m=st.integers(1, 12), bias=st.booleans()
)
def test_rbf_in_many_dimensions_equals_loop(seed, d, m, bias):
    """Above 3 dimensions RBF is evaluated by GEMM in row blocks: same values as the loop."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-2, 2, size=(37, d))
    centers = rng.uniform(-2, 2, size=(m, d))
    sigma = rng.uniform(0.3, 2.0, size=d)
    got = RBF(centers, sigma, bias=bias)(obs)
    np.testing.assert_allclose(got, rbf_loop(obs, centers, sigma, bias), rtol=1e-10, atol=1e-14)


def test_rbf_gemm_blocks_cover_every_row():
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, size=(2 * 4096 + 5, 5))
    centers = rng.uniform(-1, 1, size=(3, 5))
    got = RBF(centers, 0.7)(obs)
    want = np.exp(-((obs[:, None, :] - centers[None]) ** 2).sum(-1) / (2 * 0.7**2))
    np.testing.assert_allclose(got[:, 1:], want, rtol=1e-10, atol=1e-14)
    assert np.all(got[:, 0] == 1.0)
