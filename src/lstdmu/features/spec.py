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
``rbf:K@W``, ``rbf:K:box@W`` the same grid with every Gaussian's sigma ``W`` times
                           the box's range in each dimension (``rbf:7@0.1``: the
                           SCIRL/CSI mountain-car width; ``--auto``'s names)
``fourier:ORDER``          the Fourier basis of that order, over the same bounds
                           as ``rbf:K``
``pendulum``               the paper's pendulum basis (SPEC 3): 9 Gaussians + bias
``module:attribute``       a user's own map: a :class:`~lstdmu.features.FeatureMap`
                           instance, or a class or factory called with no argument
                           that returns one, of a class registered with
                           ``@lstdmu.registry.register("feature")``
=========================  =====================================================

A user's map is saved with the learnt policy and reward by its registered name, so
``lstdmu evaluate --import MODULE`` (and :func:`lstdmu.policies.serialize.load_policy`
once ``MODULE`` is imported) rebuilds it; a saved file never names a module to import.
A plain callable ``obs -> (n, k)`` (or a map of an unregistered class) could not be
saved so: it is refused, before any work, with an error saying to register a
``FeatureMap``. In Python, :func:`~lstdmu.features.as_feature_map` still wraps a plain
callable for fitting (only saving needs a registered class).

The names before the colon (``tabular``, ``rbf``, ...) are the parsers registered as
``"spec"`` in :mod:`lstdmu.registry`: ``@register("spec", "name")`` on a function
``(arg, observations, observation_space, spec) -> FeatureMap`` adds one.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Iterator
from typing import Any

import numpy as np

from .. import registry
from ..errors import DataError
from .bases import pendulum_features
from .maps import RBF, FeatureMap, Fourier, Tabular, _Callable, as_feature_map

__all__ = ["SPEC_HELP", "feature_bounds", "parse_features"]

SPEC_HELP = (
    "tabular[:N], rbf:K, rbf:K:l1,h1,..., rbf:K@WIDTH, fourier:ORDER, pendulum or module:attribute"
)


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


def _check_saveable(fmap: Any, spec: str) -> None:
    """A map ``lstdmu learn`` can save with the policy: of a registered class whose
    ``describe()`` works (a file names registered types only, never a module)."""
    try:
        fmap.describe()
    except DataError as exc:
        plain = not registry.is_registered("feature", fmap)
        what = "a plain callable" if isinstance(fmap, _Callable) else type(fmap).__name__
        raise DataError(
            f"--features {spec!r}: expected a FeatureMap of a registered class (lstdmu saves it "
            f"with the policy, and a saved file names registered types only), got {what}"
            + (
                ": decorate a FeatureMap subclass with @lstdmu.registry.register('feature') "
                "and give it _dense(obs), n_features and to_params(); then lstdmu evaluate "
                "--import MODULE loads its policies"
                if plain
                else f" ({exc})"
            )
        ) from None


def parse_features(
    spec: str, observations: np.ndarray, *, observation_space: Any = None
) -> FeatureMap:
    """The state feature map that ``spec`` names (see the module docstring).

    ``observations`` (n, ...) are the data's, for ranges and sizes; ``observation_space``
    (a Gymnasium space, optional) gives bounds and the number of states. A name before
    the first colon is looked up among the parsers registered as ``"spec"`` in
    :mod:`lstdmu.registry` (``fn(arg, observations, observation_space, spec)``); anything
    else with a colon is ``module:attribute``.
    """
    spec = str(spec).strip()
    kind, _, arg = spec.partition(":")
    obs = np.asarray(observations)
    parsers = registry.table("spec")
    if kind in parsers:
        return parsers[kind](arg, obs, observation_space, spec)
    if arg:
        fmap = _entry_point(spec, obs)
        _check_saveable(fmap, spec)
        return fmap
    raise DataError(f"--features: expected one of {SPEC_HELP}, got {spec!r}")


@registry.register("spec", "tabular")
def _tabular(arg: str, obs: np.ndarray, observation_space: Any, spec: str) -> Tabular:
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


@registry.register("spec", "pendulum")
def _pendulum(arg: str, obs: np.ndarray, observation_space: Any, spec: str) -> FeatureMap:
    if arg:
        raise DataError(f"--features {spec!r}: 'pendulum' takes no argument")
    return pendulum_features()[0]


def _vector_box(kind: str, arg: str, obs: np.ndarray, observation_space: Any, spec: str):
    """``(size text, low, high)`` of ``rbf:K[:box]`` and ``fourier:ORDER``."""
    size, _, box = arg.partition(":")
    if not size:
        raise DataError(f"--features {spec!r}: expected {kind}:N, got no number")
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
    return size, lo, hi


@registry.register("spec", "rbf")
def _rbf(arg: str, obs: np.ndarray, observation_space: Any, spec: str) -> RBF:
    arg, at, width_text = arg.partition("@")
    size = arg.partition(":")[0]
    count = _positive(size, "count per dimension", spec) if size else 0  # 0: refused below
    _, lo, hi = _vector_box("rbf", arg, obs, observation_space, spec)
    if not at:
        return RBF.from_bounds(lo, hi, count)
    try:
        width = float(width_text)
    except ValueError:
        width = float("nan")
    if not (np.isfinite(width) and width > 0):
        raise DataError(
            f"--features {spec!r}: expected a positive finite width at the end, after '@' "
            f"(rbf:K@W or rbf:K:box@W, W a share of the range, e.g. rbf:7@0.1), got "
            f"{width_text!r}"
        )
    # a dimension of zero range keeps sigma 1, as from_bounds' default does
    span = np.where(hi > lo, hi - lo, 1.0)
    return RBF.from_bounds(lo, hi, count, sigma=width * span)


@registry.register("spec", "fourier")
def _fourier(arg: str, obs: np.ndarray, observation_space: Any, spec: str) -> Fourier:
    size, lo, hi = _vector_box("fourier", arg, obs, observation_space, spec)
    try:
        order = int(size)
    except ValueError:
        order = -1
    if order < 0 or str(order) != size:
        raise DataError(f"--features {spec!r}: expected a non-negative integer order, got {size!r}")
    return Fourier(lo, hi, order)
