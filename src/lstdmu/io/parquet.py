"""Parquet files of transitions: the layout, chunks, the recorded schema, the writer.

One row per transition, so pandas, polars or SQL read it as it is:

==================================  =========================  ==========
column                              type                       required
==================================  =========================  ==========
``obs`` / ``next_obs``              integer (finite states)    one layout
``obs`` / ``next_obs``              list of numbers (a list,   or another
                                    large or fixed-size list)
``obs_0 .. obs_{d-1}``,             all one numeric type
``next_obs_0 .. next_obs_{d-1}``
``action``                          integer                    yes
``terminated``, ``truncated``       bool (or 0/1 integers)     see below
``episode_start``                   bool (or 0/1 integers)     no
``episode_id``                      integer (read only)        no
``reward``, ``weight``              numeric                    no
==================================  =========================  ==========

List columns are what pyarrow and pandas write for one observation per row
(``pa.table({"obs": list(obs)})``, ``DataFrame({"obs": list(obs)}).to_parquet``):
every row's list must have the same length (that of a fixed-size list, of the first
row, or of the shape recorded in ``lstdmu.obs_shape``), hold no nulls and no further
lists; ``obs`` and ``next_obs`` must be of one type. Observations of more than one
dimension are flattened in C order (into the ``obs_*`` columns or the lists); the
schema metadata key ``lstdmu.obs_shape`` (JSON list) gives their shape back. Other
columns are ignored (but see ``lstdmu.columns`` below). Episode starts come from
``episode_start``, else from changes of ``episode_id``, else from the ends
(``terminated | truncated``) of the previous rows.

Integrity: :func:`save_parquet` writes page checksums (``write_page_checksum``) and
reading verifies them (``page_checksum_verification``); it also records the columns
and their types (metadata ``lstdmu.columns``, format ``transitions/2``), which the
footer must agree with: a renamed or retyped column is refused, dropped ones are
accepted (pyarrow keeps the metadata when a user drops columns).

Memory: what the columns read declare they decode to (rows x column widths, and the
row groups' sizes, which count every value of a list column) is checked against
:mod:`lstdmu._limits` before any page is read.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import open_regular
from .._json import loads_limited
from .._limits import check_decoded_size
from ..data import Transitions
from ..errors import DataError
from ..registry import register
from ._common import atomic_path
from .reader import Reader

__all__ = ["ParquetReader", "save_parquet"]

_WHAT = "a Parquet file of transitions"


@dataclass(frozen=True)
class _ParquetLayout:
    obs: list[str]
    next_obs: list[str]
    obs_shape: tuple[int, ...] | None  # None: lists as long as the first row's
    scalars: dict[str, str]  # column -> Transitions field (or "episode_id")
    lists: bool = False  # obs / next_obs hold one observation per row as a list

    @property
    def columns(self) -> list[str]:
        return [*self.obs, *self.next_obs, *self.scalars]


_PQ_SCALARS = {
    "action": "actions",
    "terminated": "terminations",
    "truncated": "truncations",
    "episode_start": "episode_starts",
    "reward": "rewards",
    "weight": "weights",
    "episode_id": "episode_id",
}
_OBS_SHAPE_KEY = b"lstdmu.obs_shape"
_FORMAT_KEY = b"lstdmu.format"
_COLUMNS_KEY = b"lstdmu.columns"  # JSON [[name, arrow type], ...] as written
_FORMATS = (b"transitions/1", b"transitions/2")


def _obs_columns(names: set[str], prefix: str) -> list[str]:
    idx = sorted(int(c[len(prefix) :]) for c in names if _is_indexed(c, prefix))
    return [f"{prefix}{i}" for i in idx] if idx == list(range(len(idx))) else []


def _is_indexed(name: str, prefix: str) -> bool:
    return name.startswith(prefix) and name[len(prefix) :].isdigit()


def _is_list(t: Any) -> bool:
    import pyarrow as pa

    return pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)


def _recorded_shape(meta: dict, size: int | None, source: str, what: str) -> tuple[int, ...]:
    """The shape in ``lstdmu.obs_shape``, of ``size`` elements (any, if ``None``)."""
    try:
        shape = tuple(int(d) for d in loads_limited(meta[_OBS_SHAPE_KEY], "obs_shape"))
    except (ValueError, TypeError) as exc:
        raise DataError(
            f"{source}: schema metadata lstdmu.obs_shape: expected a JSON list of "
            f"integers, got {meta[_OBS_SHAPE_KEY]!r}"
        ) from exc
    if size is None:
        if not shape or any(d < 1 for d in shape):
            raise DataError(
                f"{source}: schema metadata lstdmu.obs_shape: expected a shape of positive "
                f"sizes ({what}), got {list(shape)}"
            )
    elif math.prod(shape) != size or any(d < 1 for d in shape):
        raise DataError(
            f"{source}: schema metadata lstdmu.obs_shape: expected a shape of "
            f"{size} elements ({what}), got {list(shape)}"
        )
    return shape


def _check_list_type(c: str, t: Any, source: str) -> None:
    import pyarrow as pa

    v = t.value_type
    if _is_list(v) or pa.types.is_nested(v):
        raise DataError(
            f"{source}: column {c!r}: expected one flat list of numbers per row (an "
            "observation; flatten more dimensions and give their shape in the schema "
            f"metadata lstdmu.obs_shape), got nested lists ({t}) from row 0"
        )
    if not (pa.types.is_integer(v) or pa.types.is_floating(v)):
        raise DataError(f"{source}: column {c!r}: expected lists of integers or floats, got {t}")
    if pa.types.is_fixed_size_list(t) and t.list_size < 1:
        raise DataError(f"{source}: column {c!r}: expected lists of at least one number, got {t}")


def _parquet_layout(schema: Any, source: str) -> _ParquetLayout:
    import pyarrow as pa

    names = set(schema.names)
    meta = schema.metadata or {}
    lists = False
    shape: tuple[int, ...] | None
    if "obs" in names or "next_obs" in names:
        obs, nxt, shape = ["obs"], ["next_obs"], ()
        if not {"obs", "next_obs"} <= names:
            raise DataError(
                f"{source}: expected both columns 'obs' and 'next_obs', found {sorted(names)}"
            )
        t = schema.field("obs").type
        if _is_list(t):
            lists = True
            _check_list_type("obs", t, source)
            size = t.list_size if pa.types.is_fixed_size_list(t) else None
            if _OBS_SHAPE_KEY in meta:
                shape = _recorded_shape(meta, size, source, "the lists of 'obs'")
            else:
                shape = None if size is None else (size,)
    else:
        obs, nxt = _obs_columns(names, "obs_"), _obs_columns(names, "next_obs_")
        if not obs or [c[4:] for c in obs] != [c[9:] for c in nxt]:
            raise DataError(
                f"{source}: expected observation columns obs_0..obs_{{d-1}} and the same "
                f"next_obs_0..next_obs_{{d-1}} (or obs / next_obs, integers or lists), found "
                f"{sorted(names)}"
            )
        shape = (len(obs),)
        if _OBS_SHAPE_KEY in meta:
            shape = _recorded_shape(meta, len(obs), source, "the obs_* columns")
    obs_type = schema.field(obs[0]).type
    for c in obs + nxt:
        t = schema.field(c).type
        if lists and _is_list(t):
            _check_list_type(c, t, source)
        elif not (pa.types.is_integer(t) or pa.types.is_floating(t)):
            want = "lists of numbers (as 'obs')" if lists else "integers or floats"
            raise DataError(f"{source}: column {c!r}: expected {want}, got {t}")
        if t != obs_type:
            raise DataError(
                f"{source}: column {c!r}: expected the type of {obs[0]!r} ({obs_type}) for every "
                f"observation column, got {t}"
            )
    if "action" not in names:
        raise DataError(f"{source}: expected a column 'action', found {sorted(names)}")
    scalars = {c: f for c, f in _PQ_SCALARS.items() if c in names}
    for c in scalars:
        t = schema.field(c).type
        if c in ("action", "episode_id"):
            ok = pa.types.is_integer(t)
            want = "integers"
        elif c in ("terminated", "truncated", "episode_start"):
            ok = pa.types.is_boolean(t) or pa.types.is_integer(t)
            want = "booleans (or 0/1 integers)"
        else:
            ok = pa.types.is_integer(t) or pa.types.is_floating(t)
            want = "numbers"
        if not ok:
            raise DataError(f"{source}: column {c!r}: expected {want}, got {t}")
    return _ParquetLayout(obs, nxt, shape, scalars, lists)


class _Width:
    """The length every observation list must have, and what sets it."""

    def __init__(self, layout: _ParquetLayout) -> None:
        shape = layout.obs_shape
        self.size = None if shape is None else math.prod(shape)
        self.origin = "" if shape is None else f"one observation of shape {shape}"

    def values(self, col: Any, c: str, source: str, lo: int) -> np.ndarray:
        """The ``(rows, size)`` numbers of a list column, every row's list checked."""
        import pyarrow.compute as pc

        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        if self.size is None:  # a list type: the first row sets the length
            if lengths[0] < 1:
                raise DataError(
                    f"{source}: column {c!r}: expected a list of at least one number per row, "
                    f"got an empty list at row {lo}"
                )
            self.size, self.origin = int(lengths[0]), f"as in row {lo} of {c!r}"
        bad = np.flatnonzero(lengths != self.size)
        if bad.size:
            r = int(bad[0])
            raise DataError(
                f"{source}: column {c!r}: expected a list of {self.size} numbers in every row "
                f"({self.origin}), got {int(lengths[r])} at row {lo + r}"
            )
        flat = pc.list_flatten(col)
        if flat.null_count:
            first = int(np.flatnonzero(flat.is_null().to_numpy(zero_copy_only=False))[0])
            raise DataError(
                f"{source}: column {c!r}: expected a number at every place of every list, got "
                f"a null in the list at row {lo + first // self.size}"
            )
        return flat.to_numpy(zero_copy_only=False).reshape(len(lengths), self.size)


