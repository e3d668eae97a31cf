"""Data in and out: files (``.npz``, Parquet), Minari datasets, other libraries' types.

- :func:`load` / :func:`save`: by extension, ``.npz`` or ``.parquet`` (or ``"minari:ID"``):
  every format is a :class:`Reader` registered by its module (``npz``, ``parquet``,
  ``minari``); a new format is one module that registers one (see :mod:`lstdmu.io.reader`).
- :func:`read_chunks`: a re-iterable source of chunks for data larger than memory.
- :func:`from_minari` / :func:`to_minari`: local Minari datasets (extra ``lstd-mu[minari]``).
- :func:`from_imitation`, :func:`from_d3rlpy`, :func:`to_imitation_trajectories`:
  duck-typed conversions; neither library is imported.

Untrusted files are safe to read: what a file declares it decompresses to is checked
before anything is allocated (200x its size, at least 64 MiB; 8 GiB for a whole load;
``LSTDMU_MAX_COMPRESSION_RATIO`` / ``LSTDMU_MAX_DECOMPRESSED_BYTES``, see
:mod:`lstdmu._limits`), JSON is bounded in size and nesting (:mod:`lstdmu._json`), and
a Minari dataset never builds the environment its metadata names.
"""

from __future__ import annotations

from . import npz, parquet  # noqa: F401  (each registers its reader)
from ._common import NoTerminalInfoWarning, atomic_path, check_transitions
from .adapters import (
    ImitationTrajectory,
    from_d3rlpy,
    from_imitation,
    to_imitation_trajectories,
)
from .files import ChunkReader, load, read_chunks, save, save_npz, save_parquet
from .minari import from_minari, to_minari
from .reader import Reader
from .summary import summarize

__all__ = [
    "ChunkReader",
    "ImitationTrajectory",
    "NoTerminalInfoWarning",
    "Reader",
    "atomic_path",
    "check_transitions",
    "from_d3rlpy",
    "from_imitation",
    "from_minari",
    "load",
    "read_chunks",
    "save",
    "save_npz",
    "save_parquet",
    "summarize",
    "to_imitation_trajectories",
    "to_minari",
]
