"""``.npz`` archives of transitions: the index, CRC-32 checks, streamed member reads.

What :meth:`lstdmu.Transitions.save` and :func:`save_npz` write: one array per field,
named as the ``Transitions`` fields (or their common aliases, see
:data:`lstdmu.io.files.FIELD_ALIASES`), ``observations`` / ``next_observations`` of shape
``(n, *obs_shape)``, the others ``(n,)``. Uncompressed members are memory-mapped when
read in chunks; compressed ones (``np.savez_compressed``) are decompressed as a stream,
one chunk after the other. Never unpickled: object arrays are refused.

Integrity: the CRC-32 that the archive records for every member (``.npy`` header and
data) is recomputed: as the member is read by a whole load; in one streamed pass when
a chunked reader opens the file (memory-mapped members too), and again on a later pass
only if the file changed (device, inode, size, modification time). The end record's
member count must match the directory (a damaged directory could otherwise hide
members), and each local header must carry its member's name.

Memory: the compressed members' sizes in the zip directory are checked against
:mod:`lstdmu._limits` before anything is decompressed.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_open, open_regular
from .._limits import check_decoded_size
from ..data import FIELDS, Transitions
from ..errors import DataError
from ..registry import register
from ._common import REQUIRED, canonical_field, joined
from .reader import Reader

__all__ = ["NpzReader", "save_npz"]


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
    missing = [k for k in REQUIRED if k not in members]
    if missing:
        raise DataError(
            f"{source}: expected the fields {list(REQUIRED)}, missing {missing} "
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


@register("reader", "npz")
class NpzReader(Reader):
    """``.npz`` archives: memory-mapped or streamed chunks, every member's CRC-32 checked."""

    suffixes = (".npz",)
    what = "an .npz archive of transition arrays"

    def open(self, whole: bool) -> tuple[int, set[str]]:
        with open_regular(self.path) as fh:
            self._members, self._n = _npz_index(fh, self.source, whole)
            if not whole:  # a whole load checks the CRCs as it reads
                _verify_npz(fh, self._members, self.source)
            self._verified = _fingerprint(fh)
        return self._n, set(self._members)

    def chunks(self, chunk_size: int | None) -> Iterator[tuple[int, dict[str, Any]]]:
        source = self.source
        with open_regular(self.path) as fh:
            members, n = _npz_index(fh, source, chunk_size is None)
            if n != self._n:
                raise DataError(
                    f"{source}: expected {self._n} transitions (as when opened), got {n}: "
                    "the file changed"
                )
            if chunk_size is None:
                yield 0, _npz_whole(fh, members, source)
                return
            if _fingerprint(fh) != self._verified:  # changed since checked: check again
                _verify_npz(fh, members, source)
                self._verified = _fingerprint(fh)
            with _npz_readers(fh, members, source) as readers:
                for lo in range(0, n, chunk_size):
                    hi = min(n, lo + chunk_size)
                    yield lo, {k: r(lo, hi) for k, r in readers.items()}

    def save(self, data: Transitions | Iterable[Transitions], **options: Any) -> Path:
        if options:
            raise DataError(f"save: expected no options for an .npz file, got {sorted(options)}")
        return save_npz(data, self.path)


def save_npz(data: Transitions | Iterable[Transitions], path: str | os.PathLike) -> Path:
    """Write an uncompressed ``.npz`` (one array per ``Transitions`` field), atomically.

    A path without the ``.npz`` suffix gets it appended. Chunks are joined in memory.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    t = joined(data)
    arrays = {k: getattr(t, k) for k in FIELDS if getattr(t, k) is not None}
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path
