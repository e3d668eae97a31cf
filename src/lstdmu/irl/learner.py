"""scikit-learn's estimator conventions for the library's learners: ``get_params``,
``set_params``, ``clone``, reprs, and ``save``/``load`` of a fitted learner's folder."""

from __future__ import annotations

import contextlib
import inspect
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .._params import short
from ..errors import DataError

__all__ = ["LearnerMixin"]


# ------------------------------------------------------------------ parameters
PARAMS_FILE = "params.json"
PARAMS_FORMAT = "lstdmu.learner"


class LearnerMixin:
    """scikit-learn's estimator conventions for a learner whose ``__init__`` stores its
    keyword parameters under their own names (and does nothing else)."""

    @classmethod
    def _get_param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return sorted(
            p.name for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        )  # fmt: skip

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor's parameters (``deep``: with ``name__sub`` entries of those
        that have ``get_params`` themselves, e.g. a scikit-learn classifier)."""
        out: dict[str, Any] = {}
        for name in self._get_param_names():
            value = getattr(self, name)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update((f"{name}__{k}", v) for k, v in value.get_params().items())
            out[name] = value
        return out

    def set_params(self, **params: Any) -> Any:
        """Set parameters (``name`` or ``name__sub``); checked by ``fit``, not here.
        Returns self."""
        valid = self._get_param_names()
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            name, sep, sub = key.partition("__")
            if name not in valid:
                raise ValueError(
                    f"{type(self).__name__}.set_params: expected a parameter among {valid}, "
                    f"got {name!r}"
                )
            if sep:
                nested.setdefault(name, {})[sub] = value
            else:
                setattr(self, name, value)
        for name, sub_params in nested.items():
            getattr(self, name).set_params(**sub_params)
        return self

    def __sklearn_tags__(self) -> Any:
        """scikit-learn's tags (>= 1.6): no estimator type of its own; ``fit`` takes
        ``Transitions``, not ``X, y`` arrays."""
        from sklearn.utils import Tags, TargetTags

        return Tags(estimator_type=None, target_tags=TargetTags(required=False),
                    non_deterministic=False)  # fmt: skip

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        parts = []
        for name in sig.parameters:  # in the signature's order
            if name not in self._get_param_names():
                continue
            value, default = getattr(self, name), sig.parameters[name].default
            if default is not inspect.Parameter.empty and _same(value, default):
                continue
            parts.append(f"{name}={short(value)}")
        fitted = " (fitted)" if hasattr(self, "policy_") else ""
        return f"{type(self).__name__}({', '.join(parts)}){fitted}"

    # -------------------------------------------------------------- save and load
    def save(self, folder: str | Path) -> Path:
        """Write a fitted learner to ``folder``: ``policy.json`` and ``reward.json``
        (:mod:`lstdmu.policies.serialize`, each with its ``.npz``) and ``params.json`` (the
        parameters: plain values as JSON, feature maps as their descriptions, anything
        else, e.g. a solver holding data, by its class name only). Returns the folder."""
        from .._atomic import atomic_open
        from ..policies.serialize import save_policy, save_reward

        if not hasattr(self, "policy_"):
            raise DataError(f"{type(self).__name__}.save: expected a fitted learner (call fit)")
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_policy(self.policy_, folder / "policy")
        reward = getattr(self, "reward_", None)
        if reward is not None:
            save_reward(reward, folder / "reward")
        doc = {
            "format": PARAMS_FORMAT,
            "version": 1,
            "class": type(self).__name__,
            "params": {name: _encode(getattr(self, name)) for name in self._get_param_names()},
            "reward": reward is not None,
        }
        with atomic_open(folder / PARAMS_FILE) as fh:
            json.dump(doc, fh, indent=2, allow_nan=False)
            fh.write("\n")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> Any:
        """A learner written by :meth:`save`: its parameters (those not saved, such as a
        solver, are None: set them before fitting again), ``policy_`` and ``reward_``
        (the other fitted attributes, such as ``result_``, are not kept)."""
        from .._json import read_json
        from ..policies.serialize import load_policy, load_reward

        folder = Path(folder)
        path = folder / PARAMS_FILE
        doc = read_json(path, str(path))
        if not isinstance(doc, dict) or doc.get("format") != PARAMS_FORMAT:
            found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            raise DataError(f"{path}: expected format {PARAMS_FORMAT!r}, got {found!r:.80}")
        if doc.get("class") != cls.__name__:
            found = doc.get("class")
            raise DataError(f"{path}: expected a saved {cls.__name__}, got {found!r:.80}")
        saved = doc.get("params")
        if not isinstance(saved, dict):
            raise DataError(f"{path}: params: expected an object, got {type(saved).__name__}")
        params = {}
        for name in cls._get_param_names():
            if name in saved:
                params[name] = _decode(saved[name], f"{path}: params.{name}")
        learner = cls(**params)
        learner.policy_ = load_policy(folder / "policy.json")
        if doc.get("reward"):
            learner.reward_ = load_reward(folder / "reward.json")
        return learner


def _same(value: Any, default: Any) -> bool:
    if value is default:
        return True
    if isinstance(value, np.ndarray) or isinstance(default, np.ndarray):
        return False
    try:
        return bool(value == default) and type(value) is type(default)
    except (TypeError, ValueError):
        return False


def _plain(value: Any) -> bool:
    if value is None or isinstance(value, bool | int | str):
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    return False


def _encode(value: Any) -> Any:
    """A parameter as JSON: plain values as they are (tuples as lists), numpy arrays as
    ``{"array": ...}``, describable feature maps as ``{"features": ...}``, other objects
    as ``{"unsaved": class name}``."""
    if isinstance(value, np.generic):
        value = value.item()
    if _plain(value):
        return {"tuple": list(value)} if isinstance(value, tuple) else value
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.size <= 100_000:
        return {"array": value.tolist(), "dtype": str(value.dtype)}
    describe = getattr(value, "describe", None)
    if callable(describe):
        with contextlib.suppress(DataError, TypeError, ValueError):
            return {"features": describe()}
    return {"unsaved": type(value).__name__}


def _decode(value: Any, where: str) -> Any:
    from ..features.maps import from_description

    if not isinstance(value, dict):
        return value
    if set(value) == {"tuple"} and isinstance(value["tuple"], list):
        return tuple(value["tuple"])
    if set(value) == {"array", "dtype"} and value["dtype"] in ("bool", "int64", "int32",
                                                                "float64", "float32"):  # fmt: skip
        try:
            return np.asarray(value["array"], dtype=value["dtype"])
        except (TypeError, ValueError) as exc:
            raise DataError(f"{where}: expected a numeric array ({exc})") from None
    if set(value) == {"features"}:
        return from_description(value["features"])
    if set(value) == {"unsaved"}:
        return None
    return value


# ------------------------------------------------------------------ progress
def bookkeeping(callback: Any) -> Any:
    """``callback`` marked as drawing nothing (:func:`lstdmu.fit`'s records for its
    checkpoint): given it, a ``verbose=None`` learner still shows its own bar."""
    callback._lstdmu_draws_nothing = True
    return callback


def shows_progress(verbose: bool | None, callback: Any = None) -> bool:
    """Whether ``fit`` asks for its bar (:func:`lstdmu._params.progress` still shows it on
    a terminal or in Jupyter only). ``True`` or ``False``: as given. ``None`` (the default):
    on, except where something else follows the loop or shares the terminal: a ``fit``
    given a ``callback`` (``lstdmu learn`` draws its own bar from it; not one marked
    :func:`bookkeeping`, as :func:`lstdmu.fit` passes without ``on_step``), inside another
    live display (rich then proxies ``sys.stderr``), in a worker process or thread (a
    sweep's tasks)."""
    import multiprocessing
    import sys
    import threading

    if verbose is not None:
        return bool(verbose)
    follower = callback is not None and not getattr(callback, "_lstdmu_draws_nothing", False)
    if follower or type(sys.stderr).__name__ == "FileProxy":
        return False
    return (
        multiprocessing.parent_process() is None
        and threading.current_thread() is threading.main_thread()
    )
