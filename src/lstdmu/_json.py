"""One JSON reader for every file and option lstdmu parses: bounded size and nesting.

Python's ``json`` recurses once per nesting level, so a file of a few kilobytes of
``[[[[...`` raises ``RecursionError``; and a large file is read whole into memory. Every
JSON document lstdmu reads (run files, the folder lock, ``config.json``, checkpoints,
policy and reward files, ``--reset-options``) goes through :func:`loads_limited` or
:func:`read_json`, which refuse a document deeper than ``max_depth`` or larger than
``max_bytes`` with a :class:`~lstdmu.errors.DataError` before parsing it.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any

import numpy as np

from ._atomic import read_regular
from .errors import DataError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "loads_limited", "read_json"]

# Every document lstdmu writes is at most a few levels deep (a policy file: 6).
MAX_JSON_DEPTH = 64
# Policy files of the widest bases are a few MB; override with LSTDMU_MAX_JSON_BYTES.
MAX_JSON_BYTES = 256 * 2**20

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def _max_bytes() -> int:
    raw = os.environ.get("LSTDMU_MAX_JSON_BYTES")
    if raw is None:
        return MAX_JSON_BYTES
    try:
        value = int(raw)
    except ValueError:
        raise DataError(
            f"LSTDMU_MAX_JSON_BYTES: expected a positive integer, got {raw!r}"
        ) from None
    if value <= 0:
        raise DataError(f"LSTDMU_MAX_JSON_BYTES: expected a positive integer, got {raw!r}")
    return value


def nesting_depth(raw: bytes) -> int:
    """The deepest nesting of ``[`` / ``{`` in a JSON text, strings skipped."""
    code = np.frombuffer(_STRING.sub(b"", raw), dtype=np.uint8)
    steps = np.isin(code, (ord("["), ord("{"))).astype(np.int64)
    steps -= np.isin(code, (ord("]"), ord("}")))
    return int(np.cumsum(steps).max(initial=0))


def loads_limited(
    text: str | bytes,
    what: str,
    *,
    max_depth: int = MAX_JSON_DEPTH,
    max_bytes: int | None = None,
) -> Any:
    """Parse ``text`` as JSON, refusing what is too deep, too large or not JSON.

    ``what`` names the document in the error (``"checkpoint.json"``, ``"--reset-options"``).
    """
    raw = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    limit = _max_bytes() if max_bytes is None else max_bytes
    if len(raw) > limit:
        raise DataError(
            f"{what}: expected a JSON document of at most {limit} bytes "
            f"(LSTDMU_MAX_JSON_BYTES), got {len(raw)} bytes"
        )
    depth = nesting_depth(raw)
    if depth > max_depth:
        raise DataError(
            f"{what}: expected JSON nested at most {max_depth} levels deep, got {depth}"
        )
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise DataError(f"{what}: expected UTF-8 JSON text, got {exc}") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise DataError(f"{what}: expected valid JSON, got {exc}") from None


def read_json(
    path: str | os.PathLike, what: str | None = None, *, max_depth: int = MAX_JSON_DEPTH
) -> Any:
    """Read a regular file (no FIFO, device or folder) and parse it with the limits above."""
    name = what or str(path)
    limit = _max_bytes()
    try:
        size = os.stat(path).st_size
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise DataError(f"{name}: expected a readable file, got {exc.strerror or exc}") from None
    if size > limit:
        raise DataError(
            f"{name}: expected a JSON file of at most {limit} bytes "
            f"(LSTDMU_MAX_JSON_BYTES), got {size} bytes"
        )
    return loads_limited(read_regular(path, name), name, max_depth=max_depth, max_bytes=limit)
