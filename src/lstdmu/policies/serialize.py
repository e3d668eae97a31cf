"""Learnt rewards and policies to JSON plus ``.npz`` arrays, and back; never pickled.

``save_policy(policy, "out/expert")`` writes ``out/expert.json`` (the structure:
type, feature maps as their ``describe()``, references to arrays) and
``out/expert.<sha>.npz`` (the arrays, e.g. weights), named by the first 16 hex
digits of its SHA-256, which the JSON records (``sha256``) and loading checks.
The JSON carries a second digest, ``description_sha256``: the SHA-256 of its own
canonical form (every other field, keys sorted, no spaces), so the description
and the arrays reference are covered too. Before any basis is built, its size
is computed from the description and checked against the stored arrays (and
against the caps of :mod:`lstdmu.features`: ``MAX_FOURIER_FEATURES``,
``MAX_RBF_CENTERS``). The arrays are written first, then the JSON replaces the
old one atomically, then the old arrays file is removed (with any that an
interrupted save left): an interrupted save leaves the old pair or the new one,
both loadable. Files of version 1 (without ``description_sha256``) still load.

Supported: :class:`~lstdmu.policies.GreedyPolicy` (its ``StateAction`` basis must
be describable: Tabular, RBF, Fourier), ``TabularPolicy``, ``ConstantPolicy``,
``UniformPolicy``, :class:`lstdmu.policies.MixturePolicy` (of supported components),
:class:`~lstdmu.policies.nonparametric.TreeQPolicy` and
:class:`~lstdmu.policies.nonparametric.KernelQPolicy`
(fitted Q-iteration's and the kernel solver's: plain arrays, checked on loading),
and :class:`~lstdmu.policies.rewards.LinearReward`.

A reward file states the convention its reward was learnt under (see
:mod:`lstdmu.policies.rewards`): ``"terminal"`` (``"absorbing"`` or ``"self_loop"``) and
``"gamma"`` (a number, or null when unknown). A file without them (written before
they existed) loads as ``terminal="absorbing"`` (SPEC 2) and ``gamma=None``.
"""

from __future__ import annotations

import glob
import hashlib
import io
import json
import math
import os
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_path, read_regular
from .._json import read_json
from .._limits import check_decoded_size
from ..errors import DataError
from ..features import maps as _features
from ..features.maps import StateAction, from_description
from .base import (
    ConstantPolicy,
    GreedyPolicy,
    MixturePolicy,
    TabularPolicy,
    TabularStochasticPolicy,
    UniformPolicy,
)
from .nonparametric import KernelQPolicy, TreeQPolicy
from .rewards import LinearReward, LinearStateActionReward, check_convention

__all__ = ["load_policy", "load_reward", "save_policy", "save_reward"]

_FORMAT_VERSION = 2
_READABLE_VERSIONS = (1, 2)  # 1: no description digest
_DIGEST = "description_sha256"


def _canonical(doc: dict[str, Any]) -> bytes:
    """The JSON document without its description digest, in one canonical text."""
    body = {k: v for k, v in doc.items() if k != _DIGEST}
    return json.dumps(
        body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    ).encode()


def _json_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    return p if p.suffix == ".json" else p.with_name(p.name + ".json")


def _is_arrays_of(npz_path: Path, json_path: Path) -> bool:
    return (
        re.fullmatch(re.escape(json_path.stem) + r"\.[0-9a-f]{16}\.npz", npz_path.name) is not None
    )


def _referenced_arrays(json_path: Path) -> Path | None:
    """The arrays file an existing JSON points to (None if there is no readable one)."""
    try:
        name = read_json(json_path).get("arrays")
    except (OSError, ValueError, AttributeError, DataError):
        return None
    return json_path.with_name(name) if isinstance(name, str) and Path(name).name == name else None


def _describe(fmap: Any, who: str) -> dict[str, Any]:
    describe = getattr(fmap, "describe", None)
    if describe is None:
        raise DataError(f"{who}: expected a describable feature map, got {fmap!r}")
    return describe()


