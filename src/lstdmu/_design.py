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

import numpy as np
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


def _rows_weight(w: np.ndarray, rows: np.ndarray | None, extra: np.ndarray | None) -> np.ndarray:
    ww = w if rows is None else w[rows]
    return ww if extra is None else ww * extra


def _onehot_matrix(x: OneHot, w: np.ndarray) -> sp.csr_matrix:
    """The ``(size, n)`` sparse matrix ``X^T diag(w)``."""
    n = x.n_rows
    return sp.csr_matrix((w, (x.index, np.arange(n))), shape=(x.size, n))


def cross(x: Design, y: Design, w: np.ndarray) -> np.ndarray:
    """``X^T diag(w) Y`` as a dense ``(x.size, y.size)`` array."""
    if isinstance(x, Blocks):
        x = x.simplify()
    if isinstance(y, Blocks):
        y = y.simplify()
    if isinstance(x, Blocks):
        k = x.base.size
        out = np.zeros((x.size, y.size))
        for a, rows, extra in x.parts():
            out[a * k : (a + 1) * k] = cross(
                _take(x.base, rows), _take(y, rows), _rows_weight(w, rows, extra)
            )
        return out
    if isinstance(y, Blocks):
        k = y.base.size
        out = np.zeros((x.size, y.size))
        for b, rows, extra in y.parts():
            out[:, b * k : (b + 1) * k] = cross(
                _take(x, rows), _take(y.base, rows), _rows_weight(w, rows, extra)
            )
        return out
    if isinstance(x, Dense) and isinstance(y, Dense):
        return (x.values * w[:, None]).T @ y.values
    if isinstance(x, OneHot) and isinstance(y, OneHot):
        flat = x.index * y.size + y.index
        return np.bincount(flat, weights=w, minlength=x.size * y.size).reshape(x.size, y.size)
    if isinstance(x, OneHot):
        return np.asarray(_onehot_matrix(x, w) @ y.values)
    return np.asarray(_onehot_matrix(y, w) @ x.values).T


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
    return (probs[:, :, None] * base[:, None, :]).reshape(x.n_rows, -1)