def _batch_fields(
    batch: Any, layout: _ParquetLayout, source: str, lo: int, width: _Width
) -> dict[str, Any]:
    cols: dict[str, Any] = {}
    for c in layout.columns:
        col = batch.column(c)
        if col.null_count:
            row = lo + int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise DataError(
                f"{source}: column {c!r}: expected a value in every row, got null at row {row}"
            )
        cols[c] = col
    n = batch.num_rows
    fields: dict[str, Any] = {}
    for key, names in (("observations", layout.obs), ("next_observations", layout.next_obs)):
        if layout.lists:
            values = width.values(cols[names[0]], names[0], source, lo)
            shape = layout.obs_shape or (width.size,)
            fields[key] = values.reshape(n, *shape)
        elif layout.obs_shape == ():
            fields[key] = _numpy(cols[names[0]])
        else:
            columns = [_numpy(cols[c]) for c in names]
            fields[key] = np.column_stack(columns).reshape(n, *layout.obs_shape)
    for c, f in layout.scalars.items():
        fields[f] = _numpy(cols[c])
    return fields


def _numpy(col: Any) -> np.ndarray:
    return col.to_numpy(zero_copy_only=False)


def _parquet_file(fh: Any, pre_buffer: bool = False) -> Any:
    import pyarrow.parquet as pq

    # page CRCs (written by save_parquet) are checked as the pages are read
    return pq.ParquetFile(fh, pre_buffer=pre_buffer, page_checksum_verification=True)


