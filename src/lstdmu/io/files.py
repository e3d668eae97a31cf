"""Transitions in files, whole or in chunks: the format by the path, never unpickled.

Each format is a :class:`lstdmu.io.Reader` registered (kind ``"reader"``) by the module
that defines it: :mod:`lstdmu.io.npz` (``.npz``), :mod:`lstdmu.io.parquet` (``.parquet``,
``.pq``) and :mod:`lstdmu.io.minari` (``minari:DATASET_ID``). :func:`file_format` picks
the one whose suffix or prefix the path has; :func:`load`, :func:`save` and
:func:`read_chunks` go through it. :class:`ChunkReader` does what every chunked format
shares: the terminal flags and episode starts (from ``episode_starts``, else changes of
``episode_id``, else the ends ``terminations | truncations`` of the previous rows,
carried across chunks), the checks of ``Transitions``, and a ``DataError`` naming the
file for anything the format's library raises on a damaged file. Without
``terminations`` and ``truncations`` a file is accepted with a
:class:`NoTerminalInfoWarning`: nothing terminates, nothing is truncated.

Integrity: every load checks what it reads, and a mismatch is a ``DataError`` naming
the file and the member or column (CRC-32 of the ``.npz`` members, Parquet page
checksums and recorded columns: see each format's module). Only regular files are
opened: FIFOs, devices, sockets and folders, also behind a symlink, are refused by
name before anything is read.

Memory: what a file declares it decodes to is checked before anything is
decompressed, against a compression ratio (200x the file's size, at least 64 MiB)
and, for whole loads, an absolute cap (8 GiB); see :mod:`lstdmu._limits`
(``LSTDMU_MAX_COMPRESSION_RATIO``, ``LSTDMU_MAX_DECOMPRESSED_BYTES``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import registry
from ..data import Transitions, concatenate
from ..errors import DataError
from ._common import (
    FIELD_ALIASES,
    TERMINAL,
    build,
    canonical_field,
    check_transitions,
    expected_n_actions,
    starts_from_ends,
    warn_no_terminal_info,
)
from .minari import MinariReader
from .npz import NpzReader, save_npz
from .parquet import ParquetReader, save_parquet
from .reader import Reader

__all__ = [
    "FIELD_ALIASES",
    "ChunkReader",
    "canonical_field",
    "file_format",
    "load",
    "read_chunks",
    "reader_for",
    "save",
    "save_npz",
    "save_parquet",
]

NPZ_SUFFIXES = NpzReader.suffixes
PARQUET_SUFFIXES = ParquetReader.suffixes
MINARI_PREFIX = MinariReader.prefix

_NO_TERMINAL = "read as: no transition terminates or is truncated (every one bootstraps)"


def _readers() -> dict[str, type[Reader]]:
    return {name: registry.get("reader", name) for name in registry.names("reader")}


def file_format(path: str | os.PathLike) -> str:
    """The registered name of the format of ``path`` (``"npz"``, ``"parquet"``, ...).

    A format claims a prefix of the path string (``"minari:"``) or its extension;
    a path no format claims is refused with every claimed suffix and prefix.
    """
    readers = _readers()
    if isinstance(path, str):
        for name, cls in readers.items():
            if cls.prefix and path.startswith(cls.prefix):
                return name
    suffix = Path(path).suffix.lower()
    claims = [name for name, cls in readers.items() if suffix in {s.lower() for s in cls.suffixes}]
    if len(claims) > 1:
        raise DataError(
            f"{path}: expected one reader for the extension {suffix!r}, got {claims}: "
            "register one of them under another suffix"
        )
    if claims:
        return claims[0]
    suffixes = sorted({s.lower() for cls in readers.values() for s in cls.suffixes})
    listed = suffixes[0] if len(suffixes) == 1 else f"{', '.join(suffixes[:-1])} or {suffixes[-1]}"
    prefixes = [f"'{cls.prefix}DATASET_ID'" for cls in readers.values() if cls.prefix]
    also = f" (or {', '.join(prefixes)})" if prefixes else ""
    raise DataError(
        f"{path}: expected a path ending in {listed}{also}, "
        f"got the extension {suffix or '(none)'!r}"
    )


def reader_for(path: str | os.PathLike) -> Reader:
    """The registered reader of ``path``'s format, made for ``path``."""
    return registry.get("reader", file_format(path))(path)


