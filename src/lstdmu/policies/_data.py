"""What a policy's or reward's ``to_data`` / ``from_data`` share: array references into
the ``.npz`` beside the JSON, sizes checked against descriptions before anything is
built, feature maps by their registered descriptions, nested policies by the registry.

``to_data(arrays, prefix) -> params``: the JSON-serialisable parameters, arrays put
into ``arrays`` under ``prefix + name`` (:func:`ref`). ``from_data(params, arrays,
where)``: the object again; ``where`` names the place in the file for messages.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import registry
from ..errors import DataError
from ..features import maps

__all__ = ["array", "decode", "encode", "feature_map", "features_of", "ref", "shape_of",
           "sized", "with_shape"]  # fmt: skip


def ref(arrays: dict[str, np.ndarray], prefix: str, name: str, value: Any) -> dict[str, str]:
    """Store ``value`` as array ``prefix + name``; the reference the JSON holds."""
    key = f"{prefix}{name}"
    arrays[key] = np.asarray(value)
    return {"array": key}


def array(spec: Any, arrays: dict[str, np.ndarray], where: str) -> np.ndarray:
    """The stored array a reference names."""
    if not isinstance(spec, dict) or spec.get("array") not in arrays:
        raise DataError(f"{where}: expected a reference to a stored array, got {spec!r:.80}")
    return arrays[spec["array"]]


def sized(value: np.ndarray, n: int, where: str, what: str) -> np.ndarray:
    if value.shape != (n,):
        raise DataError(
            f"{where}: {what}: expected shape ({n},) (as the description says), got {value.shape}"
        )
    return value


def with_shape(params: dict[str, Any], shape: tuple[int, ...] | None) -> dict[str, Any]:
    """``params`` with the policy's ``observation_shape`` when it has one (files without
    the field load as before: shape unknown, only a 0-d observation is one)."""
    if shape is not None:
        params["observation_shape"] = [int(d) for d in shape]
    return params


def shape_of(params: dict[str, Any], where: str) -> tuple[int, ...] | None:
    shape = params.get("observation_shape")
    if shape is None:
        return None
    if (
        not isinstance(shape, list)
        or len(shape) > 8
        or not all(isinstance(d, int) and not isinstance(d, bool) and 0 < d <= 2**31 for d in shape)
    ):
        raise DataError(
            f"{where}: observation_shape: expected a list of at most 8 positive integers, "
            f"got {str(shape)[:80]}"
        )
    return tuple(shape)


def features_of(fmap: Any, who: str) -> dict[str, Any]:
    """A feature map's description (a DataError saying how to make it describable)."""
    describe = getattr(fmap, "describe", None)
    if describe is None:
        raise DataError(f"{who}: expected a describable feature map, got {fmap!r}")
    return describe()


def feature_map(desc: Any, where: str, n: int | None = None) -> Any:
    """The map ``desc`` describes; with ``n``, its size is checked to be ``n`` first."""
    if n is not None:
        k = maps.described_size(desc, where)
        if k != n:
            raise DataError(f"{where}: expected {n} features (as the arrays), got {k}")
    return maps.from_description(desc, where)


def encode(kind: str, obj: Any, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
    """``{"type": NAME, "params": obj.to_data(arrays, prefix)}``, NAME its registered name."""
    name = registry.name_of(kind, obj)
    return {"type": name, "params": obj.to_data(arrays, prefix)}


def decode(kind: str, desc: Any, arrays: dict[str, np.ndarray], where: str) -> Any:
    """The object of a description: the class registered under its type (never imported)."""
    name, params = registry.params_of(desc, where)
    cls = registry.get(kind, name, where)
    here = f"{where} ({name})"
    try:
        return cls.from_data(params, arrays, here)
    except KeyError as exc:
        raise DataError(f"{here}: expected a field {exc}, got none") from None
