"""Tidy tables of a sweep's rows: CSV (exact round trip) and Parquet."""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..._atomic import atomic_open
from ...errors import DataError

__all__ = ["TABLE_COLUMNS", "read_table", "write_table"]

#: Leading columns of a tidy table, in this order, when present; the others follow sorted.
TABLE_COLUMNS = ("figure", "variant", "x", "run", "seed", "metric", "value")

_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(
    r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)",
    re.IGNORECASE,
)


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    names: set[str] = set()
    for row in rows:
        names.update(row)
    first = [c for c in TABLE_COLUMNS if c in names]
    return first + sorted(names - set(first))


def _cell(value: Any, where: str) -> str:
    if isinstance(value, np.generic):
        value = value.item()
    if value is None:
        return ""
    if type(value) is float:
        return repr(value)
    if type(value) in (str, bool, int):
        return str(value)
    raise DataError(f"{where}: expected str, int, float, bool or None, got {type(value).__name__}")


def _arrow_column(values: list[Any], name: str) -> Any:
    import pyarrow as pa

    values = [v.item() if isinstance(v, np.generic) else v for v in values]
    kinds = {type(v) for v in values if v is not None}
    if kinds == {bool}:
        return pa.array(values, pa.bool_())
    if kinds == {int}:
        if all(v is None or -(2**63) <= v < 2**63 for v in values):
            return pa.array(values, pa.int64())
    elif kinds and kinds <= {int, float}:
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else _cell(v, name) for v in values], pa.string())


def write_table(
    rows: Sequence[Mapping[str, Any]],
    path_csv: str | os.PathLike[str],
    path_parquet: str | os.PathLike[str] | None = None,
) -> list[str]:
    """Write the tidy table atomically as CSV (and Parquet if ``path_parquet`` is given).

    Columns: the union of the rows' keys, first those of ``TABLE_COLUMNS`` that are
    present (``figure, variant, x, run, seed, metric, value``), then the others sorted.
    CSV cells: floats as ``repr`` (exact round trip; ``nan``, ``inf``), ints and bools as
    ``str``, ``None`` (or a missing key) as an empty cell. Parquet column types: bool,
    int64, float64 (ints and floats mixed), else string (text, mixed types, ints beyond
    int64, cells written as in the CSV). Returns the columns.
    """
    columns = _columns(rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for i, row in enumerate(rows):
        writer.writerow([_cell(row.get(c), f"row {i}, column {c!r}") for c in columns])
    with atomic_open(Path(path_csv)) as fh:
        fh.write(buf.getvalue())
    if path_parquet is not None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({c: _arrow_column([row.get(c) for row in rows], c) for c in columns})
        with atomic_open(Path(path_parquet), "wb") as fh:
            pq.write_table(table, fh)
    return columns


def _parse_column(cells: list[str]) -> list[Any]:
    filled = [c for c in cells if c != ""]
    if filled and all(_FLOAT.fullmatch(c) for c in filled):
        return [
            None if c == "" else int(c) if _INT.fullmatch(c) else float(c)
            for c in cells  # ints stay ints, floats (written with repr) round-trip exactly
        ]
    if filled and all(c in ("True", "False") for c in filled):
        return [None if c == "" else c == "True" for c in cells]
    return [None if c == "" else c for c in cells]


def read_table(path_csv: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a table written by :func:`write_table` back into rows.

    A column whose non-empty cells all look numeric is parsed cell by cell (``int`` when
    the cell is an integer, else ``float``); one of only ``True``/``False`` as bools;
    others stay ``str``. Empty cells are ``None`` (so an empty string reads back as
    ``None``, and a text column of digits only reads back as numbers).
    """
    try:
        with open(path_csv, encoding="utf-8", newline="") as fh:
            lines = list(csv.reader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:  # not a table lstdmu wrote
        raise DataError(
            f"{path_csv}: expected a UTF-8 CSV table written by lstdmu, got one that does not "
            f"parse ({type(exc).__name__}: {exc})"
        ) from None
    if not lines:
        return []
    header, body = lines[0], lines[1:]
    for n, line in enumerate(body, start=2):
        if len(line) != len(header):
            raise DataError(f"{path_csv}, line {n}: expected {len(header)} cells, got {len(line)}")
    parsed = [_parse_column([line[j] for line in body]) for j in range(len(header))]
    return [dict(zip(header, values, strict=True)) for values in zip(*parsed, strict=True)]
