"""Transitions in ``.npz`` and Parquet files: whole or in chunks, never unpickled.

``.npz`` (what :meth:`lstdmu.Transitions.save` writes): one array per field,
named as the ``Transitions`` fields, ``observations`` / ``next_observations`` of
shape ``(n, *obs_shape)``, the others ``(n,)``. Uncompressed members are
memory-mapped when read in chunks; compressed ones (``np.savez_compressed``) are
decompressed as a stream, one chunk after the other.

Parquet, one row per transition (flat columns, so pandas, polars or SQL read it
as it is):

==================================  =========================  ==========
column                              type                       required
==================================  =========================  ==========
``obs`` / ``next_obs``              integer (finite states)    one layout
``obs_0 .. obs_{d-1}``,             all one numeric type       or the
``next_obs_0 .. next_obs_{d-1}``                               other
``action``                          integer                    yes
``terminated``, ``truncated``       bool (or 0/1 integers)     see below
``episode_start``                   bool (or 0/1 integers)     no
``episode_id``                      integer (read only)        no
``reward``, ``weight``              numeric                    no
==================================  =========================  ==========

Observations of more than one dimension are flattened in C order; the schema
metadata key ``lstdmu.obs_shape`` (JSON list) gives their shape back. Other
columns are ignored (but see ``lstdmu.columns`` below). Episode starts come
from ``episode_start``, else from changes of ``episode_id``, else from the ends
(``terminated | truncated``) of the previous rows. Without ``terminated`` and
``truncated`` the file is accepted with a :class:`NoTerminalInfoWarning`: nothing
terminates, nothing is truncated (an ``.npz`` without ``terminations`` and
``truncations`` alike).

Integrity: every load checks what it reads, and a mismatch is a ``DataError``
naming the file and the member or column.

- ``.npz``: the CRC-32 that the archive records for every member (``.npy``
  header and data) is recomputed: as the member is read by :func:`load`; in one
  streamed pass when a :class:`ChunkReader` is made (memory-mapped members too),
  and again on a later pass only if the file changed (device, inode, size,
  modification time). The end record's member count must match the directory
  (a damaged directory could otherwise hide members), and each local header
  must carry its member's name.
- Parquet: :func:`save_parquet` writes page checksums (``write_page_checksum``)
  and reading verifies them (``page_checksum_verification``); it also records
  the columns and their types (metadata ``lstdmu.columns``, format
  ``transitions/2``), which the footer must agree with: a renamed or retyped
  column is refused, dropped ones are accepted (pyarrow keeps the metadata
  when a user drops columns).
- Only regular files are opened: FIFOs, devices, sockets and folders, also
  behind a symlink, are refused by name before anything is read.

Memory: what a file declares it decodes to (compressed ``.npz`` members: the zip
directory's sizes; Parquet: rows x column widths and the pages' sizes) is checked
before anything is decompressed, against a compression ratio (200x the file's size,
at least 64 MiB) and, for whole loads, an absolute cap (8 GiB); see
:mod:`lstdmu._limits` (``LSTDMU_MAX_COMPRESSION_RATIO``,
``LSTDMU_MAX_DECOMPRESSED_BYTES``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_open, open_regular
from .._json import loads_limited
from .._limits import check_decoded_size
from ..data import FIELDS, Transitions, concatenate
from ..errors import DataError
from ._common import (
    atomic_path,
    build,
    check_transitions,
    expected_n_actions,
    starts_from_ends,
    warn_no_terminal_info,
)

__all__ = ["ChunkReader", "file_format", "load", "read_chunks", "save", "save_npz", "save_parquet"]

NPZ_SUFFIXES = (".npz",)
PARQUET_SUFFIXES = (".parquet", ".pq")
MINARI_PREFIX = "minari:"

_REQUIRED = ("observations", "actions", "next_observations")
_TERMINAL = ("terminations", "truncations")
_OPTIONAL = ("episode_starts", "rewards", "weights")
_NPZ_FIELDS = _REQUIRED + _TERMINAL + _OPTIONAL
# The names other libraries give the same arrays (Gymnasium's step, d3rlpy, Minari,
# imitation, Stable-Baselines3 buffers): read as lstdmu's own.
FIELD_ALIASES = {
    "obs": "observations",
    "observation": "observations",
    "states": "observations",
    "next_obs": "next_observations",
    "next_observation": "next_observations",
    "next_states": "next_observations",
    "acts": "actions",
    "action": "actions",
    "terminals": "terminations",
    "terminated": "terminations",
    "timeouts": "truncations",
    "truncated": "truncations",
    "rews": "rewards",
    "reward": "rewards",
}
# A name whose meaning lstdmu cannot guess: refused with what to do instead.
_AMBIGUOUS = {
    "dones": "'dones' mixes episodes ended in the MDP with episodes cut by a time limit: "
    "rename it 'terminations' if the episodes ended in the MDP (a goal, a fall), "
    "'truncations' if a time limit cut them, or give both",
}


def canonical_field(key: str, source: str) -> str:
    """lstdmu's name for an array called ``key`` (itself, or the field it is an alias of)."""
    if key in _NPZ_FIELDS:
        return key
    if key in FIELD_ALIASES:
        return FIELD_ALIASES[key]
    if key in _AMBIGUOUS:
        raise DataError(f"{source}: {_AMBIGUOUS[key]}")
    raise DataError(
        f"{source}: expected only the fields {list(_NPZ_FIELDS)} (or their common aliases "
        f"{sorted(FIELD_ALIASES)}), got also {key!r}: rename it, e.g. "
        "np.savez(path, observations=..., actions=..., next_observations=..., "
        "terminations=..., truncations=...)"
    )