def _as_bool(source: str, name: str, arr: np.ndarray) -> np.ndarray:
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind in "iu" and np.all((arr == 0) | (arr == 1)):
        return arr.astype(bool)
    found = f"dtype {arr.dtype}" if arr.dtype.kind not in "iu" else "values other than 0 and 1"
    raise DataError(f"{source}: field {name!r}: expected booleans (or 0/1 integers), got {found}")


def _complete(
    source: str, fields: dict[str, np.ndarray], first_start: bool, where: str
) -> tuple[Transitions, bool]:
    """Fill the terminal flags and episode starts of one chunk; also return its last end."""
    n = len(fields["actions"])
    for name in TERMINAL:
        if name in fields:
            fields[name] = _as_bool(source, name, np.asarray(fields[name]).reshape(-1))
            if len(fields[name]) != n:
                raise DataError(
                    f"{source}: field {name!r}: expected {n} values (as actions), "
                    f"got {len(fields[name])}"
                )
        else:
            fields[name] = np.zeros(n, dtype=bool)
    ends = fields["terminations"] | fields["truncations"]
    if fields.get("episode_starts") is None:
        fields["episode_starts"] = starts_from_ends(ends, first_start)
    t = build(source, fields, where)
    return t, bool(ends[-1])


def _episode_id_starts(ids: np.ndarray, previous: Any) -> np.ndarray:
    starts = np.empty(len(ids), dtype=bool)
    starts[0] = previous is None or ids[0] != previous
    starts[1:] = ids[1:] != ids[:-1]
    return starts


def _wrap_read_errors(source: str, what: str):
    """Turn anything a corrupted file makes the readers raise into a ``DataError``."""

    @contextlib.contextmanager
    def guard() -> Iterator[None]:
        try:
            yield
        except (DataError, FileNotFoundError, IsADirectoryError, PermissionError):
            raise
        except Exception as exc:  # BadZipFile, zlib.error, ArrowInvalid, struct.error, ...
            raise DataError(
                f"{source}: expected {what}, could not read it ({type(exc).__name__}: {exc})"
            ) from exc

    return guard()


