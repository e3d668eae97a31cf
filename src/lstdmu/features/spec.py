"""Feature maps from short text specifications, as ``lstdmu learn --features`` takes them.

=========================  =====================================================
``tabular[:N]``            one-hot over ``N`` integer states (default: the
                           observation space's ``n``, else the data's largest
                           state + 1)
``rbf:K``                  a ``K``-per-dimension grid of Gaussians with a bias,
                           widths the grid spacing, over the observation space's
                           bounds where they are finite and the data's range
                           elsewhere
``rbf:K:l1,h1,l2,h2,...``  the same over the given box (one ``low,high`` pair per
                           dimension)
``fourier:ORDER``          the Fourier basis of that order, over the same bounds
                           as ``rbf:K``
``pendulum``               the paper's pendulum basis (SPEC 3): 9 Gaussians + bias
``module:attribute``       a user's own map: a :class:`~lstdmu.features.FeatureMap`
                           instance, a class or factory called with no argument,
                           or a plain callable ``obs -> (n, k)``
=========================  =====================================================
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..errors import DataError
from .bases import pendulum_features
from .maps import RBF, FeatureMap, Fourier, Tabular, as_feature_map

__all__ = ["SPEC_HELP", "feature_bounds", "parse_features"]

SPEC_HELP = "tabular[:N], rbf:K, rbf:K:l1,h1,..., fourier:ORDER, pendulum or module:attribute"
_KINDS = ("tabular", "rbf", "fourier", "pendulum")


def _positive(text: str, what: str, spec: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 or str(value) != text.strip():
        raise DataError(f"--features {spec!r}: expected a positive integer {what}, got {text!r}")
    return value


def feature_bounds(
    observations: np.ndarray, observation_space: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension ``(low, high)``: the space's finite bounds, else the data's range."""
    x = np.asarray(observations, dtype=np.float64)
    x = x.reshape(len(x), -1)
    lo, hi = x.min(axis=0), x.max(axis=0)
    space_lo = getattr(observation_space, "low", None)
    space_hi = getattr(observation_space, "high", None)
    if space_lo is not None and space_hi is not None:
        slo = np.asarray(space_lo, dtype=np.float64).reshape(-1)
        shi = np.asarray(space_hi, dtype=np.float64).reshape(-1)
        if slo.shape != lo.shape:
            raise DataError(
                f"observation space: expected {lo.shape[0]} dimensions (as the data), got "
                f"{slo.shape[0]}"
            )
        finite = np.isfinite(slo) & np.isfinite(shi)
        lo, hi = np.where(finite, slo, lo), np.where(finite, shi, hi)
    return lo, hi


def _box(arg: str, spec: str, d: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        values = [float(v) for v in arg.split(",")]
    except ValueError:
        raise DataError(
            f"--features {spec!r}: expected numbers low,high per dimension, got {arg!r}"
        ) from None
    if len(values) != 2 * d:
        raise DataError(
            f"--features {spec!r}: expected {2 * d} numbers (low,high for each of {d} "
            f"dimensions), got {len(values)}"
        )
    pairs = np.asarray(values).reshape(d, 2)
    return pairs[:, 0], pairs[:, 1]


def _entry_point(spec: str, observations: np.ndarray) -> FeatureMap:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DataError(
            f"--features {spec!r}: expected one of {SPEC_HELP}; as module:attribute, the "
            f"module {module_name!r} could not be imported ({exc})"
        ) from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise DataError(f"--features {spec!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    factory = callable(obj) and not isinstance(obj, FeatureMap) and takes_no_argument(obj)
    if isinstance(obj, type) or factory:
        with _user_code(spec, "called with no argument"):
            obj = obj()
    if not (isinstance(obj, FeatureMap) or callable(obj)):
        raise DataError(
            f"--features {spec!r}: expected a feature map or a callable obs -> (n, k), got "
            f"{type(obj).__name__}"
        )
    fmap = as_feature_map(obj)
    obs = np.asarray(observations)
    with _user_code(spec, f"on observations of shape {obs.shape[1:]}, dtype {obs.dtype}"):
        fmap.probe(obs)
    return fmap


@contextlib.contextmanager
def _user_code(spec: str, how: str) -> Iterator[None]:
    """The user's own code, named by ``spec``, failing on what it is given: a DataError
    saying so (``os:system`` or ``numpy:zeros`` are callables, not feature maps)."""
    try:
        yield
    except DataError:
        raise
    except (TypeError, ValueError, IndexError, KeyError, AttributeError, ArithmeticError) as exc:
        raise DataError(
            f"--features {spec!r}: expected a feature map or a callable obs -> (n, k); it fails "
            f"{how} ({type(exc).__name__}: {exc})"
        ) from exc


def takes_no_argument(fn: Any) -> bool:
    """A factory: a callable that takes no argument (a feature map takes observations)."""
    import inspect

    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return not any(
        p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
        for p in params
    )


def parse_features(
    spec: str, observations: np.ndarray, *, observation_space: Any = None
) -> FeatureMap:
    """The state feature map that ``spec`` names (see the module docstring).

    ``observations`` (n, ...) are the data's, for ranges and sizes; ``observation_space``
    (a Gymnasium space, optional) gives bounds and the number of states.
    """
    spec = str(spec).strip()
    kind, _, arg = spec.partition(":")
    obs = np.asarray(observations)
    if kind not in _KINDS:
        if arg:
            return _entry_point(spec, obs)
        raise DataError(f"--features: expected one of {SPEC_HELP}, got {spec!r}")
    if kind == "tabular":
        n = _positive(arg, "number of states", spec) if arg else None
        if obs.dtype.kind not in "iu" or obs.ndim != 1:
            raise DataError(
                f"--features {spec!r}: expected integer states (a Discrete observation space), "
                f"got observations of dtype {obs.dtype} and shape {obs.shape[1:]}; for such "
                "observations use --features rbf:K (a K-per-dimension Gaussian grid; with --env "
                "its bounds come from the observation space) or fourier:ORDER"
            )
        if n is None:
            n = getattr(observation_space, "n", None)
        return Tabular(int(n) if n is not None else int(obs.max()) + 1)
    if kind == "pendulum":
        if arg:
            raise DataError(f"--features {spec!r}: 'pendulum' takes no argument")

        return pendulum_features()[0]
    size, _, box = arg.partition(":")
    if not size:
        raise DataError(f"--features {spec!r}: expected {kind}:N, got no number")
    count = _positive(size, "count per dimension", spec) if kind == "rbf" else None
    if obs.dtype.kind not in "f" and obs.ndim == 1:
        raise DataError(
            f"--features {spec!r}: expected vector observations for {kind}, got integer "
            "states (use tabular)"
        )
    d = int(np.prod(obs.shape[1:])) if obs.ndim > 1 else 1
    if box:
        if kind != "rbf":
            raise DataError(f"--features {spec!r}: only rbf takes a box (rbf:K:l1,h1,...)")
        lo, hi = _box(box, spec, d)
    else:
        lo, hi = feature_bounds(obs, observation_space)
    if count is not None:
        return RBF.from_bounds(lo, hi, count)
    try:
        order = int(size)
    except ValueError:
        order = -1
    if order < 0 or str(order) != size:
        raise DataError(f"--features {spec!r}: expected a non-negative integer order, got {size!r}")
    return Fourier(lo, hi, order)
