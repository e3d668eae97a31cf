"""The contract of a file format: which paths it claims, how it reads and writes them.

A format is a subclass of :class:`Reader`, registered where it is defined::

    from lstdmu.io import Reader
    from lstdmu.registry import register

    @register("reader", "csv")
    class CsvReader(Reader):
        suffixes = (".csv",)
        what = "a CSV file of transitions"

        def open(self, whole): ...    # check the layout: (n_transitions, fields present)
        def chunks(self, chunk_size): ...  # (first row, {field: array}) in order
        def save(self, data, **options): ...

:func:`lstdmu.io.load`, :func:`~lstdmu.io.save`, :func:`~lstdmu.io.read_chunks` and the
command line then read and write it by its suffix (or prefix, e.g. ``minari:``).

A format read in chunks implements :meth:`Reader.open` and :meth:`Reader.chunks`: the
chunks hold raw arrays named as the :class:`~lstdmu.Transitions` fields (or their common
aliases' targets) and optionally ``"episode_id"``; :class:`lstdmu.io.ChunkReader` does
the rest for every format alike (terminal flags, episode starts carried across chunks,
the checks of ``Transitions``, the actions and the shape, and any unexpected exception
of the format's library turned into a ``DataError`` naming the file). A format that
cannot be read in chunks implements :meth:`Reader.load` instead.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from typing import Any, ClassVar

from ..data import Transitions
from ..errors import DataError

__all__ = ["Reader"]


class Reader:
    """One file format; an instance reads or writes one path.

    Attributes
    ----------
    suffixes : tuple of str
        The extensions the format claims, lower case with the dot (``(".npz",)``).
    prefix : str
        Or a prefix of the path string (``"minari:"``); ``""`` for none.
    what : str
        What a file of the format is, for error messages ("an .npz archive of ...").
    """

    suffixes: ClassVar[tuple[str, ...]] = ()
    prefix: ClassVar[str] = ""
    what: ClassVar[str] = "a file of transitions"

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = path
        self.source = str(path)

    @classmethod
    def streams(cls) -> bool:
        """Whether the format is read in chunks (it implements :meth:`chunks`)."""
        return cls.chunks is not Reader.chunks

    def open(self, whole: bool) -> tuple[int, set[str]]:
        """Check the file's layout before any data is read.

        Returns the number of transitions and the fields present (``Transitions`` field
        names, and ``"episode_id"``). ``whole``: the file is about to be read at once, so
        the absolute cap of :mod:`lstdmu._limits` applies besides the ratio.
        """
        raise NotImplementedError(f"{type(self).__name__}.open")

    def chunks(self, chunk_size: int | None) -> Iterator[tuple[int, dict[str, Any]]]:
        """``(first row, fields)`` of consecutive chunks of at most ``chunk_size`` rows.

        ``None``: the whole file as one chunk. Called after :meth:`open`, once per pass.
        """
        raise NotImplementedError(f"{type(self).__name__}.chunks")

    def load(self) -> Transitions:
        """The whole file (formats that are not read in chunks)."""
        raise NotImplementedError(f"{type(self).__name__}.load")

    def save(self, data: Transitions | Iterable[Transitions], **options: Any) -> Any:
        """Write ``data`` to the path, atomically; returns what was written (its path)."""
        raise DataError(f"{self.source}: expected a format lstdmu can write, got a read-only one")
