"""Size bombs: small data files that declare (or decompress to) far more than they hold.

Used by ``tests/test_limits.py`` and ``benchmarks/fuzz_io.py``; each builder writes one
file and returns its path. Loading any of them must raise ``DataError`` before the
memory is allocated.
"""

from __future__ import annotations

import hashlib
import json
import struct
import zlib
from pathlib import Path

import numpy as np

GIB = 2**30


def _npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def _deflate(chunks) -> tuple[bytes, int, int]:
    """Raw deflate of an iterable of byte blocks: (data, crc, uncompressed size)."""
    z = zlib.compressobj(9, zlib.DEFLATED, -15)
    out, crc, n = [], 0, 0
    for c in chunks:
        out.append(z.compress(c))
        crc = zlib.crc32(c, crc)
        n += len(c)
    out.append(z.flush())
    return b"".join(out), crc, n


def zip_bytes(members: list[tuple[str, bytes, int, int]]) -> bytes:
    """A zip of deflated members ``(name, data, crc, declared uncompressed size)``."""
    local, central, offset = [], [], 0
    for name, data, crc, usize in members:
        n = name.encode()
        head = struct.pack(
            "<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, 8, 0, 0x21, crc, len(data), usize, len(n), 0
        )
        central.append(
            struct.pack(
                "<4sHHHHHHIIIHHHHHII",
                b"PK\x01\x02",
                20,
                20,
                0,
                8,
                0,
                0x21,
                crc,
                len(data),
                usize,
                len(n),
                0,
                0,
                0,
                0,
                0,
                offset,
            )  # fmt: skip
            + n
        )
        local.append(head + n + data)
        offset += len(head) + len(n) + len(data)
    cd = b"".join(central)
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members), len(cd),
                      offset, 0)  # fmt: skip
    return b"".join(local) + cd + end


def _transition_members(n: int, big: str, big_data) -> list[tuple[str, bytes, int, int]]:
    """Members of a transitions ``.npz`` of ``n`` rows; ``big`` holds ``big_data`` blocks."""
    members = []
    for key, dtype in (
        ("observations", "<i8"), ("actions", "<i8"), ("next_observations", "<i8"),
        ("terminations", "|b1"), ("truncations", "|b1"),
    ):  # fmt: skip
        header = _npy_header((n,), dtype)
        nbytes = n * np.dtype(dtype).itemsize
        if key == big:
            data, crc, size = _deflate([header, *big_data(nbytes)])
            members.append((f"{key}.npy", data, crc, len(header) + nbytes))
        else:
            data, crc, size = _deflate([header, b"\0" * min(nbytes, 64)])
            members.append((f"{key}.npy", data, crc, len(header) + nbytes))
    return members


def npz_lying_directory(folder: Path, declared: int = GIB) -> Path:
    """A tiny ``.npz`` whose zip directory declares ``declared``-byte members (it holds none)."""
    n = declared // 8
    path = Path(folder) / "lying.npz"
    path.write_bytes(zip_bytes(_transition_members(n, "", lambda nb: [])))
    return path


def _zeros(nbytes: int, block: int = 1 << 22):
    while nbytes > 0:
        yield b"\0" * min(block, nbytes)
        nbytes -= block


def npz_deflate_bomb(folder: Path, nbytes: int = 256 * 2**20) -> Path:
    """An ``.npz`` whose observations really decompress to ``nbytes`` of zeros (~1000x)."""
    n = nbytes // 8
    path = Path(folder) / "deflate.npz"
    path.write_bytes(zip_bytes(_transition_members(n, "observations", _zeros)))
    return path


def parquet_rle_bomb(folder: Path, rows: int = 2**25) -> Path:
    """A Parquet file of ``rows`` constant rows: a few kB, ~0.9 GB once decoded."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    block = 2**20
    zeros = np.zeros(block, dtype=np.int64)
    flags = np.zeros(block, dtype=bool)
    table = pa.table({"obs": zeros, "next_obs": zeros, "action": zeros,
                      "terminated": flags, "truncated": flags})  # fmt: skip
    path = Path(folder) / "rle.parquet"
    with pq.ParquetWriter(path, table.schema, compression="zstd") as w:
        for _ in range(rows // block):
            w.write_table(table)
    return path


def policy_bomb(folder: Path, nbytes: int = 256 * 2**20) -> Path:
    """A consistent policy file (digests right) whose table decompresses to ``nbytes``."""
    from lstdmu.policies import TabularPolicy
    from lstdmu.policies.serialize import save_policy

    folder = Path(folder)
    json_path = save_policy(TabularPolicy(np.zeros(4, dtype=np.int64), n_actions=2),
                            folder / "bomb")  # fmt: skip
    doc = json.loads(json_path.read_text())
    key = doc["policy"]["table"]["array"] if "policy" in doc else "table"
    header = _npy_header((nbytes // 8,), "<i8")
    data, crc, _ = _deflate([header, *_zeros(nbytes)])
    blob = zip_bytes([(f"{key}.npy", data, crc, len(header) + nbytes)])
    rewrite_policy_arrays(json_path, blob)
    return json_path


def rewrite_policy_arrays(json_path: Path, blob: bytes) -> None:
    """Point a saved policy at new arrays ``blob``, every digest made to match."""
    from lstdmu.policies.serialize import _DIGEST, _canonical

    doc = json.loads(json_path.read_text())
    (json_path.parent / "bomb.arrays.npz").write_bytes(blob)
    doc["arrays"] = "bomb.arrays.npz"
    doc["sha256"] = hashlib.sha256(blob).hexdigest()
    doc[_DIGEST] = hashlib.sha256(_canonical(doc)).hexdigest()
    json_path.write_text(json.dumps(doc))


BUILDERS = {
    "npz lying directory (1 GiB)": npz_lying_directory,
    "npz deflate bomb (256 MiB)": npz_deflate_bomb,
    "parquet RLE bomb (2^25 rows)": parquet_rle_bomb,
    "policy deflate bomb (256 MiB)": policy_bomb,
}
