"""Feature maps: vectorised functions from a batch of observations to ``(n, k)`` arrays.

Any callable with that contract works as a feature map; the classes here also
expose a structured form (``design``) that lets the estimators skip dense
one-hot products.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import DataError
from .design import Blocks, Dense, OneHot, to_dense

__all__ = [
    "RBF",
    "FeatureMap",
    "Fourier",
    "ScaledFeatures",
    "StateAction",
    "Tabular",
    "as_feature_map",
    "grid",
    "known_n_features",
]

# Caps on what one description or constructor may allocate (refused by name above them).
MAX_FOURIER_FEATURES = 2**20  # (order + 1)^d coefficients of a Fourier basis
MAX_RBF_CENTERS = 2**20  # centres of an RBF basis


class FeatureMap:
    """Base class: ``phi(observations) -> (n, n_features)``.

    Every map declares ``n_features``; a wrapped plain callable learns it from its
    first evaluation (or :meth:`probe`) unless it is given.
    """

    n_features: int

    def probe(self, observations: np.ndarray) -> int:
        """``n_features``, evaluating the map on the first of ``observations`` if needed."""
        if known_n_features(self) is None:
            obs = np.asarray(observations)
            if obs.ndim == 0 or len(obs) == 0:
                raise DataError(
                    f"{self!r}: expected at least one observation to probe, got {obs.shape}"
                )
            self.design(obs[:1])
        return self.n_features

    def design(self, observations: np.ndarray) -> Dense | OneHot:
        return Dense(self._dense(observations))

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return to_dense(self.design(observations))

    def _dense(self, observations: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """A JSON-serialisable description from which :func:`from_description` rebuilds it."""
        raise DataError(f"{type(self).__name__}: this feature map cannot be described as data")


class Tabular(FeatureMap):
    """One-hot features over ``n_states`` integer states."""

    def __init__(self, n_states: int) -> None:
        if int(n_states) < 1:
            raise DataError(f"Tabular: expected n_states >= 1, got {n_states}")
        self.n_states = int(n_states)
        self.n_features = self.n_states

    def indices(self, observations: np.ndarray) -> np.ndarray:
        obs = np.asarray(observations)
        if obs.ndim == 2 and obs.shape[1] == 1:
            obs = obs[:, 0]
        if obs.ndim != 1:
            raise DataError(
                f"Tabular: expected integer states of shape (n,), got shape {obs.shape}"
            )
        if obs.dtype.kind not in "iu":
            raise DataError(f"Tabular: expected integer states, got dtype {obs.dtype}")
        if obs.size and (obs.min() < 0 or obs.max() >= self.n_states):
            bad = obs[(obs < 0) | (obs >= self.n_states)][0]
            raise DataError(f"Tabular: expected states in [0, {self.n_states}), got {bad}")
        return obs.astype(np.int64, copy=False)

    def design(self, observations: np.ndarray) -> OneHot:
        return OneHot(self.indices(observations), self.n_states)

    def describe(self) -> dict[str, Any]:
        return {"type": "Tabular", "n_states": self.n_states}

    def __repr__(self) -> str:
        return f"Tabular({self.n_states})"


def grid(*axes: Sequence[float]) -> np.ndarray:
    """The Cartesian product of 1-D axes, shape ``(prod(len(a)), len(axes))``."""
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


_RBF_DIRECT_DIMS = 3  # up to this many dimensions, differences per dimension (exact)
_RBF_BLOCK = 4096  # rows per GEMM block above it


class RBF(FeatureMap):
    """Gaussian radial basis functions ``[1, exp(-||s - c_i||^2 / (2 sigma^2))]``.

    Lagoudakis & Parr's pendulum basis (SPEC 3) is
    ``RBF(grid([-pi/4, 0, pi/4], [-1, 0, 1]), sigma=1.0)``: 10 features.

    Parameters
    ----------
    centers : array of shape (m, d)
    sigma : float or array of shape (d,)
        Width, per dimension if an array.
    bias : bool
        Prepend a constant feature 1.
    """

    def __init__(self, centers: np.ndarray, sigma: float | np.ndarray = 1.0, bias: bool = True):
        c = np.asarray(centers, dtype=np.float64)
        if c.ndim == 1:
            c = c[:, None]
        if c.ndim != 2 or c.shape[0] == 0:
            raise DataError(f"RBF: expected centers of shape (m, d) with m >= 1, got {c.shape}")
        if c.shape[0] > MAX_RBF_CENTERS:
            raise DataError(
                f"RBF: expected at most MAX_RBF_CENTERS = {MAX_RBF_CENTERS} centres, "
                f"got {c.shape[0]}"
            )
        s = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (c.shape[1],)).copy()
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise DataError(f"RBF: expected positive finite sigma, got {sigma}")
        if not np.all(np.isfinite(c)):
            raise DataError("RBF: expected finite centers, got NaN or infinity")
        self.centers, self.sigma, self.bias = c, s, bool(bias)
        self.n_features = c.shape[0] + int(self.bias)

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        x = np.asarray(observations, dtype=np.float64)
        if x.ndim == 1 and self.centers.shape[1] == 1:
            x = x[:, None]
        if x.ndim != 2 or x.shape[1] != self.centers.shape[1]:
            raise DataError(
                f"RBF: expected observations of shape (n, {self.centers.shape[1]}), got {x.shape}"
            )
        out = np.empty((len(x), self.n_features))
        out[:, : int(self.bias)] = 1.0
        gauss = out[:, int(self.bias) :]
        d = self.centers.shape[1]
        if d <= _RBF_DIRECT_DIMS:
            # one (n, m) pass per dimension: exact differences, no (n, m, d) temporary
            d2 = np.zeros((len(x), len(self.centers)))
            for j in range(d):
                diff = (x[:, j : j + 1] - self.centers[None, :, j]) / self.sigma[j]
                d2 += diff * diff
            np.exp(-0.5 * d2, out=gauss)
            return out
        # many dimensions: -||x - c||^2 / 2 = x.c - |x|^2/2 - |c|^2/2 on scaled points, by
        # GEMM in cache-sized row blocks (d passes over (n, m) arrays cost d times the memory)
        xs, cs = x / self.sigma, self.centers / self.sigma
        half_c = 0.5 * np.einsum("ij,ij->i", cs, cs)
        for lo in range(0, len(x), _RBF_BLOCK):
            xb = xs[lo : lo + _RBF_BLOCK]
            g = xb @ cs.T
            g -= half_c
            g -= 0.5 * np.einsum("ij,ij->i", xb, xb)[:, None]
            np.minimum(g, 0.0, out=g)  # rounding can make a squared distance negative
            np.exp(g, out=gauss[lo : lo + _RBF_BLOCK])
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "type": "RBF",
            "centers": self.centers.tolist(),
            "sigma": self.sigma.tolist(),
            "bias": self.bias,
        }

    @classmethod
    def from_bounds(
        cls,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        n_per_dim: int | Sequence[int],
        sigma: float | np.ndarray | None = None,
        bias: bool = True,
    ) -> RBF:
        """A grid of ``n_per_dim`` centres per dimension over the box ``[low, high]``.

        ``sigma`` defaults to the grid spacing of each dimension (the whole width
        when it has one centre, then the centre is the middle).
        """
        lo, hi, n = _box(low, high, n_per_dim, "RBF.from_bounds")
        axes = [
            np.linspace(a, b, k) if k > 1 else [(a + b) / 2]
            for a, b, k in zip(lo, hi, n, strict=True)
        ]
        if sigma is None:
            width = np.where(n > 1, (hi - lo) / np.maximum(n - 1, 1), hi - lo)
            sigma = np.where(width > 0, width, 1.0)
        return cls(grid(*axes), sigma, bias=bias)

    @classmethod
    def from_data(
        cls,
        observations: np.ndarray,
        n_per_dim: int | Sequence[int],
        sigma: float | np.ndarray | None = None,
        bias: bool = True,
    ) -> RBF:
        """:meth:`from_bounds` over the range of ``observations`` (n, d) in each dimension."""
        lo, hi = _data_range(observations, "RBF.from_data")
        return cls.from_bounds(lo, hi, n_per_dim, sigma=sigma, bias=bias)

    def __repr__(self) -> str:
        return (
            f"RBF({self.centers.shape[0]} centres in {self.centers.shape[1]}-d, bias={self.bias})"
        )


class _Callable(FeatureMap):
    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], n_features: int | None = None):
        self.fn = fn
        if n_features is not None and (
            isinstance(n_features, bool) or not isinstance(n_features, int | np.integer)
            or n_features < 1
        ):
            raise DataError(f"n_features: expected a positive integer, got {n_features!r}")
        self._n_features = None if n_features is None else int(n_features)

    @property
    def n_features(self) -> int:  # type: ignore[override]
        if self._n_features is None:
            raise DataError(
                f"feature map {self.fn!r}: expected a known number of features, got a callable "
                "never evaluated; declare it (as_feature_map(fn, n_features=k), "
                "StateAction(fn, n_actions, n_features=k)) or call .probe(observations)"
            )
        return self._n_features

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        out = np.asarray(self.fn(observations), dtype=np.float64)
        n = len(observations)
        if out.ndim == 1:
            out = out[:, None]
        if out.ndim != 2 or out.shape[0] != n:
            raise DataError(f"feature map {self.fn!r}: expected shape ({n}, k), got {out.shape}")
        if self._n_features is None:
            self._n_features = out.shape[1]
        elif out.shape[1] != self._n_features:
            raise DataError(
                f"feature map {self.fn!r}: expected {self.n_features} features, got {out.shape[1]}"
            )
        if not np.all(np.isfinite(out)):
            raise DataError(
                f"feature map {self.fn!r}: expected finite features, got NaN or infinity"
            )
        return out

    def __repr__(self) -> str:
        return f"as_feature_map({self.fn!r})"


def as_feature_map(
    fn: FeatureMap | Callable[[np.ndarray], np.ndarray], n_features: int | None = None
) -> FeatureMap:
    """Wrap any callable ``obs -> (n, k)`` (or ``(n,)``, read as one feature).

    ``n_features`` declares ``k``; without it the map learns ``k`` on first evaluation.
    """
    if isinstance(fn, FeatureMap):
        if n_features is not None and known_n_features(fn) not in (None, n_features):
            raise DataError(
                f"n_features: expected {known_n_features(fn)} (as {fn!r}), got {n_features}"
            )
        return fn
    if not callable(fn):
        raise DataError(f"feature map: expected a callable, got {type(fn).__name__}")
    return _Callable(fn, n_features)


def known_n_features(fmap: Any) -> int | None:
    """``fmap.n_features``, or None for a wrapped callable not evaluated yet."""
    if isinstance(fmap, _Callable):
        return fmap._n_features
    if isinstance(fmap, StateAction):
        k = known_n_features(fmap.base)
        return None if k is None else k * fmap.n_actions
    return getattr(fmap, "n_features", None)


class StateAction:
    """LSPI's state-action basis: one copy of ``base`` per action, ``psi(s, a) = e_a (x) base(s)``.

    Parameters
    ----------
    base : FeatureMap or callable
        State features, ``k`` of them.
    n_actions : int
        Number of actions; ``n_features = k * n_actions``.
    n_features : int, optional
        ``k`` for a plain callable ``base`` (else learnt when it is first evaluated).
    """

    def __init__(
        self,
        base: FeatureMap | Callable[[np.ndarray], np.ndarray],
        n_actions: int,
        *,
        n_features: int | None = None,
    ):
        if int(n_actions) < 1:
            raise DataError(f"StateAction: expected n_actions >= 1, got {n_actions}")
        self.base = as_feature_map(base, n_features)
        self.n_actions = int(n_actions)

    @property
    def n_features(self) -> int:
        return self.base.n_features * self.n_actions

    def _check_actions(self, actions: np.ndarray, n: int) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (n,) or a.dtype.kind not in "iu":
            raise DataError(
                f"StateAction: expected integer actions of shape ({n},), got {a.dtype} {a.shape}"
            )
        if n and (a.min() < 0 or a.max() >= self.n_actions):
            bad = a[(a < 0) | (a >= self.n_actions)][0]
            raise DataError(f"StateAction: expected actions in [0, {self.n_actions}), got {bad}")
        return a.astype(np.int64, copy=False)

    def design(
        self,
        observations: np.ndarray,
        actions: np.ndarray | None = None,
        probs: np.ndarray | None = None,
    ) -> Blocks:
        """Structured features at given actions, or in expectation under ``probs`` (n, A)."""
        base = self.base.design(observations)
        if (actions is None) == (probs is None):
            raise DataError("StateAction.design: expected exactly one of actions and probs")
        if actions is not None:
            return Blocks(base, self.n_actions, actions=self._check_actions(actions, base.n_rows))
        p = np.asarray(probs, dtype=np.float64)
        if p.shape != (base.n_rows, self.n_actions):
            raise DataError(
                f"StateAction: expected action probabilities of shape "
                f"({base.n_rows}, {self.n_actions}), got {p.shape}"
            )
        return Blocks(base, self.n_actions, probs=p)

    def __call__(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return to_dense(self.design(observations, actions))

    def describe(self) -> dict[str, Any]:
        return {"type": "StateAction", "base": self.base.describe(), "n_actions": self.n_actions}

    def __repr__(self) -> str:
        return f"StateAction({self.base!r}, {self.n_actions})"


class ScaledFeatures(FeatureMap):
    """``(base(s) - low) / (high - low)`` per feature (0 where ``high == low``): e.g. MWAL's
    features mapped to [0, 1] over a data set's range."""

    def __init__(self, base: Any, low: Any, high: Any) -> None:
        self.base = as_feature_map(base)
        self.low = np.asarray(low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(high, dtype=np.float64).reshape(-1)
        if self.low.shape != self.high.shape or not (
            np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))
        ):
            raise DataError(
                f"ScaledFeatures: expected finite low and high of one shape, got "
                f"{self.low.shape} and {self.high.shape}"
            )
        self.n_features = self.low.size

    def scale(self, values: np.ndarray) -> np.ndarray:
        """The map applied to features already computed, ``(n, k)``."""
        width = self.high - self.low
        return np.divide(values - self.low, width, out=np.zeros_like(values), where=width > 0)

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        return self.scale(np.asarray(self.base(observations), dtype=np.float64))

    def describe(self) -> dict[str, Any]:
        return {
            "type": "ScaledFeatures",
            "base": self.base.describe(),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
        }

    def __repr__(self) -> str:
        return f"ScaledFeatures({self.base!r})"


