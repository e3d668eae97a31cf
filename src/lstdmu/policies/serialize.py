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

Every policy, reward and feature map is written as ``{"type": NAME, "params": {...}}``,
NAME the name its class is registered under in :mod:`lstdmu.registry` (``"policy"``,
``"reward"``, ``"feature"``); the class's ``to_data(arrays, prefix)`` gives the params
(arrays by reference) and ``from_data(params, arrays, where)`` reads them back (see
:mod:`lstdmu.policies._data`). Loading looks the type up and never imports a module a
file names: a type of one's own loads once the module registering it is imported. The
built-in ones: :class:`~lstdmu.policies.GreedyPolicy`, ``TabularPolicy``,
``TabularStochasticPolicy``, ``ConstantPolicy``, ``UniformPolicy``,
:class:`~lstdmu.policies.MixturePolicy` (of registered components),
:class:`~lstdmu.policies.nonparametric.TreeQPolicy` and
:class:`~lstdmu.policies.nonparametric.KernelQPolicy` (fitted Q-iteration's and the
kernel solver's: plain arrays, checked on loading),
:class:`~lstdmu.policies.cloned.ClonedPolicy` (behaviour cloning's), and the rewards
:class:`~lstdmu.policies.rewards.LinearReward` and ``LinearStateActionReward``.
Files of version 2 (flat descriptions, ``{"type": "RBF", "centers": ...}``) load too.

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

from .. import registry
from .._atomic import atomic_path, read_regular
from .._json import read_json
from .._limits import check_decoded_size
from ..errors import DataError
from ..features.maps import StateAction, described_size
from . import _data
from . import base as _base  # noqa: F401  (registers the policies of these modules)
from . import cloned as _cloned  # noqa: F401
from . import nonparametric as _nonparametric  # noqa: F401
from .rewards import LinearReward, LinearStateActionReward

# ref and array are what a policy's or reward's to_data / from_data of one's own use for
# its arrays (the .npz beside the JSON)
__all__ = ["array", "described_size", "load_policy", "load_reward", "ref", "save_policy",
           "save_reward"]  # fmt: skip
ref, array = _data.ref, _data.array

_FORMAT_VERSION = 3
# 1: no description digest; 2: descriptions flat ({"type": ..., field: ...}); 3: every
# description {"type": NAME, "params": {...}}, NAME registered (lstdmu.registry)
_READABLE_VERSIONS = (1, 2, 3)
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


def save_policy(policy: Any, path: str | os.PathLike) -> Path:
    """Write ``policy`` to ``PATH.json`` + ``PATH.<sha>.npz``; return the JSON's path."""
    arrays: dict[str, np.ndarray] = {}
    try:
        body = {"policy": _data.encode("policy", policy, arrays, "")}
    except DataError as exc:
        raise DataError(f"save_policy: {exc}") from None
    return _write(path, "lstdmu.policy", body, arrays)


def load_policy(path: str | os.PathLike) -> Any:
    """Read a policy written by :func:`save_policy` (give ``PATH`` or ``PATH.json``)."""
    json_path, doc, arrays = _read(path, "lstdmu.policy")
    try:
        return _data.decode("policy", doc.get("policy"), arrays, f"{json_path}: policy")
    except DataError:
        raise
    except (TypeError, ValueError) as exc:
        raise DataError(f"{json_path}: expected a valid policy description ({exc})") from exc


def save_reward(reward: LinearReward | Any, path: str | os.PathLike) -> Path:
    """Write a reward of a registered type (:class:`LinearReward`: theta and its feature
    map's description; :class:`~lstdmu.policies.rewards.LinearStateActionReward`), or a
    linear state-action reward ``R(s, a) = theta . psi(s, a)`` of another class (one with
    ``theta`` and a ``psi_sa``, as CSI's), saved as a ``LinearStateActionReward``."""
    if not registry.is_registered("reward", reward):
        if getattr(reward, "theta", None) is None or not isinstance(
            getattr(reward, "psi_sa", None), StateAction
        ):
            known = list(registry.names("reward"))
            raise DataError(
                f"save_reward: expected a reward of a registered type {known} or a linear "
                f"state-action reward (theta and psi_sa), got {type(reward).__name__}"
            )
        terminal = getattr(reward, "terminal", "absorbing")
        if terminal != "absorbing":
            raise DataError(f"save_reward: terminal: expected 'absorbing' for R(s, a), got "
                            f"{terminal!r}")  # fmt: skip
        gamma = getattr(reward, "gamma", None)
        reward = LinearStateActionReward(reward.theta, reward.psi_sa, gamma=gamma)
    arrays: dict[str, np.ndarray] = {}
    body = {"reward": _data.encode("reward", reward, arrays, "")}
    return _write(path, "lstdmu.reward", body, arrays)


def load_reward(path: str | os.PathLike) -> Any:
    """Read a reward written by :func:`save_reward`."""
    json_path, doc, arrays = _read(path, "lstdmu.reward")
    where = f"{json_path}: reward"
    try:
        return _data.decode("reward", doc.get("reward"), arrays, where)
    except DataError:
        raise
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: expected a valid reward description ({exc})") from exc
