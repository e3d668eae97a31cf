"""Feature maps for Box observations: RBF grids from bounds or data, the Fourier basis."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import lstdmu
from lstdmu import DataError
from lstdmu.features import RBF, Fourier, StateAction, from_description, grid


def test_rbf_from_bounds_is_the_grid_with_spacing_widths():
    r = RBF.from_bounds([-1.0, 0.0], [1.0, 4.0], [3, 5])
    expected = RBF(grid([-1, 0, 1], [0, 1, 2, 3, 4]), sigma=[1.0, 1.0])
    np.testing.assert_array_equal(r.centers, expected.centers)
    np.testing.assert_array_equal(r.sigma, [1.0, 1.0])
    x = np.random.default_rng(0).uniform(-1, 4, (20, 2))
    np.testing.assert_allclose(r(x), expected(x))
    assert r.n_features == 16 and r.bias
    one = RBF.from_bounds([0.0], [2.0], 1, bias=False)  # one centre: the middle, full width
    np.testing.assert_array_equal(one.centers, [[1.0]])
    np.testing.assert_array_equal(one.sigma, [2.0])


def test_rbf_from_bounds_refuses_unbounded_spaces():
    space = gym.make("CartPole-v1").observation_space
    with pytest.raises(DataError, match="expected finite bounds.*from_data"):
        RBF.from_bounds(space.low, space.high, 3)
    with pytest.raises(DataError, match="expected high >= low"):
        RBF.from_bounds([1.0], [0.0], 3)
    with pytest.raises(DataError, match="positive integer counts"):
        RBF.from_bounds([0.0], [1.0], 0)


def test_rbf_from_data_uses_the_range():
    obs = np.array([[0.0, -2.0], [1.0, 2.0], [0.5, 0.0]])
    r = RBF.from_data(obs, 2)
    np.testing.assert_array_equal(r.centers, grid([0, 1], [-2, 2]))
    np.testing.assert_array_equal(r.sigma, [1.0, 4.0])
    flat = RBF.from_data(np.array([[3.0], [3.0]]), 3)  # zero range: width 1, not 0
    assert np.all(flat.sigma == 1.0)


def test_fourier_values():
    f = Fourier([0.0], [2.0], 2)
    out = f(np.array([[0.0], [1.0], [2.0], [5.0], [-1.0]]))
    np.testing.assert_allclose(
        out,
        [[1, 1, 1], [1, 0, -1], [1, -1, 1], [1, -1, 1], [1, 1, 1]],  # outside: clipped
        atol=1e-12,
    )
    g = Fourier([0.0, 0.0], [1.0, 1.0], 3)
    assert g.n_features == 16
    x = np.random.default_rng(1).random((50, 2))
    phi = g(x)
    assert np.all(phi[:, 0] == 1.0) and np.all(np.abs(phi) <= 1.0)
    # c = (1, 2) column: cos(pi (x0 + 2 x1))
    k = int(np.flatnonzero((g.coefficients == [1, 2]).all(axis=1))[0])
    np.testing.assert_allclose(phi[:, k], np.cos(np.pi * (x[:, 0] + 2 * x[:, 1])))


def test_fourier_zero_width_dimension_and_refusals():
    f = Fourier([0.0, 5.0], [1.0, 5.0], 1)
    assert np.all(np.isfinite(f(np.array([[0.3, 5.0], [0.3, 7.0]]))))
    with pytest.raises(DataError, match="integer order >= 0"):
        Fourier([0.0], [1.0], 1.5)
    with pytest.raises(DataError, match=r"expected observations of shape \(n, 2\)"):
        f(np.zeros((3, 3)))


def test_descriptions_round_trip():
    maps = [
        RBF.from_bounds([-1, -1], [1, 1], 3),
        Fourier([-1, -2, -3], [1, 2, 3], 2),
        StateAction(Fourier.from_data(np.random.default_rng(2).random((9, 2)), 1), 3),
    ]
    x = np.random.default_rng(3).uniform(-1, 1, (10, maps[0].centers.shape[1]))
    for m in maps:
        again = from_description(m.describe())
        assert again.describe() == m.describe()
    np.testing.assert_array_equal(from_description(maps[0].describe())(x), maps[0](x))


def test_lspi_with_fourier_features_on_cartpole_data():
    data = lstdmu.collect("CartPole-v1", "random", n_transitions=2000, seed=0)
    phi = Fourier.from_data(data.observations, 2)
    result = lstdmu.lspi(data, None, StateAction(phi, 2), gamma=0.95, max_iter=3)
    assert result.weights.shape == (2 * 81,) and np.all(np.isfinite(result.weights))