def from_description(desc: dict[str, Any]) -> FeatureMap | StateAction:
    """Rebuild a feature map from :meth:`FeatureMap.describe`."""
    kind = desc.get("type") if isinstance(desc, dict) else None
    if kind == "Tabular":
        return Tabular(desc["n_states"])
    if kind == "RBF":
        centers = desc["centers"]
        if hasattr(centers, "__len__") and len(centers) > MAX_RBF_CENTERS:
            raise DataError(
                f"RBF: expected at most MAX_RBF_CENTERS = {MAX_RBF_CENTERS} centres, "
                f"got {len(centers)}"
            )
        return RBF(np.asarray(centers), np.asarray(desc["sigma"]), bias=desc["bias"])
    if kind == "StateAction":
        return StateAction(from_description(desc["base"]), desc["n_actions"])
    if kind == "Fourier":
        return Fourier(desc["low"], desc["high"], desc["order"])
    if kind == "ScaledFeatures":
        return ScaledFeatures(from_description(desc["base"]), desc["low"], desc["high"])
    raise DataError(
        f"feature description: expected type Tabular, RBF, Fourier, ScaledFeatures or "
        f"StateAction, got {kind!r}"
    )


# ------------------------------------------------- bases for Box observations
def _box(
    low: Any, high: Any, n_per_dim: Any, who: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo = np.atleast_1d(np.asarray(low, dtype=np.float64))
    hi = np.atleast_1d(np.asarray(high, dtype=np.float64))
    if lo.ndim != 1 or lo.shape != hi.shape:
        raise DataError(
            f"{who}: expected low and high of one shape (d,), got {lo.shape}, {hi.shape}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise DataError(
            f"{who}: expected finite bounds, got low={lo.tolist()}, high={hi.tolist()}; "
            "for unbounded dimensions take the range of the data (from_data)"
        )
    if np.any(hi < lo):
        raise DataError(f"{who}: expected high >= low, got low={lo.tolist()}, high={hi.tolist()}")
    n = np.broadcast_to(np.asarray(n_per_dim), lo.shape)
    if n.dtype.kind not in "iu" or np.any(n < 1):
        raise DataError(f"{who}: expected positive integer counts per dimension, got {n_per_dim}")
    return lo, hi, n.astype(np.int64)


def _data_range(observations: Any, who: str) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(observations, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or len(x) == 0:
        raise DataError(f"{who}: expected observations of shape (n, d) with n >= 1, got {x.shape}")
    return x.min(axis=0), x.max(axis=0)


class Fourier(FeatureMap):
    """Fourier basis (Konidaris, Osentoski & Thomas 2011): ``cos(pi c . x)``, ``c in {0..order}^d``.

    ``x`` is the observation scaled to ``[0, 1]`` by ``(s - low) / (high - low)`` and
    clipped there (values outside the bounds get the features of the nearest
    face); ``(order + 1)^d`` features, the first (``c = 0``) the constant 1, all in
    ``[-1, 1]``. A dimension with ``high == low`` is read as 0.

    Parameters
    ----------
    low, high : arrays of shape (d,), finite
    order : int >= 0
    """

    def __init__(self, low: Any, high: Any, order: int) -> None:
        if isinstance(order, bool) or int(order) != order or int(order) < 0:
            raise DataError(f"Fourier: expected an integer order >= 0, got {order}")
        self.low, self.high, _ = _box(low, high, 1, "Fourier")
        self.order = int(order)
        d = len(self.low)
        n = (self.order + 1) ** d  # Python integers: no overflow, nothing allocated yet
        if n > MAX_FOURIER_FEATURES:
            raise DataError(
                f"Fourier: expected at most MAX_FOURIER_FEATURES = {MAX_FOURIER_FEATURES} "
                f"features, got (order + 1)^d = ({self.order} + 1)^{d} = {n}"
            )
        self.coefficients = grid(*[range(self.order + 1)] * d)  # (order+1)^d x d
        self.n_features = len(self.coefficients)

    @classmethod
    def from_data(cls, observations: np.ndarray, order: int) -> Fourier:
        """Bounds from the range of ``observations`` (n, d) in each dimension."""
        lo, hi = _data_range(observations, "Fourier.from_data")
        return cls(lo, hi, order)

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        x = np.asarray(observations, dtype=np.float64)
        d = len(self.low)
        if x.ndim == 1 and d == 1:
            x = x[:, None]
        if x.ndim != 2 or x.shape[1] != d:
            raise DataError(f"Fourier: expected observations of shape (n, {d}), got {x.shape}")
        width = self.high - self.low
        z = np.divide(x - self.low, width, out=np.zeros_like(x), where=width > 0)
        return np.cos(np.pi * np.clip(z, 0.0, 1.0) @ self.coefficients.T)

    def describe(self) -> dict[str, Any]:
        return {
            "type": "Fourier",
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "order": self.order,
        }

    def __repr__(self) -> str:
        return f"Fourier(order={self.order}, d={len(self.low)}, {self.n_features} features)"