_NO_TERMINAL = "read as: no transition terminates or is truncated (every one bootstraps)"


def file_format(path: str | os.PathLike) -> str:
    """``"npz"``, ``"parquet"`` or ``"minari"``, from the extension (``DataError`` otherwise)."""
    if isinstance(path, str) and path.startswith(MINARI_PREFIX):
        return "minari"
    suffix = Path(path).suffix.lower()
    if suffix in NPZ_SUFFIXES:
        return "npz"
    if suffix in PARQUET_SUFFIXES:
        return "parquet"
    raise DataError(
        f"{path}: expected a path ending in .npz, .parquet or .pq (or 'minari:DATASET_ID'), "
        f"got the extension {suffix or '(none)'!r}"
    )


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
    for name in _TERMINAL:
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


# ======================================================================== npz
@dataclass(frozen=True)
class _Member:
    key: str
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran: bool
    offset: int | None  # absolute offset of the array data when stored uncompressed
    crc: int  # the archive's CRC-32 of the whole member (.npy header and data)
    size: int  # uncompressed bytes of the member
    header_len: int
    start: int | None  # absolute offset of the member's bytes when stored uncompressed

    @property
    def row_bytes(self) -> int:
        return self.dtype.itemsize * math.prod(self.shape[1:])


_BLOCK = 1 << 20  # CRC and whole reads go in blocks of 1 MiB


def _read_npy_header(fp: Any, source: str, key: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fp)
        else:
            raise DataError(
                f"{source}: field {key!r}: expected .npy format 1.0 or 2.0, got {version}"
            )
    except DataError:
        raise
    except Exception as exc:  # a damaged header: ValueError, TokenError, SyntaxError, ...
        raise DataError(
            f"{source}: field {key!r}: expected a .npy header, could not read it ({exc})"
        ) from exc
    if dtype.hasobject:
        raise DataError(
            f"{source}: field {key!r}: expected a plain numeric array, got dtype {dtype} "
            "(object arrays would need pickle, which lstdmu never loads)"
        )
    return tuple(int(d) for d in shape), bool(fortran), dtype


def _fingerprint(fh: Any) -> tuple[int, ...]:
    st = os.fstat(fh.fileno())
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _recorded_entries(fh: Any, size: int) -> int | None:
    """The number of members that the end-of-central-directory record gives (zip64 too)."""
    tail_len = min(size, 22 + 0xFFFF)
    fh.seek(size - tail_len)
    tail = fh.read(tail_len)
    i = tail.rfind(b"PK\x05\x06")
    if i < 0 or len(tail) - i < 22:
        return None  # zipfile says what is wrong
    (total,) = struct.unpack("<H", tail[i + 10 : i + 12])
    if total == 0xFFFF and i >= 20 and tail[i - 20 : i - 16] == b"PK\x06\x07":
        (where,) = struct.unpack("<Q", tail[i - 12 : i - 4])
        fh.seek(where)
        record = fh.read(56)
        if len(record) == 56 and record[:4] == b"PK\x06\x06":
            (total,) = struct.unpack("<Q", record[32:40])
    return total


