"""One registry of the library's extension points: kind -> name -> class.

Each class registers itself where it is defined (``@register("feature")``); a user's own
feature map, policy or algorithm registers the same way, from the user's module, and is
then found by name everywhere: descriptions in saved files, CLI options, ``--algorithm``.
A saved file names registered types only, so loading never imports a module a file names.

A description is ``{"type": NAME, "params": {...}}``. Older files wrote the parameters
beside ``"type"`` (``{"type": "RBF", "centers": ...}``); :func:`params_of` reads both.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from .errors import DataError

__all__ = ["KINDS", "describe", "get", "name_of", "names", "params_of", "register"]

# feature maps, policies, rewards, feature-expectation estimators, MDP solvers, selection
# rules, IRL algorithms, batch file readers
KINDS = ("feature", "policy", "reward", "estimator", "solver", "rule", "algorithm", "reader")

_TABLE: dict[str, dict[str, Any]] = {kind: {} for kind in KINDS}
_NAMES: dict[str, dict[Any, str]] = {kind: {} for kind in KINDS}

T = TypeVar("T")


def _kind(kind: str) -> str:
    if kind not in _TABLE:
        raise DataError(f"registry: expected a kind in {list(KINDS)}, got {kind!r}")
    return kind


def register(kind: str, name: str | None = None, *, replace: bool = False) -> Callable[[T], T]:
    """Decorator: register a class (or function) under ``name`` (default: its ``__name__``).

    A second registration of a name raises unless ``replace=True`` (re-importing a user
    module in a notebook registers the new class in place of the old).
    """
    _kind(kind)

    def add(obj: T) -> T:
        key = name or getattr(obj, "__name__", None)
        if not isinstance(key, str) or not key:
            raise DataError(f"registry: expected a non-empty name for {obj!r}, got {key!r}")
        old = _TABLE[kind].get(key)
        if old is not None and old is not obj and not replace:
            raise DataError(
                f"registry: {kind} {key!r} is already {_where(old)}; expected a new name "
                f"(or register(..., replace=True)), got {_where(obj)}"
            )
        if old is not None:
            _NAMES[kind].pop(old, None)
        _TABLE[kind][key] = obj
        _NAMES[kind].setdefault(obj, key)
        return obj

    return add


def _where(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind``, sorted."""
    return tuple(sorted(_TABLE[_kind(kind)]))


def get(kind: str, name: Any, where: str | None = None) -> Any:
    """The class registered as ``name``; an unknown name is refused with the known ones."""
    table = _TABLE[_kind(kind)]
    if isinstance(name, str) and name in table:
        return table[name]
    label = where or kind
    raise DataError(f"{label}: expected a {kind} type in {list(names(kind))}, got {name!r}")


def name_of(kind: str, obj: Any) -> str:
    """The registered name of ``obj``'s class (or of ``obj`` itself, if registered)."""
    table = _NAMES[_kind(kind)]
    for candidate in (obj, type(obj)):
        try:
            if candidate in table:
                return table[candidate]
        except TypeError:  # unhashable instance
            continue
    raise DataError(
        f"{kind}: expected an instance of a registered {kind} type {list(names(kind))}, "
        f"got {type(obj).__name__} (register it with @lstdmu.registry.register({kind!r}))"
    )


def describe(kind: str, obj: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """The description ``{"type": NAME, "params": params}`` of ``obj``."""
    return {"type": name_of(kind, obj), "params": dict(params)}


def params_of(desc: Any, where: str) -> tuple[str, dict[str, Any]]:
    """``(type name, params)`` of a description, new form or old flat form."""
    if not isinstance(desc, Mapping) or not isinstance(desc.get("type"), str):
        raise DataError(f"{where}: expected an object with a string 'type', got {desc!r:.80}")
    if "params" in desc:
        params = desc["params"]
        extra = sorted(set(desc) - {"type", "params"})
        if not isinstance(params, Mapping) or extra:
            raise DataError(
                f"{where}: expected {{'type', 'params': {{...}}}}, got keys {sorted(desc)}"
            )
        return desc["type"], dict(params)
    return desc["type"], {k: v for k, v in desc.items() if k != "type"}