def _parquet_culprit(path: Path, layout: _ParquetLayout, exc: Exception) -> DataError:
    """Name the column (and row group) that a failed read came from."""
    source = str(path)
    try:
        with open_regular(path) as fh:
            pf = _parquet_file(fh)
            for g in range(pf.metadata.num_row_groups):
                for c in layout.columns:
                    try:
                        pf.read_row_group(g, columns=[c])
                    except Exception as inner:
                        return DataError(
                            f"{source}: column {c!r} (row group {g}): expected {_WHAT}, "
                            f"could not read it ({type(inner).__name__}: {inner})"
                        )
    except Exception:  # the file itself is unreadable: the first message says it
        pass
    return DataError(f"{source}: expected {_WHAT}, could not read it ({type(exc).__name__}: {exc})")


def _check_recorded_schema(pf: Any, source: str) -> None:
    """Files of format ``transitions/2`` record their columns: the footer must agree."""
    meta = pf.schema_arrow.metadata or {}
    fmt = meta.get(_FORMAT_KEY)
    if fmt is None and _COLUMNS_KEY not in meta:
        return  # written by another program: nothing recorded to compare with
    if fmt not in _FORMATS:
        raise DataError(
            f"{source}: schema metadata lstdmu.format: expected one of "
            f"{[f.decode() for f in _FORMATS]}, got {fmt!r}"
        )
    if fmt == b"transitions/1" and _COLUMNS_KEY not in meta:
        return  # written before the columns were recorded
    try:
        recorded = [tuple(c) for c in loads_limited(meta[_COLUMNS_KEY], "lstdmu.columns")]
    except (KeyError, ValueError, TypeError) as exc:
        raise DataError(
            f"{source}: schema metadata lstdmu.columns: expected a JSON list of [name, type], "
            f"got {meta.get(_COLUMNS_KEY)!r:.200}"
        ) from exc
    arrow = [(f.name, str(f.type)) for f in pf.schema_arrow]
    names = list(pf.schema.names)
    want = dict(recorded)
    retyped = [(c, t) for c, t in arrow if c in want and want[c] != t]
    # Dropping columns (pyarrow keeps the metadata) is fine; a renamed one is not.
    missing = [c for c in want if c not in names]
    unrecorded = [c for c, _ in arrow if c not in want]
    if (
        retyped
        or (missing and unrecorded)
        or names != [c for c, _ in arrow]
        or len(set(names)) != len(names)
    ):
        raise DataError(
            f"{source}: expected the columns that the file records in its metadata "
            f"lstdmu.columns ({recorded}), got {arrow}: the file is corrupted (if the columns "
            "were changed on purpose, drop that metadata key)"
        )