def _npz_index(fh: Any, source: str, whole: bool = True) -> tuple[dict[str, _Member], int]:
    """The members of an open ``.npz`` (headers only), checked for the transitions layout.

    The compressed members' declared sizes are checked against :mod:`lstdmu._limits`
    before any of them is decompressed (``whole``: the absolute cap applies too).
    """
    size = os.fstat(fh.fileno()).st_size
    members: dict[str, _Member] = {}
    with zipfile.ZipFile(fh) as zf:
        infos = zf.infolist()
        # the directory's sizes first: nothing is decompressed for a file that lies in it
        packed = sum(i.file_size for i in infos if i.compress_type != zipfile.ZIP_STORED)
        check_decoded_size(packed, size, source, whole=whole)
        recorded = _recorded_entries(fh, size)
        if recorded is not None and recorded != len(infos):
            # a damaged central directory can hide members (e.g. the terminal flags)
            raise DataError(
                f"{source}: expected the {recorded} members that the archive's end record "
                f"gives, found {len(infos)} in its directory: the file is corrupted"
            )
        for info in infos:
            if not info.filename.endswith(".npy"):
                raise DataError(
                    f"{source}: expected only .npy members in the archive, got {info.filename!r}"
                )
            key = canonical_field(info.filename[:-4], source)
            if key in members:
                raise DataError(
                    f"{source}: field {key!r}: expected one member, got two "
                    f"({members[key].name!r} and {info.filename!r})"
                )
            start: int | None = None
            if info.compress_type == zipfile.ZIP_STORED:
                fh.seek(info.header_offset)
                local = fh.read(30)
                if len(local) != 30 or local[:4] != b"PK\x03\x04":
                    raise DataError(f"{source}: field {key!r}: expected a zip local header")
                n_name, n_extra = struct.unpack("<HH", local[26:30])
                if fh.read(n_name) != info.orig_filename.encode("utf-8"):
                    raise DataError(
                        f"{source}: field {key!r}: expected the member name {info.filename!r} "
                        "in its local header too, got another: the file is corrupted"
                    )
                start = info.header_offset + 30 + n_name + n_extra
                fh.seek(start)
                shape, fortran, dtype = _read_npy_header(fh, source, key)
                offset: int | None = fh.tell()
                header_len = offset - start
            else:
                with zf.open(info) as fp:
                    shape, fortran, dtype = _read_npy_header(fp, source, key)
                    header_len = fp.tell()
                offset = None
            nbytes = dtype.itemsize * math.prod(shape)
            if info.file_size != header_len + nbytes or (
                offset is not None and offset + nbytes > size
            ):
                raise DataError(
                    f"{source}: field {key!r}: expected {header_len + nbytes} bytes for an array "
                    f"of shape {shape} and dtype {dtype}, got {info.file_size} (truncated or "
                    "corrupted file)"
                )
            if len(shape) == 0:
                raise DataError(f"{source}: field {key!r}: expected shape (n, ...), got a scalar")
            members[key] = _Member(
                key, info.filename, shape, dtype, fortran, offset,
                info.CRC, info.file_size, header_len, start,
            )  # fmt: skip
    missing = [k for k in _REQUIRED if k not in members]
    if missing:
        raise DataError(
            f"{source}: expected the fields {list(_REQUIRED)}, missing {missing} "
            f"(found {sorted(members)})"
        )
    n = members["observations"].shape[0]
    for m in members.values():
        if m.shape[0] != n:
            raise DataError(
                f"{source}: field {m.key!r}: expected {n} rows (as observations), got {m.shape[0]}"
            )
    if n == 0:
        raise DataError(f"{source}: expected at least one transition, got an empty dataset")
    return members, n


def _crc_mismatch(source: str, m: _Member, crc: int) -> DataError:
    return DataError(
        f"{source}: field {m.key!r} (member {m.name}): expected the CRC-32 {m.crc:08x} that "
        f"the archive records, got {crc:08x}: the file is corrupted"
    )


def _member_blocks(fh: Any, zf: zipfile.ZipFile, m: _Member, source: str) -> Iterator[bytes]:
    """The member's bytes (``.npy`` header and data) in blocks, exactly ``m.size`` of them."""
    left = m.size
    if m.start is not None:  # stored: straight from the file
        fh.seek(m.start)
        while left:
            buf = fh.read(min(left, _BLOCK))
            if not buf:
                raise DataError(
                    f"{source}: field {m.key!r}: expected more data, the file is truncated"
                )
            left -= len(buf)
            yield buf
        return
    try:
        with zf.open(m.name) as fp:
            while left:
                buf = fp.read(min(left, _BLOCK))
                if not buf:
                    raise DataError(
                        f"{source}: field {m.key!r}: expected more data, the file is truncated"
                    )
                left -= len(buf)
                yield buf
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:  # bad stream or CRC
        raise DataError(
            f"{source}: field {m.key!r} (member {m.name}): expected a readable member, got "
            f"{type(exc).__name__}: {exc}: the file is corrupted"
        ) from exc


