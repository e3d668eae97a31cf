"""How much memory a data file may make lstdmu allocate: checked before allocating.

A compressed ``.npz`` member or a Parquet column declares how large it is once
decoded (the zip directory's ``file_size`` and the ``.npy`` header's shape; the
footer's ``num_rows`` and column types). Those declarations are free to lie: a
587-byte archive can declare a 1 GiB member. Every loader (:func:`lstdmu.io.load`,
:func:`lstdmu.io.read_chunks`, :func:`lstdmu.policies.serialize.load_policy` and
``load_reward``) compares the declared decoded size with two caps before it
allocates anything, and refuses a file over either with a
:class:`~lstdmu.errors.DataError`:

- **ratio**: at most :data:`MAX_COMPRESSION_RATIO` (200) times the file's size,
  or :data:`FREE_BYTES` (64 MiB), whichever is larger. Real transitions compress
  20x at most (a random-policy GridWorld in Parquet: 22x; float observations:
  under 2x); a decompression bomb runs to 1000x and more.
- **absolute**: at most :data:`MAX_DECOMPRESSED_BYTES` (8 GiB) decoded at once
  (a whole load; chunked reads hold one chunk and are bounded by the ratio alone).

Both are overridable for one process: ``LSTDMU_MAX_COMPRESSION_RATIO`` and
``LSTDMU_MAX_DECOMPRESSED_BYTES`` (positive integers). Uncompressed ``.npz``
members are bounded by the file itself and not counted.
"""

from __future__ import annotations

import os

from .errors import DataError

__all__ = [
    "FREE_BYTES",
    "MAX_COMPRESSION_RATIO",
    "MAX_DECOMPRESSED_BYTES",
    "check_decoded_size",
    "decoded_limit",
]

MAX_COMPRESSION_RATIO = 200
MAX_DECOMPRESSED_BYTES = 8 * 2**30
FREE_BYTES = 64 * 2**20


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    if raw is None:
        return default
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value <= 0:
        raise DataError(f"{name}: expected a positive integer, got {raw!r}")
    return value


def decoded_limit(file_size: int, *, whole: bool = True) -> tuple[int, str]:
    """The most a file of ``file_size`` bytes may decode to, and the variable that sets it."""
    ratio = _env_int("LSTDMU_MAX_COMPRESSION_RATIO", MAX_COMPRESSION_RATIO)
    by_ratio = max(FREE_BYTES, ratio * int(file_size))
    if whole:
        cap = _env_int("LSTDMU_MAX_DECOMPRESSED_BYTES", MAX_DECOMPRESSED_BYTES)
        if cap < by_ratio:
            return cap, "LSTDMU_MAX_DECOMPRESSED_BYTES"
    return by_ratio, "LSTDMU_MAX_COMPRESSION_RATIO"


def check_decoded_size(declared: int, file_size: int, source: str, *, whole: bool = True) -> None:
    """Refuse a file that declares more decoded bytes than :func:`decoded_limit` allows."""
    limit, var = decoded_limit(file_size, whole=whole)
    if declared > limit:
        if var == "LSTDMU_MAX_DECOMPRESSED_BYTES":
            how = f"{var} = {limit}"
        else:
            ratio = _env_int(var, MAX_COMPRESSION_RATIO)
            how = f"the larger of {FREE_BYTES} and {var} = {ratio} x the file's {file_size} bytes"
        raise DataError(
            f"{source}: expected at most {limit} bytes once decompressed ({how}), got a file "
            f"declaring {declared} bytes: a damaged file or a decompression bomb (if the file "
            f"is genuine, raise {var})"
        )
