"""Structured feature matrices and the weighted products LSTD needs.

A batch of features is kept in the form that makes ``X^T diag(w) Y`` cheap:
``Dense`` (an ``(n, k)`` array), ``OneHot`` (one index per row: tabular
features, never materialised) or ``Blocks`` (state-action features laid out in
per-action blocks, LSPI's basis: ``psi(s, a) = e_a (x) f(s)``, with an action or a
distribution over actions per row). Products over blocks reduce to one
``k x k`` product per pair of blocks on the rows concerned, not a dense product
over zero-padded rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["Blocks", "Dense", "OneHot", "cross", "matmul", "to_dense"]


@dataclass(frozen=True)
class Dense:
    values: np.ndarray  # (n, k) float64

    @property
    def n_rows(self) -> int:
        return self.values.shape[0]

    @property
    def size(self) -> int:
        return self.values.shape[1]

    def take(self, rows: np.ndarray) -> Dense:
        return Dense(self.values[rows])


@dataclass(frozen=True)
class OneHot:
    index: np.ndarray  # (n,) int64 in [0, size)
    size: int

    @property
    def n_rows(self) -> int:
        return self.index.shape[0]

    def take(self, rows: np.ndarray) -> OneHot:
        return OneHot(self.index[rows], self.size)


@dataclass(frozen=True)
class Blocks:
    """``e_a (x) base`` with ``actions`` (n,) or a distribution ``probs`` (n, n_actions)."""

    base: Dense | OneHot
    n_actions: int
    actions: np.ndarray | None = None
    probs: np.ndarray | None = None

    @property
    def n_rows(self) -> int:
        return self.base.n_rows

    @property
    def size(self) -> int:
        return self.base.size * self.n_actions

    def take(self, rows: np.ndarray) -> Blocks:
        return Blocks(
            self.base.take(rows),
            self.n_actions,
            None if self.actions is None else self.actions[rows],
            None if self.probs is None else self.probs[rows],
        )

    def simplify(self) -> Dense | OneHot | Blocks:
        """Tabular blocks with one action per row are one-hot over state-action pairs."""
        if isinstance(self.base, OneHot) and self.actions is not None:
            return OneHot(self.actions * self.base.size + self.base.index, self.size)
        return self

    def parts(self) -> list[tuple[int, np.ndarray | None, np.ndarray | None]]:
        """Per action ``b``: (b, rows with mass on b or None for all, row weights or None)."""
        out = []
        for b in range(self.n_actions):
            if self.actions is not None:
                rows = np.flatnonzero(self.actions == b)
                if rows.size:
                    out.append((b, rows, None))
            else:
                p = self.probs[:, b]
                rows = np.flatnonzero(p)
                if rows.size == p.size:
                    out.append((b, None, p))
                elif rows.size:
                    out.append((b, rows, p[rows]))
        return out


Design = Dense | OneHot | Blocks


def _take(x: Design, rows: np.ndarray | None) -> Design:
    return x if rows is None else x.take(rows)


def _simplify(x: Design) -> Design:
    return x.simplify() if isinstance(x, Blocks) else x


def _grouped(x: Design) -> bool:
    """Blocks with one action per row (and a dense base): products go block by block."""
    return isinstance(x, Blocks) and x.actions is not None


def _gather(x: Design, idx: np.ndarray) -> Design:
    """Rows ``idx`` of ``x``, with ``np.take`` (faster than fancy indexing for 2-D rows)."""
    if isinstance(x, Dense):
        return Dense(np.take(x.values, idx, axis=0))
    if isinstance(x, OneHot):
        return OneHot(np.take(x.index, idx), x.size)
    return Blocks(
        _gather(x.base, idx),
        x.n_actions,
        None if x.actions is None else np.take(x.actions, idx),
        None if x.probs is None else np.take(x.probs, idx, axis=0),
    )


class _GatherBuffer:
    """Rows gathered into one reused array (per ``cross`` call): a fresh block of many
    rows costs its page faults at every piece, and ``np.take`` into ``out`` with
    ``mode="raise"`` buffers the copy (numpy's documented behaviour); the indices here
    come from an ``argsort`` of the block, so they are valid and ``mode="clip"`` is exact."""

    def __init__(self) -> None:
        self.flat: np.ndarray | None = None

    def take(self, x: Design, idx: np.ndarray) -> Design:
        if not isinstance(x, Dense) or x.values.ndim != 2 or x.values.dtype != np.float64:
            return _gather(x, idx)
        n, k = len(idx), x.values.shape[1]
        if self.flat is None or self.flat.size < n * k:
            self.flat = np.empty(n * k)
        out = self.flat[: n * k].reshape(n, k)
        np.take(x.values, idx, axis=0, out=out, mode="clip")
        return Dense(out)


def _scaled(w: np.ndarray | None, extra: np.ndarray) -> np.ndarray:
    return extra if w is None else w * extra


def _column_bincount(index: np.ndarray, values: np.ndarray, w: np.ndarray | None, size: int):
    """``OneHot(index)^T diag(w) values`` as ``(size, k)``: one bincount per column."""
    vals = values if w is None else values * w[:, None]
    out = np.empty((size, vals.shape[1]))
    for j in range(vals.shape[1]):
        out[:, j] = np.bincount(index, weights=vals[:, j], minlength=size)
    return out


def _accumulate(out: np.ndarray, x: Design, y: Design, w: np.ndarray | None) -> None:
    """``out += X^T diag(w) Y`` for operands that need no grouping of rows.

    ``x`` and ``y`` are ``Dense``, ``OneHot`` or ``Blocks`` with a distribution over
    actions (one weighted product per action with mass); ``w=None`` is unit weights.
    """
    if isinstance(x, Blocks):
        k = x.base.size
        for a in range(x.n_actions):
            p = x.probs[:, a]
            if p.any():
                _accumulate(out[a * k : (a + 1) * k], x.base, y, _scaled(w, p))
        return
    if isinstance(y, Blocks):
        k = y.base.size
        for b in range(y.n_actions):
            p = y.probs[:, b]
            if p.any():
                _accumulate(out[:, b * k : (b + 1) * k], x, y.base, _scaled(w, p))
        return
    if isinstance(x, Dense) and isinstance(y, Dense):
        xv = x.values if w is None else x.values * w[:, None]
        out += xv.T @ y.values
    elif isinstance(x, OneHot) and isinstance(y, OneHot):
        if x.size == y.size and (x is y or x.index is y.index):
            d = np.arange(x.size)
            out[d, d] += np.bincount(x.index, weights=w, minlength=x.size)
        else:
            flat = x.index * y.size + y.index
            counts = np.bincount(flat, weights=w, minlength=x.size * y.size)
            out += counts.reshape(x.size, y.size)
    elif isinstance(x, OneHot):
        if y.size <= _BINCOUNT_COLUMNS:
            out += _column_bincount(x.index, y.values, w, x.size)
        else:
            out += np.asarray(_onehot_matrix(x, w) @ y.values)
    elif x.size <= _BINCOUNT_COLUMNS:
        out += _column_bincount(y.index, x.values, w, y.size).T
    else:
        out += np.asarray(_onehot_matrix(y, w) @ x.values).T


def _onehot_matrix(x: OneHot, w: np.ndarray | None) -> sp.csr_matrix:
    import scipy.sparse as sp  # on use: importing scipy is a third of `lstdmu --help`

    """The ``(size, n)`` sparse matrix ``X^T diag(w)``."""
    n = x.n_rows
    data = np.ones(n) if w is None else w
    return sp.csr_matrix((data, (x.index, np.arange(n))), shape=(x.size, n))


_BINCOUNT_COLUMNS = 64  # OneHot x Dense: per-column bincounts up to this width, else sparse
_BLOCK_BYTES = 1 << 19  # rows are gathered and multiplied in blocks of about this size


def _block_rows(x: Design, y: Design) -> int:
    width = max(getattr(x, "base", x).size, getattr(y, "base", y).size)
    # wide features: enough rows that each k x k product outweighs its output's traffic
    floor = min(1 << 16, max(2048, 16 * width))
    return int(np.clip(_BLOCK_BYTES // (8 * width), floor, 1 << 16))


def _key_dtype(n_groups: int) -> type:
    # 8- and 16-bit keys sort by radix sort (kind="stable"): linear in the rows
    return np.uint8 if n_groups <= 1 << 8 else np.uint16 if n_groups <= 1 << 16 else np.int64


def cross(
    x: Design,
    y: Design,
    w: np.ndarray | None = None,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """``X[rows]^T diag(w[rows]) Y`` as a dense ``(x.size, y.size)`` array.

    ``w=None`` means unit weights; ``rows`` (indices into ``x`` and ``w``, one per row of
    ``y``) selects the rows of ``x`` without copying ``x`` first. Block features with
    one action per row are multiplied block by block: the rows of each pair of
    action blocks are gathered (a radix sort on the pair, one ``np.take``) into
    cache-sized pieces and one ``k x k`` product is made per pair present, never a
    product over zero-padded rows. Tabular (one-hot) products are ``np.bincount``
    over the pair index.
    """
    x, y = _simplify(x), _simplify(y)
    n = y.n_rows
    if rows is None and x.n_rows != n:
        raise ValueError(f"cross: expected operands with equal rows, got {x.n_rows} and {n}")
    if rows is not None and len(rows) != n:
        raise ValueError(f"cross: expected {n} rows (as y), got {len(rows)}")
    out = np.zeros((x.size, y.size))
    if n == 0:
        return out
    gx, gy = _grouped(x), _grouped(y)
    if not (gx or gy):
        if rows is not None and not isinstance(x, OneHot):
            _blocked_flat(out, x, y, w, rows)
        else:
            if rows is not None:
                x, w = x.take(rows), None if w is None else w[rows]
            _accumulate(out, x, y, w)
        return out
    _blocked_grouped(out, x, y, w, rows)
    return out


def _blocked_flat(
    out: np.ndarray, x: Design, y: Design, w: np.ndarray | None, rows: np.ndarray
) -> None:
    step = _block_rows(x, y)
    for lo in range(0, y.n_rows, step):
        r = rows[lo : lo + step]
        ys = y.take(slice(lo, lo + step))
        _accumulate(out, _gather(x, r), ys, None if w is None else np.take(w, r))


def _blocked_grouped(
    out: np.ndarray, x: Design, y: Design, w: np.ndarray | None, rows: np.ndarray | None
) -> None:
    gx, gy = _grouped(x), _grouped(y)
    xb = x.base if gx else x
    yb = y.base if gy else y
    kx = xb.size if gx else x.size
    ky = yb.size if gy else y.size
    na_x = x.n_actions if gx else 1
    na_y = y.n_actions if gy else 1
    n_groups = na_x * na_y
    dtype = _key_dtype(n_groups)
    same = rows is None and (
        yb is xb or (isinstance(xb, Dense) and isinstance(yb, Dense) and yb.values is xb.values)
    )
    n = y.n_rows
    step = _block_rows(x, y)
    buf_x, buf_y = _GatherBuffer(), _GatherBuffer()
    for lo in range(0, n, step):
        hi = min(lo + step, n)
        r = slice(lo, hi) if rows is None else rows[lo:hi]
        key = np.zeros(hi - lo, dtype=np.int64)
        if gx:
            key += x.actions[r] * na_y
        if gy:
            key += y.actions[lo:hi]
        order = np.argsort(key.astype(dtype), kind="stable")
        counts = np.bincount(key, minlength=n_groups)
        ends = np.cumsum(counts)
        present = np.flatnonzero(counts)
        iy = order + lo
        ix = iy if rows is None else np.take(rows[lo:hi], order)
        xs = buf_x.take(xb, ix)
        ys = xs if same else buf_y.take(yb, iy)
        ws = None if w is None else np.take(w, ix)
        for g, stop, size in zip(
            present.tolist(), ends[present].tolist(), counts[present].tolist(), strict=True
        ):
            a, b = divmod(g, na_y)
            sl = slice(stop - size, stop)
            part = xs.take(sl)
            _accumulate(
                out[a * kx : (a + 1) * kx, b * ky : (b + 1) * ky],
                part,
                part if same else ys.take(sl),
                None if ws is None else ws[sl],
            )


def matmul(x: Design, m: np.ndarray) -> np.ndarray:
    """``X @ m`` for ``m`` of shape ``(x.size, ...)``."""
    if isinstance(x, Dense):
        return x.values @ m
    if isinstance(x, OneHot):
        return m[x.index]
    k = x.base.size
    out = np.zeros((x.n_rows,) + m.shape[1:])
    for b, rows, extra in x.parts():
        part = matmul(_take(x.base, rows), m[b * k : (b + 1) * k])
        if extra is not None:
            part = part * extra.reshape((-1,) + (1,) * (m.ndim - 1))
        if rows is None:
            out += part
        else:
            out[rows] += part
    return out


def to_dense(x: Design) -> np.ndarray:
    """The ``(n, size)`` array (for users and tests; the estimators never need it)."""
    if isinstance(x, Dense):
        return x.values
    if isinstance(x, OneHot):
        out = np.zeros((x.n_rows, x.size))
        out[np.arange(x.n_rows), x.index] = 1.0
        return out
    base = to_dense(x.base)
    probs = x.probs
    if probs is None:
        probs = np.zeros((x.n_rows, x.n_actions))
        probs[np.arange(x.n_rows), x.actions] = 1.0
    return (probs[:, :, None] * base[:, None, :]).reshape(x.n_rows, x.size)