def _with_shape(spec: dict[str, Any], shape: tuple[int, ...] | None) -> dict[str, Any]:
    """``spec`` with the policy's ``observation_shape`` when it has one (files without
    the field load as before: shape unknown, only a 0-d observation is one)."""
    if shape is not None:
        spec["observation_shape"] = [int(d) for d in shape]
    return spec


def _shape_of(spec: dict[str, Any], where: str) -> tuple[int, ...] | None:
    shape = spec.get("observation_shape")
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


def _encode_policy(policy: Any, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
    def ref(name: str, value: np.ndarray) -> dict[str, str]:
        key = f"{prefix}{name}"
        arrays[key] = np.asarray(value)
        return {"array": key}

    if isinstance(policy, GreedyPolicy):
        return {
            "type": "GreedyPolicy",
            "psi_sa": _describe(policy.psi_sa, "GreedyPolicy.psi_sa"),
            "weights": ref("weights", policy.weights),
        }
    if isinstance(policy, TabularPolicy):
        return {
            "type": "TabularPolicy",
            "table": ref("table", policy.table),
            "n_actions": policy.n_actions,
        }
    if isinstance(policy, TabularStochasticPolicy):
        return {"type": "TabularStochasticPolicy", "probabilities": ref("probs", policy.table)}
    if isinstance(policy, ConstantPolicy):
        n = None if policy.n_actions is None else int(policy.n_actions)
        out = {"type": "ConstantPolicy", "action": policy.action, "n_actions": n}
        return _with_shape(out, policy.observation_shape)
    if isinstance(policy, UniformPolicy):
        out = {"type": "UniformPolicy", "n_actions": policy.n_actions}
        return _with_shape(out, policy.observation_shape)
    if isinstance(policy, MixturePolicy):
        return {
            "type": "MixturePolicy",
            "weights": ref("weights", policy.weights),
            "components": [
                _encode_policy(c, arrays, f"{prefix}c{i}.") for i, c in enumerate(policy.components)
            ],
        }
    if isinstance(policy, TreeQPolicy):
        return {
            "type": "TreeQPolicy",
            "mode": policy.mode,
            "n_actions": policy.n_actions,
            "n_inputs": policy.n_inputs,
            **{k: ref(k, getattr(policy, k)) for k in _TREE_ARRAYS},
        }
    if isinstance(policy, KernelQPolicy):
        out = {
            "type": "KernelQPolicy",
            "n_actions": policy.n_actions,
            "k": policy.k,
            "bandwidth": None if np.isinf(policy.bandwidth) else policy.bandwidth,
            **{k: ref(k, getattr(policy, k)) for k in _KERNEL_ARRAYS},
        }
        if policy.weights is not None:
            out["weights"] = ref("weights", policy.weights)
        return out
    cloned = _encode_cloned(policy, ref)
    if cloned is not None:
        return cloned
    raise DataError(
        "save_policy: expected a GreedyPolicy, TabularPolicy, TabularStochasticPolicy, "
        "ConstantPolicy, UniformPolicy, MixturePolicy, TreeQPolicy, KernelQPolicy or "
        f"ClonedPolicy, got "
        f"{type(policy).__name__}"
    )


_TREE_ARRAYS = ("feature", "threshold", "left", "right", "value", "roots", "tree_action")
_KERNEL_ARRAYS = ("points", "actions", "q", "mean", "scale")


# ------------------------------------------------ behaviour cloning's policy
_CLONED_ARRAYS = ("mean", "scale", "coef", "intercept", "classes")


def _encode_cloned(policy: Any, ref: Any) -> dict[str, Any] | None:
    """A :class:`~lstdmu.policies.cloned.ClonedPolicy` as its features' description and the
    logistic model's arrays; None for any other policy."""
    from .cloned import ClonedPolicy

    if not isinstance(policy, ClonedPolicy):
        return None
    m = policy.model
    arrays = {"mean": m.mean, "scale": m.scale, "coef": m.coef, "intercept": m.intercept,
              "classes": policy.classes}  # fmt: skip
    out = {
        "type": "ClonedPolicy",
        "features": _describe(policy.features, "ClonedPolicy.features"),
        "n_actions": policy.n_actions,
        **{name: ref(name, arrays[name]) for name in _CLONED_ARRAYS},
    }
    return _with_shape(out, policy.observation_shape)


def _decode_cloned(spec: dict[str, Any], arrays: dict[str, np.ndarray], where: str) -> Any:
    from .cloned import ClonedPolicy, LogisticModel

    k = described_size(spec["features"], f"{where}: features")
    got = {name: _array(spec[name], arrays, where) for name in _CLONED_ARRAYS}
    for name in ("mean", "scale"):
        _sized(got[name], k, where, name)
    if got["classes"].dtype.kind not in "iu":
        raise DataError(f"{where}: classes: expected integers, got {got['classes'].dtype}")
    n = spec["n_actions"]
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 2**20:
        raise DataError(f"{where}: n_actions: expected an integer in [2, 2^20], got {n!r:.80}")
    features = from_description(spec["features"])
    model = LogisticModel(got["mean"], got["scale"], got["coef"], got["intercept"])
    policy = ClonedPolicy(model, features, got["classes"], spec["n_actions"])
    shape = _shape_of(spec, where)
    if shape is not None:
        policy.observation_shape = shape
    return policy


def _write(
    path: str | os.PathLike, kind: str, body: dict[str, Any], arrays: dict[str, np.ndarray]
) -> Path:
    json_path = _json_path(path)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    blob = buf.getvalue()
    sha = hashlib.sha256(blob).hexdigest()
    npz_path = json_path.with_name(f"{json_path.stem}.{sha[:16]}.npz")
    doc = {
        "format": kind,
        "version": _FORMAT_VERSION,
        "arrays": npz_path.name,
        "sha256": sha,
        **body,
    }
    doc[_DIGEST] = hashlib.sha256(_canonical(doc)).hexdigest()
    text = json.dumps(doc, indent=2, allow_nan=False)
    previous = _referenced_arrays(json_path) if json_path.exists() else None
    fresh = npz_path.is_symlink() or not npz_path.exists()  # a link is replaced
    if fresh:
        with atomic_path(npz_path) as tmp:
            tmp.write_bytes(blob)
    try:
        with atomic_path(json_path) as tmp:
            tmp.write_text(text + "\n")
    except BaseException:
        if fresh:  # the old JSON still points to the old arrays
            npz_path.unlink(missing_ok=True)
        raise
    if previous is not None and previous != npz_path and _is_arrays_of(previous, json_path):
        previous.unlink(missing_ok=True)
    # arrays files that killed saves wrote but no JSON came to reference
    for orphan in json_path.parent.glob(f"{glob.escape(json_path.stem)}.*.npz"):
        if orphan != npz_path and _is_arrays_of(orphan, json_path):
            orphan.unlink(missing_ok=True)
    return json_path


def _check_arrays_size(blob: bytes, npz_path: Path) -> None:
    """The arrays' declared sizes (zip directory and ``.npy`` headers) against the caps.

    Checked before numpy decompresses anything (see :mod:`lstdmu._limits`).
    """
    fmt = np.lib.format
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        infos = zf.infolist()
        check_decoded_size(sum(i.file_size for i in infos), len(blob), str(npz_path))
        for info in infos:
            with zf.open(info) as fp:
                version = fmt.read_magic(fp)
                header = fmt.read_array_header_1_0 if version == (1, 0) else None
                header = header or fmt.read_array_header_2_0
                shape, _fortran, dtype = header(fp)
                nbytes = math.prod(shape) * dtype.itemsize
                if fp.tell() + nbytes != info.file_size:
                    raise DataError(
                        f"{npz_path}: member {info.filename}: expected "
                        f"{info.file_size - fp.tell()} bytes of data, as the archive records, "
                        f"got a header declaring {nbytes} (shape {shape}, dtype {dtype})"
                    )


def _read(path: str | os.PathLike, kind: str) -> tuple[Path, dict[str, Any], dict[str, np.ndarray]]:
    json_path = _json_path(path)
    try:
        doc = read_json(json_path)  # bounded size and nesting
    except DataError as exc:
        why = str(exc).removeprefix(f"{json_path}: ")
        raise DataError(f"{json_path}: expected a JSON document ({why})") from None
    if not isinstance(doc, dict) or doc.get("format") != kind:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise DataError(f"{json_path}: expected format {kind!r}, got {found!r}")
    version = doc.get("version")
    if isinstance(version, bool) or version not in _READABLE_VERSIONS:
        raise DataError(
            f"{json_path}: expected format version {_FORMAT_VERSION} (or 1), got {version!r}"
        )
    if version >= 2:
        try:
            digest = hashlib.sha256(_canonical(doc)).hexdigest()
        except ValueError as exc:  # NaN or infinity: never written by save_*
            raise DataError(f"{json_path}: expected finite numbers only ({exc})") from exc
        if doc.get(_DIGEST) != digest:
            raise DataError(
                f"{json_path}: field {_DIGEST!r}: expected the SHA-256 of the document's "
                f"description ({digest}), got {doc.get(_DIGEST)!r}: the file was changed or "
                "corrupted"
            )
    name = doc.get("arrays")
    if not isinstance(name, str) or Path(name).name != name:
        raise DataError(f"{json_path}: field 'arrays': expected a file name, got {name!r}")
    npz_path = json_path.with_name(name)
    recorded = doc.get("sha256")
    if not isinstance(recorded, str):
        raise DataError(f"{json_path}: field 'sha256': expected a hex digest, got {recorded!r}")
    blob = read_regular(npz_path, "arrays file")
    if hashlib.sha256(blob).hexdigest() != recorded:
        raise DataError(
            f"{npz_path}: expected the arrays whose SHA-256 {json_path.name} records "
            f"({recorded}), got a file with another content"
        )
    try:
        _check_arrays_size(blob, npz_path)
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except DataError:
        raise
    except Exception as exc:
        raise DataError(f"{npz_path}: expected an .npz of numeric arrays ({exc})") from exc
    return json_path, doc, arrays


# ------------------------------------------------------ sizes before building
def _int(desc: dict[str, Any], key: str, where: str, low: int = 0) -> int:
    value = desc.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise DataError(f"{where}: field {key!r}: expected an integer >= {low}, got {value!r:.80}")
    return value


def described_size(desc: Any, where: str) -> int:
    """The number of features a description would build, computed without building it.

    Refuses, by name, a description over the caps of :mod:`lstdmu.features`.
    """
    kind = desc.get("type") if isinstance(desc, dict) else None
    where = f"{where} ({kind})" if kind else where
    if kind == "Tabular":
        return _int(desc, "n_states", where, 1)
    if kind == "StateAction":
        return described_size(desc.get("base"), f"{where}.base") * _int(desc, "n_actions", where, 1)
    if kind == "RBF":
        centers = desc.get("centers")
        if not isinstance(centers, list) or not centers:
            raise DataError(f"{where}: field 'centers': expected a non-empty list of points")
        cap = _features.MAX_RBF_CENTERS
        if len(centers) > cap:
            raise DataError(
                f"{where}: expected at most MAX_RBF_CENTERS = {cap} centres, got {len(centers)}"
            )
        return len(centers) + int(bool(desc.get("bias", True)))
    if kind == "Fourier":
        low = desc.get("low")
        if not isinstance(low, list) or not low:
            raise DataError(f"{where}: field 'low': expected a non-empty list of bounds")
        order = _int(desc, "order", where, 0)
        n = (order + 1) ** len(low)  # Python integers: no overflow
        cap = _features.MAX_FOURIER_FEATURES
        if n > cap:
            raise DataError(
                f"{where}: expected at most MAX_FOURIER_FEATURES = {cap} features, got "
                f"(order + 1)^d = ({order} + 1)^{len(low)} = {n}"
            )
        return n
    if kind == "ScaledFeatures":
        n = described_size(desc.get("base"), f"{where}.base")
        for key in ("low", "high"):
            value = desc.get(key)
            if not isinstance(value, list) or len(value) != n:
                raise DataError(f"{where}: field {key!r}: expected a list of {n} numbers")
        return n
    raise DataError(
        f"{where}: expected a feature description of type Tabular, RBF, Fourier, "
        f"ScaledFeatures or StateAction, got {kind!r}"
    )


def _sized(array: np.ndarray, n: int, where: str, what: str) -> np.ndarray:
    if array.shape != (n,):
        raise DataError(
            f"{where}: {what}: expected shape ({n},) (as the description says), got {array.shape}"
        )
    return array


def _array(spec: Any, arrays: dict[str, np.ndarray], where: str) -> np.ndarray:
    if not isinstance(spec, dict) or spec.get("array") not in arrays:
        raise DataError(f"{where}: expected a reference to a stored array, got {spec!r}")
    return arrays[spec["array"]]


def _decode_policy(spec: Any, arrays: dict[str, np.ndarray], where: str) -> Any:
    if not isinstance(spec, dict):
        raise DataError(f"{where}: expected a policy object, got {type(spec).__name__}")
    kind = spec.get("type")
    try:
        if kind == "GreedyPolicy":
            n = described_size(spec["psi_sa"], f"{where}: psi_sa")
            weights = _sized(_array(spec["weights"], arrays, where), n, where, "weights")
            psi_sa = from_description(spec["psi_sa"])
            if not isinstance(psi_sa, StateAction):
                raise DataError(f"{where}: psi_sa: expected a StateAction description")
            return GreedyPolicy(weights, psi_sa)
        if kind == "TabularPolicy":
            return TabularPolicy(_array(spec["table"], arrays, where), spec["n_actions"])
        if kind == "TabularStochasticPolicy":
            return TabularStochasticPolicy(_array(spec["probabilities"], arrays, where))
        if kind == "ConstantPolicy":
            shape = _shape_of(spec, where)
            return ConstantPolicy(spec["action"], spec.get("n_actions"), observation_shape=shape)
        if kind == "UniformPolicy":
            return UniformPolicy(spec["n_actions"], observation_shape=_shape_of(spec, where))
        if kind == "MixturePolicy":
            if not isinstance(spec["components"], list):
                raise DataError(f"{where}: components: expected a list of policies")
            weights = _array(spec["weights"], arrays, where)
            _sized(weights, len(spec["components"]), where, "weights (one per component)")
            components = [
                _decode_policy(c, arrays, f"{where}.components[{i}]")
                for i, c in enumerate(spec["components"])
            ]
            return MixturePolicy(components, weights)
        if kind == "ClonedPolicy":
            return _decode_cloned(spec, arrays, where)
        if kind == "TreeQPolicy":
            return TreeQPolicy(
                *(_array(spec[k], arrays, where) for k in _TREE_ARRAYS),
                n_actions=spec["n_actions"], n_inputs=spec["n_inputs"], mode=spec["mode"],
            )  # fmt: skip
        if kind == "KernelQPolicy":
            bw = spec["bandwidth"]
            weights = spec.get("weights")
            return KernelQPolicy(
                *(_array(spec[k], arrays, where) for k in _KERNEL_ARRAYS),
                n_actions=spec["n_actions"], k=spec["k"],
                bandwidth=float("inf") if bw is None else bw,
                weights=None if weights is None else _array(weights, arrays, where),
            )  # fmt: skip
    except KeyError as exc:
        raise DataError(f"{where}: {kind}: expected a field {exc}, got none") from None
    raise DataError(
        f"{where}: expected a policy type among GreedyPolicy, TabularPolicy, "
        f"TabularStochasticPolicy, ConstantPolicy, UniformPolicy, MixturePolicy, TreeQPolicy, "
        f"KernelQPolicy, ClonedPolicy, got {kind!r}"
    )


def save_policy(policy: Any, path: str | os.PathLike) -> Path:
    """Write ``policy`` to ``PATH.json`` + ``PATH.<sha>.npz``; return the JSON's path."""
    arrays: dict[str, np.ndarray] = {}
    body = {"policy": _encode_policy(policy, arrays, "")}
    return _write(path, "lstdmu.policy", body, arrays)


def load_policy(path: str | os.PathLike) -> Any:
    """Read a policy written by :func:`save_policy` (give ``PATH`` or ``PATH.json``)."""
    json_path, doc, arrays = _read(path, "lstdmu.policy")
    try:
        return _decode_policy(doc.get("policy"), arrays, f"{json_path}: policy")
    except DataError:
        raise
    except (TypeError, ValueError) as exc:
        raise DataError(f"{json_path}: expected a valid policy description ({exc})") from exc


def save_reward(reward: LinearReward | Any, path: str | os.PathLike) -> Path:
    """Write a :class:`LinearReward` (theta and its feature map's ``describe()``), or a
    linear state-action reward ``R(s, a) = theta . psi(s, a)`` (one with ``theta`` and a
    ``psi_sa``, as CSI's), saved as :class:`~lstdmu.policies.rewards.LinearStateActionReward`."""
    if isinstance(reward, LinearReward):
        kind, features, key = "LinearReward", reward.phi, "phi"
    elif getattr(reward, "theta", None) is not None and isinstance(
        getattr(reward, "psi_sa", None), StateAction
    ):
        kind, features, key = "LinearStateActionReward", reward.psi_sa, "psi_sa"
    else:
        raise DataError(
            "save_reward: expected a LinearReward or a linear state-action reward (theta and "
            f"psi_sa), got {type(reward).__name__}"
        )
    terminal, gamma = check_convention(
        getattr(reward, "terminal", "absorbing"), getattr(reward, "gamma", None), "save_reward"
    )
    body = {
        "reward": {
            "type": kind,
            key: _describe(features, f"{kind}.{key}"),
            "theta": {"array": "theta"},
            "terminal": terminal,
            "gamma": gamma,
        }
    }
    return _write(path, "lstdmu.reward", body, {"theta": np.asarray(reward.theta)})


def load_reward(path: str | os.PathLike) -> LinearReward | LinearStateActionReward:
    """Read a reward written by :func:`save_reward`."""
    json_path, doc, arrays = _read(path, "lstdmu.reward")
    spec = doc.get("reward")
    where = f"{json_path}: reward"
    kinds = {"LinearReward": "phi", "LinearStateActionReward": "psi_sa"}
    kind = spec.get("type") if isinstance(spec, dict) else None
    if kind not in kinds:
        raise DataError(f"{where}: expected type among {sorted(kinds)}, got {spec!r:.80}")
    key = kinds[kind]
    try:
        n = described_size(spec.get(key), f"{where}: {key}")
        theta = _sized(_array(spec.get("theta"), arrays, where), n, where, "theta")
        features = from_description(spec[key])
        terminal, gamma = check_convention(
            spec.get("terminal", "absorbing"), spec.get("gamma"), where
        )
        if kind == "LinearReward":
            return LinearReward(theta, features, terminal=terminal, gamma=gamma)
        if terminal != "absorbing":
            raise DataError(
                f"{where}: terminal: expected 'absorbing' for R(s, a), got {terminal!r}"
            )
        return LinearStateActionReward(theta, features, gamma=gamma)
    except DataError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{where}: expected a valid {kind} description ({exc})") from exc