def _verify_npz(fh: Any, members: dict[str, _Member], source: str) -> None:
    """Stream every member once and compare its CRC-32 with the archive's."""
    with zipfile.ZipFile(fh) as zf:
        for m in members.values():
            crc = 0
            for buf in _member_blocks(fh, zf, m, source):
                crc = zlib.crc32(buf, crc)
            if crc != m.crc:
                raise _crc_mismatch(source, m, crc)


def _npz_whole(fh: Any, members: dict[str, _Member], source: str) -> dict[str, np.ndarray]:
    """Every member read once into memory, its CRC-32 checked on the way."""
    out = {}
    with zipfile.ZipFile(fh) as zf:
        for key, m in members.items():
            buf = bytearray(m.size)
            view, pos, crc = memoryview(buf), 0, 0
            for block in _member_blocks(fh, zf, m, source):
                view[pos : pos + len(block)] = block
                crc = zlib.crc32(block, crc)
                pos += len(block)
            if crc != m.crc:
                raise _crc_mismatch(source, m, crc)
            flat = np.frombuffer(buf, dtype=m.dtype, count=math.prod(m.shape), offset=m.header_len)
            out[key] = flat.reshape(m.shape, order="F" if m.fortran else "C")
    return out


def _stream_reader(fp: Any, m: _Member, source: str) -> Callable[[int, int], np.ndarray]:
    """Consecutive row ranges of a compressed member, decompressed as they are asked for."""
    _read_npy_header(fp, source, m.key)
    if m.fortran and len(m.shape) > 1:  # column-major rows are not contiguous: read it all
        whole = np.frombuffer(fp.read(), dtype=m.dtype).reshape(m.shape, order="F")
        return lambda lo, hi: np.array(whole[lo:hi])
    position = [0]

    def read(lo: int, hi: int) -> np.ndarray:
        assert lo == position[0], "rows are read in order"
        buf = fp.read((hi - lo) * m.row_bytes)
        if len(buf) != (hi - lo) * m.row_bytes:
            raise DataError(f"{source}: field {m.key!r}: expected more data, the file is truncated")
        position[0] = hi
        return np.frombuffer(buf, dtype=m.dtype).reshape((hi - lo, *m.shape[1:])).copy()

    return read


@contextlib.contextmanager
def _npz_readers(
    fh: Any, members: dict[str, _Member], source: str
) -> Iterator[dict[str, Callable[[int, int], np.ndarray]]]:
    with zipfile.ZipFile(fh) as zf, contextlib.ExitStack() as stack:
        readers: dict[str, Callable[[int, int], np.ndarray]] = {}
        for key, m in members.items():
            if m.offset is not None and m.row_bytes > 0:
                mm = np.memmap(
                    fh,
                    dtype=m.dtype,
                    mode="r",
                    offset=m.offset,
                    shape=m.shape,
                    order="F" if m.fortran else "C",
                )
                readers[key] = lambda lo, hi, mm=mm: np.array(mm[lo:hi])
            elif m.offset is not None:  # zero-width rows: nothing to map
                readers[key] = lambda lo, hi, m=m: np.empty((hi - lo, *m.shape[1:]), m.dtype)
            else:
                readers[key] = _stream_reader(stack.enter_context(zf.open(m.name)), m, source)
        yield readers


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


_NPZ_WHAT = "an .npz archive of transition arrays"
_PARQUET_WHAT = "a Parquet file of transitions"


# ==================================================================== parquet
@dataclass(frozen=True)
class _ParquetLayout:
    obs: list[str]
    next_obs: list[str]
    obs_shape: tuple[int, ...]
    scalars: dict[str, str]  # column -> Transitions field (or "episode_id")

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