# ==================================================================== readers
class ChunkReader:
    """A re-iterable source of ``Transitions`` chunks read from a file.

    Every ``iter()`` reads the file again from the start (LSPI reads its data once
    per iteration), holding at most one chunk in memory. Episode starts are those
    of the whole file: a chunk's first transition starts an episode only if the
    file says so. The file's layout is checked when the reader is made; values
    (finite, valid actions) chunk by chunk as they are read.

    Attributes
    ----------
    path : Path
    chunk_size : int
        At most this many transitions per chunk.
    n_transitions : int
        In the whole file.
    kind : str
        The format's registered name (:func:`file_format`).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        chunk_size: int,
        *,
        n_actions: int | None = None,
        action_space: Any = None,
        obs_shape: Sequence[int] | None = None,
        _whole: bool = False,
    ) -> None:
        if isinstance(chunk_size, bool) or int(chunk_size) < 1:
            raise DataError(f"chunk_size: expected a positive integer, got {chunk_size}")
        self.path = Path(path)
        self.chunk_size = int(chunk_size)
        self.kind = file_format(path)
        self._reader = registry.get("reader", self.kind)(path)
        if not self._reader.streams():
            chunked = [n for n, cls in _readers().items() if cls.streams()]
            raise DataError(
                f"{path}: read_chunks reads the formats {chunked}, not {self.kind} "
                "(read it whole with load)"
            )
        self.n_actions = expected_n_actions(n_actions, action_space)
        self.obs_shape = None if obs_shape is None else tuple(obs_shape)
        self._whole = _whole
        with _wrap_read_errors(str(self.path), self._reader.what):
            self.n_transitions, names = self._reader.open(_whole)
        if not names & set(TERMINAL):
            warn_no_terminal_info(str(self.path), _NO_TERMINAL)

    def __repr__(self) -> str:
        return (
            f"ChunkReader({str(self.path)!r}, chunk_size={self.chunk_size}, "
            f"n_transitions={self.n_transitions})"
        )

    def __iter__(self) -> Iterator[Transitions]:
        source = str(self.path)
        first, last_id = True, None
        raw = self._reader.chunks(None if self._whole else self.chunk_size)
        while True:
            with _wrap_read_errors(source, self._reader.what):
                item = next(raw, None)
            if item is None:
                return
            lo, fields = item
            hi = lo + len(fields["actions"])
            where = "" if hi - lo == self.n_transitions else f" (rows {lo}..{hi - 1})"
            if "episode_id" in fields:
                ids = fields.pop("episode_id")
                if "episode_starts" not in fields:
                    fields["episode_starts"] = _episode_id_starts(ids, last_id)
                last_id = ids[-1]
            t, first = _complete(source, fields, first, where)
            yield check_transitions(
                t, source, n_actions=self.n_actions, obs_shape=self.obs_shape, where=where
            )

    def read_all(self) -> Transitions:
        """Every chunk joined in memory."""
        return concatenate(self)


def read_chunks(
    path: str | os.PathLike,
    chunk_size: int,
    *,
    n_actions: int | None = None,
    action_space: Any = None,
    obs_shape: Sequence[int] | None = None,
) -> ChunkReader:
    """Read a file (``.npz``, Parquet, or another chunked format) as a re-iterable source
    of ``Transitions`` chunks.

    Pass it as ``data`` to any estimator or to :func:`lstdmu.lspi`: memory stays at
    one chunk whatever the file's size. See :class:`ChunkReader`.

    Parameters
    ----------
    path : .npz, .parquet or .pq file
    chunk_size : int
        At most this many transitions per chunk (Parquet may give fewer at row
        group boundaries).
    n_actions, action_space : optional
        When given, actions outside ``[0, n_actions)`` raise ``DataError``.
    obs_shape : optional
        When given, observations of another shape raise ``DataError``.
    """
    return ChunkReader(
        path, chunk_size, n_actions=n_actions, action_space=action_space, obs_shape=obs_shape
    )


def load(
    path: str | os.PathLike,
    *,
    n_actions: int | None = None,
    action_space: Any = None,
    obs_shape: Sequence[int] | None = None,
) -> Transitions:
    """Load transitions from a ``.npz``, a Parquet file or ``"minari:DATASET_ID"``.

    The format comes from the extension (or prefix): every registered reader. Every
    failure to find transitions of the documented layout raises
    :class:`lstdmu.DataError` naming the file; a missing file raises
    ``FileNotFoundError``. ``n_actions`` / ``action_space`` and ``obs_shape``, when
    given, are checked too.
    """
    reader = reader_for(path)
    if reader.streams():
        chunks = ChunkReader(
            path, 1, n_actions=n_actions, action_space=action_space, obs_shape=obs_shape,
            _whole=True,
        )  # fmt: skip
        return next(iter(chunks))
    t = reader.load()
    return check_transitions(
        t, str(path), n_actions=expected_n_actions(n_actions, action_space), obs_shape=obs_shape
    )


# ===================================================================== writers
def save(data: Transitions | Iterable[Transitions], path: str | os.PathLike, **kwargs: Any) -> Any:
    """Save transitions by extension: ``.npz``, ``.parquet`` / ``.pq``, or ``"minari:ID"``.

    Every file is written atomically (a temporary file in the same folder, then a
    rename): an interrupted save leaves the old file or the new one. Parquet
    accepts an iterable of chunks and streams it (option ``row_group_size``); ``.npz``
    joins chunks in memory. ``minari:ID`` passes ``kwargs`` to :func:`lstdmu.io.to_minari`.
    """
    return reader_for(path).save(data, **kwargs)