def _byte_width(t: Any) -> int:
    """Decoded bytes per row of a column of type ``t`` (at least one value per list)."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(t):
        return t.list_size * _byte_width(t.value_type)
    if pa.types.is_list(t) or pa.types.is_large_list(t):  # offsets, and the row groups' sizes
        return (8 if pa.types.is_large_list(t) else 4) + _byte_width(t.value_type)
    return max(1, t.bit_width // 8)


def _parquet_decoded_bytes(pf: Any, layout: _ParquetLayout) -> int:
    """What reading ``layout``'s columns declares to decode to: rows x widths, and pages.

    The row groups' ``total_byte_size`` (all columns), not the column chunks' sizes:
    pyarrow (26) aborts the process on building the metadata of some damaged
    column chunks (``RowGroupMetaData.column``), where reading them raises.
    """
    schema = pf.schema_arrow
    width = sum(_byte_width(schema.field(c).type) for c in layout.columns)
    meta = pf.metadata
    pages = sum(meta.row_group(g).total_byte_size for g in range(meta.num_row_groups))
    return max(meta.num_rows * width, pages)


def _parquet_open(path: Path, whole: bool = True) -> tuple[_ParquetLayout, int]:
    with open_regular(path) as fh:
        pf = _parquet_file(fh)
        _check_recorded_schema(pf, str(path))
        layout = _parquet_layout(pf.schema_arrow, str(path))
        n = pf.metadata.num_rows
        # before any page is read: rows x column widths and the pages' decoded sizes
        size = os.fstat(fh.fileno()).st_size
        check_decoded_size(_parquet_decoded_bytes(pf, layout), size, str(path), whole=whole)
    if n == 0:
        raise DataError(f"{path}: expected at least one transition, got an empty dataset")
    return layout, n


@register("reader", "parquet")
class ParquetReader(Reader):
    """Parquet files: one row group decoded at a time, page checksums verified."""

    suffixes = (".parquet", ".pq")
    what = _WHAT

    def open(self, whole: bool) -> tuple[int, set[str]]:
        self._layout, self._n = _parquet_open(Path(self.path), whole)
        self._width = _Width(self._layout)  # kept across passes: every chunk alike
        return self._n, set(self._layout.scalars.values())

    def chunks(self, chunk_size: int | None) -> Iterator[tuple[int, dict[str, Any]]]:
        path, source, layout, n_rows = Path(self.path), self.source, self._layout, self._n
        with open_regular(path) as fh:
            try:
                # pre_buffer would read the whole file ahead: chunked reading must stay bounded
                pf = _parquet_file(fh, pre_buffer=chunk_size is None)
                if pf.metadata.num_rows != n_rows:
                    raise DataError(
                        f"{source}: expected {n_rows} transitions (as when opened), got "
                        f"{pf.metadata.num_rows}: the file changed"
                    )
                if chunk_size is None:
                    batches: Iterable[Any] = [pf.read(columns=layout.columns)]
                else:
                    batches = pf.iter_batches(batch_size=chunk_size, columns=layout.columns)
                lo = 0
                for batch in batches:
                    if batch.num_rows:
                        fields = _batch_fields(batch, layout, source, lo, self._width)
                        lo += batch.num_rows
                        yield lo - batch.num_rows, fields
            except (DataError, FileNotFoundError, PermissionError):
                raise
            except Exception as exc:  # ArrowInvalid, OSError (a page CRC), ...
                raise _parquet_culprit(path, layout, exc) from exc
        if lo != n_rows:
            raise DataError(
                f"{source}: expected {n_rows} rows (as the file's metadata records), read {lo}"
            )

    def save(self, data: Transitions | Iterable[Transitions], **options: Any) -> Path:
        unknown = set(options) - {"row_group_size"}
        if unknown:
            raise DataError(f"save: expected only row_group_size for Parquet, got {unknown}")
        return save_parquet(data, self.path, **options)


def _parquet_table(t: Transitions) -> Any:
    import pyarrow as pa

    n = len(t)
    cols: dict[str, Any] = {}
    if t.obs_shape == ():
        cols["obs"], cols["next_obs"] = t.observations, t.next_observations
    else:
        flat, nflat = t.observations.reshape(n, -1), t.next_observations.reshape(n, -1)
        cols.update({f"obs_{j}": flat[:, j] for j in range(flat.shape[1])})
        cols.update({f"next_obs_{j}": nflat[:, j] for j in range(nflat.shape[1])})
    cols["action"] = t.actions
    cols["terminated"] = t.terminations
    cols["truncated"] = t.truncations
    cols["episode_start"] = t.episode_starts
    if t.rewards is not None:
        cols["reward"] = t.rewards
    if t.weights is not None:
        cols["weight"] = t.weights
    table = pa.table({k: pa.array(np.ascontiguousarray(v)) for k, v in cols.items()})
    meta = {
        _FORMAT_KEY: b"transitions/2",
        _COLUMNS_KEY: json.dumps([[f.name, str(f.type)] for f in table.schema]).encode(),
    }
    if len(t.obs_shape) > 1:
        meta[_OBS_SHAPE_KEY] = json.dumps(list(t.obs_shape)).encode()
    return table.replace_schema_metadata(meta)


def save_parquet(
    data: Transitions | Iterable[Transitions],
    path: str | os.PathLike,
    *,
    row_group_size: int | None = None,
) -> Path:
    """Write transitions (or an iterable of chunks, streamed) to Parquet, atomically.

    ``row_group_size`` caps the rows per row group (pyarrow's default: 1M). Reading in
    chunks decodes one row group at a time, so it also bounds the reader's memory.
    """
    import pyarrow.parquet as pq

    from ..data import iter_chunks

    path = Path(path)
    with atomic_path(path) as tmp:
        writer = None
        try:
            for k, chunk in enumerate(iter_chunks(data)):
                table = _parquet_table(chunk)
                if writer is None:
                    writer = pq.ParquetWriter(tmp, table.schema, write_page_checksum=True)
                elif table.schema != writer.schema:
                    raise DataError(
                        f"{path}: chunk {k}: expected the columns of the first chunk "
                        f"({writer.schema.names}), got {table.schema.names}"
                    )
                writer.write_table(table, row_group_size=row_group_size)
        finally:
            if writer is not None:
                writer.close()
    return path