def _parquet_layout(schema: Any, source: str) -> _ParquetLayout:
    import pyarrow as pa

    names = set(schema.names)
    if "obs" in names or "next_obs" in names:
        obs, nxt, shape = ["obs"], ["next_obs"], ()
        if not {"obs", "next_obs"} <= names:
            raise DataError(
                f"{source}: expected both columns 'obs' and 'next_obs', found {sorted(names)}"
            )
    else:
        obs, nxt = _obs_columns(names, "obs_"), _obs_columns(names, "next_obs_")
        if not obs or [c[4:] for c in obs] != [c[9:] for c in nxt]:
            raise DataError(
                f"{source}: expected observation columns obs_0..obs_{{d-1}} and the same "
                f"next_obs_0..next_obs_{{d-1}} (or obs / next_obs), found {sorted(names)}"
            )
        shape = (len(obs),)
        meta = schema.metadata or {}
        if _OBS_SHAPE_KEY in meta:
            try:
                shape = tuple(int(d) for d in loads_limited(meta[_OBS_SHAPE_KEY], "obs_shape"))
            except (ValueError, TypeError) as exc:
                raise DataError(
                    f"{source}: schema metadata lstdmu.obs_shape: expected a JSON list of "
                    f"integers, got {meta[_OBS_SHAPE_KEY]!r}"
                ) from exc
            if math.prod(shape) != len(obs) or any(d < 1 for d in shape):
                raise DataError(
                    f"{source}: schema metadata lstdmu.obs_shape: expected a shape of "
                    f"{len(obs)} elements (the obs_* columns), got {list(shape)}"
                )
    obs_type = schema.field(obs[0]).type
    for c in obs + nxt:
        t = schema.field(c).type
        if not (pa.types.is_integer(t) or pa.types.is_floating(t)):
            raise DataError(f"{source}: column {c!r}: expected integers or floats, got {t}")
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
    return _ParquetLayout(obs, nxt, shape, scalars)


def _batch_fields(batch: Any, layout: _ParquetLayout, source: str, lo: int) -> dict[str, Any]:
    cols: dict[str, np.ndarray] = {}
    for c in layout.columns:
        col = batch.column(c)
        if col.null_count:
            row = lo + int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise DataError(
                f"{source}: column {c!r}: expected a value in every row, got null at row {row}"
            )
        cols[c] = col.to_numpy(zero_copy_only=False)
    n = batch.num_rows
    fields: dict[str, Any] = {}
    for key, names in (("observations", layout.obs), ("next_observations", layout.next_obs)):
        if layout.obs_shape == ():
            fields[key] = cols[names[0]]
        else:
            fields[key] = np.column_stack([cols[c] for c in names]).reshape(n, *layout.obs_shape)
    for c, f in layout.scalars.items():
        fields[f] = cols[c]
    return fields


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
                            f"{source}: column {c!r} (row group {g}): expected {_PARQUET_WHAT}, "
                            f"could not read it ({type(inner).__name__}: {inner})"
                        )
    except Exception:  # the file itself is unreadable: the first message says it
        pass
    return DataError(
        f"{source}: expected {_PARQUET_WHAT}, could not read it ({type(exc).__name__}: {exc})"
    )


def _parquet_chunks(
    path: Path, chunk_size: int | None, layout: _ParquetLayout, n_rows: int
) -> Iterator[tuple[int, dict[str, Any]]]:
    source = str(path)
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
                    fields = _batch_fields(batch, layout, source, lo)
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


