"""Honest numerics: a relative ridge, warnings when the ridge or rounding decides the
estimate, and singular systems that tell unvisited features from underflowed ones."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import lstdmu
from lstdmu import IllConditionedWarning, RelativeRidge, RidgeDominatesWarning
from lstdmu.errors import SingularSystemError
from lstdmu.experiments import pendulum_features
from lstdmu.features import Tabular, as_feature_map
from tests.helpers import grid_data, pendulum_data

RBF10 = pendulum_features()[0]


def scaled(fmap, c):
    return as_feature_map(lambda o: fmap(o) * c)


def test_features_scaled_to_almost_nothing_warn_that_the_ridge_decides():
    data = pendulum_data(3000, 0)
    with pytest.warns(RidgeDominatesWarning, match="the ridge, not the data"):
        lstdmu.lstd_mu(data, RBF10, scaled(RBF10, 1e-150), gamma=0.9, ridge=0.1)


def test_a_relative_ridge_does_not_depend_on_the_features_scale():
    data = pendulum_data(3000, 1)
    want = lstdmu.lstd_mu(data, RBF10, RBF10, gamma=0.9, ridge=RelativeRidge(1e-3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RidgeDominatesWarning)
        tiny = scaled(RBF10, 1e-100)
        got = lstdmu.lstd_mu(data, RBF10, tiny, gamma=0.9, ridge=RelativeRidge(1e-3))
    np.testing.assert_allclose(got.at_start(), want.at_start(), rtol=1e-9)
    # the relative ridge is scale times the Gram's mean diagonal
    stats = lstdmu.lstd_statistics(data, RBF10, RBF10, gamma=0.9)
    g = RBF10(data.observations)
    assert stats.ridge_value(RelativeRidge(1e-3)) == pytest.approx(1e-3 * np.mean((g * g).sum(0)))


def test_no_warning_on_well_posed_systems():
    data = grid_data(5000, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", lstdmu.LstdmuWarning)
        lstdmu.lstd_mu(data, Tabular(25), Tabular(25), gamma=0.9, ridge=0.1)
        lstdmu.lstd_mu(pendulum_data(3000, 2), RBF10, RBF10, gamma=0.9, ridge=0.1)


def test_relative_ridge_and_bad_ridges_are_checked():
    with pytest.raises(lstdmu.DataError, match="RelativeRidge: expected a finite scale"):
        RelativeRidge(-1.0)
    with pytest.raises(lstdmu.DataError, match="ridge: expected a finite non-negative number"):
        lstdmu.lstd_mu(grid_data(100, 0), Tabular(25), Tabular(25), gamma=0.9, ridge="big")


def test_singular_systems_name_unvisited_features():
    data = grid_data(2000, 1)
    with pytest.raises(SingularSystemError) as info:
        lstdmu.lstd_mu(data, Tabular(30), Tabular(30), gamma=0.9, ridge=0.0)
    msg = str(info.value)
    # the goal (24) is only ever a next state: psi(s_t) is zero there too
    assert "6 features are zero on every transition" in msg and "[24, 25, 26, 27, 28]" in msg


def test_singular_systems_name_underflowing_features():
    data = pendulum_data(2000, 3)
    mixed = as_feature_map(lambda o: np.c_[np.ones(len(o)), 1e-110 * RBF10(o)[:, 1:]])
    with pytest.raises(SingularSystemError, match="visited but so small that their squares"):
        lstdmu.lstd_mu(data, RBF10, mixed, gamma=0.9, ridge=0.0)


def test_nearly_collinear_features_warn_of_lost_digits():
    data = pendulum_data(2000, 4)

    def near(o):
        f = RBF10(o)
        return np.c_[f, f[:, 1] * (1 + 1e-6 * np.cos(o[:, 0]))]  # condition number ~1e15

    with pytest.warns(IllConditionedWarning, match="as few as 2 correct digits"):
        lstdmu.lstd_mu(data, RBF10, as_feature_map(near), gamma=0.9, ridge=0.0)
