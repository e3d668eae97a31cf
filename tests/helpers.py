"""Assertions shared by the test modules."""

from __future__ import annotations

import numpy as np
import pytest

from lstdmu.data import FIELDS, Transitions

RTOL = 1e-10


def assert_same_transitions(a: Transitions, b: Transitions) -> None:
    """Every field equal, with the same dtype (absent fields absent in both)."""
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype, (name, x.dtype, y.dtype)
            np.testing.assert_array_equal(x, y, err_msg=name)


def assert_close(got: np.ndarray, want: np.ndarray, rtol: float = RTOL) -> None:
    """Equal to ``rtol`` relative to the largest entry of ``want``."""
    err = np.abs(got - want).max() / np.abs(want).max()
    assert err <= rtol, f"relative difference {err:.3g} > {rtol:g}"


def assert_same_estimate(got, want) -> None:
    """Two LSTD estimates: weights to 1e-10, same data counted, same start states."""
    assert_close(got.weights, want.weights)
    assert got.n_transitions == want.n_transitions
    np.testing.assert_array_equal(got.start_observations, want.start_observations)
    assert got.condition_number == pytest.approx(want.condition_number, rel=1e-6)