def _parquet_decoded_bytes(pf: Any, layout: _ParquetLayout) -> int:
    """What reading ``layout``'s columns declares to decode to: rows x widths, and pages.

    The row groups' ``total_byte_size`` (all columns), not the column chunks' sizes:
    pyarrow (26) aborts the process on building the metadata of some damaged
    column chunks (``RowGroupMetaData.column``), where reading them raises.
    """
    schema = pf.schema_arrow
    width = sum(max(1, schema.field(c).type.bit_width // 8) for c in layout.columns)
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


def _episode_id_starts(ids: np.ndarray, previous: Any) -> np.ndarray:
    starts = np.empty(len(ids), dtype=bool)
    starts[0] = previous is None or ids[0] != previous
    starts[1:] = ids[1:] != ids[:-1]
    return starts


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
        self.kind = file_format(self.path)
        if self.kind == "minari":
            raise DataError(f"{path}: read_chunks reads .npz and Parquet files, not Minari")
        self.n_actions = expected_n_actions(n_actions, action_space)
        self.obs_shape = None if obs_shape is None else tuple(obs_shape)
        self._whole = _whole
        self._open()

    def _open(self) -> None:
        source = str(self.path)
        if self.kind == "npz":
            with _wrap_read_errors(source, _NPZ_WHAT), open_regular(self.path) as fh:
                self._members, self.n_transitions = _npz_index(fh, source, self._whole)
                if not self._whole:  # a whole load checks the CRCs as it reads
                    _verify_npz(fh, self._members, source)
                self._verified = _fingerprint(fh)
            names = set(self._members)
        else:
            with _wrap_read_errors(source, _PARQUET_WHAT):
                self._layout, self.n_transitions = _parquet_open(self.path, self._whole)
            names = set(self._layout.scalars.values())
        if not names & set(_TERMINAL):
            warn_no_terminal_info(source, _NO_TERMINAL)

    def __repr__(self) -> str:
        return (
            f"ChunkReader({str(self.path)!r}, chunk_size={self.chunk_size}, "
            f"n_transitions={self.n_transitions})"
        )

    def _raw_chunks(self) -> Iterator[tuple[int, dict[str, Any]]]:
        if self.kind == "parquet":
            size = None if self._whole else self.chunk_size
            yield from _parquet_chunks(self.path, size, self._layout, self.n_transitions)
            return
        source = str(self.path)
        with open_regular(self.path) as fh:
            members, n = _npz_index(fh, source, self._whole)
            if n != self.n_transitions:
                raise DataError(
                    f"{source}: expected {self.n_transitions} transitions (as when opened), "
                    f"got {n}: the file changed"
                )
            if self._whole:
                yield 0, _npz_whole(fh, members, source)
                return
            if _fingerprint(fh) != self._verified:  # changed since checked: check again
                _verify_npz(fh, members, source)
                self._verified = _fingerprint(fh)
            with _npz_readers(fh, members, source) as readers:
                for lo in range(0, n, self.chunk_size):
                    hi = min(n, lo + self.chunk_size)
                    yield lo, {k: r(lo, hi) for k, r in readers.items()}

    def __iter__(self) -> Iterator[Transitions]:
        source = str(self.path)
        what = _NPZ_WHAT if self.kind == "npz" else _PARQUET_WHAT
        first, last_id = True, None
        raw = self._raw_chunks()
        while True:
            with _wrap_read_errors(source, what):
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
    """Read a ``.npz`` or Parquet file as a re-iterable source of ``Transitions`` chunks.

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

    The format comes from the extension. Every failure to find transitions of the
    documented layout raises :class:`lstdmu.DataError` naming the file; a missing
    file raises ``FileNotFoundError``. ``n_actions`` / ``action_space`` and
    ``obs_shape``, when given, are checked too.
    """
    kind = file_format(path)
    if kind == "minari":
        from .minari import from_minari

        t = from_minari(str(path)[len(MINARI_PREFIX) :])
        return check_transitions(
            t, str(path), n_actions=expected_n_actions(n_actions, action_space), obs_shape=obs_shape
        )
    reader = ChunkReader(
        path, 1, n_actions=n_actions, action_space=action_space, obs_shape=obs_shape, _whole=True
    )
    return next(iter(reader))


# ===================================================================== writers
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


def save_npz(data: Transitions | Iterable[Transitions], path: str | os.PathLike) -> Path:
    """Write an uncompressed ``.npz`` (one array per ``Transitions`` field), atomically.

    A path without the ``.npz`` suffix gets it appended. Chunks are joined in memory.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    t = _joined(data)
    arrays = {k: getattr(t, k) for k in FIELDS if getattr(t, k) is not None}
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def save(data: Transitions | Iterable[Transitions], path: str | os.PathLike, **kwargs: Any) -> Any:
    """Save transitions by extension: ``.npz``, ``.parquet`` / ``.pq``, or ``"minari:ID"``.

    Every file is written atomically (a temporary file in the same folder, then a
    rename): an interrupted save leaves the old file or the new one. Parquet
    accepts an iterable of chunks and streams it (option ``row_group_size``); ``.npz``
    joins chunks in memory. ``minari:ID`` passes ``kwargs`` to :func:`lstdmu.io.to_minari`.
    """
    kind = file_format(path)
    if kind == "minari":
        from .minari import to_minari

        return to_minari(_joined(data), str(path)[len(MINARI_PREFIX) :], **kwargs)
    if kind == "parquet":
        unknown = set(kwargs) - {"row_group_size"}
        if unknown:
            raise DataError(f"save: expected only row_group_size for Parquet, got {unknown}")
        return save_parquet(data, path, **kwargs)
    if kwargs:
        raise DataError(f"save: expected no options for an .npz file, got {sorted(kwargs)}")
    return save_npz(data, path)


def _joined(data: Transitions | Iterable[Transitions]) -> Transitions:
    return data if isinstance(data, Transitions) else concatenate(data)
