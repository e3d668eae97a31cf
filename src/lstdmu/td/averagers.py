"""Averagers: feature expectations by nearest-neighbour fitted-Q evaluation (kNN-FQE).

An averager (Gordon 1995) approximates a value at a point by a weighted *average* of
values at data points, so its Bellman operator is a ``gamma``-contraction in the sup
norm whose fixed point stays inside the hull of the targets: unlike off-policy
LSTD-mu it cannot overshoot. For a batch of ``n`` transitions ``(s_t, a_t, s'_t)``
with weights ``w_t`` and a target policy ``pi``, the feature expectation at each
transition, ``mu_t ~ mu^pi(s_t, a_t)`` (shape ``(n, p)``), solves::

    mu_t = phi(s_t) + gamma term_t phi(s'_t)
           + gamma c_t sum_a pi(a | s'_t) sum_{j in N_a(s'_t)} W_a(s'_t, j) mu_j      (1)

i.e. ``mu = T + gamma P_pi mu``, ``mu = (I - gamma P_pi)^{-1} T``, where

- ``N_a(x)`` is the averaging cell of ``(x, a)``: the ``k`` nearest neighbours of ``x``
  (on standardised states) among the batch's observations ``s_j`` with ``a_j = a``
  (:func:`knn_averages`), or, on a finite state space, every ``j`` with ``s_j = x``
  and ``a_j = a`` (:func:`exact_averages`: the empirical model, so (1) is then the
  exact feature expectation of the maximum-likelihood MDP);
- ``W_a(x, j) = w_j / sum_{i in N_a(x)} w_i`` (rows of ``P_pi`` sum to ``c_t``);
- SPEC 2's conventions: the terminal state's features are counted once (the
  ``gamma term_t phi(s'_t)`` target) and nothing bootstraps from it; ``c_t = 0`` for an
  absorbing transition (terminated, or truncated when ``truncation_as_terminal``),
  otherwise 1: a truncated transition bootstraps.

Since every weight is non-negative and each row sums to at most one, each component
of ``mu`` lies in ``[min(m, m / (1 - gamma)), max(M, M / (1 - gamma))]`` with ``m``,
``M`` the smallest and largest value of that feature over the batch (Bounded).
``mu^pi(s0) = sum_a pi(a | s0) sum_{j in N_a(s0)} W_a(s0, j) mu_j``.

The state (on-policy) form is the same with a single "action": cells ignore actions,
``pi`` puts weight 1 on it, and ``mu`` is the feature expectation of the data's own
behaviour (the averager analogue of LSTD-mu on the expert's transitions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from .._params import short_repr
from ..errors import DataError

__all__ = [
    "Averages",
    "averager_fixed_point",
    "averager_start_value",
    "averager_targets",
    "exact_averages",
    "feature_bounds",
    "knn_averages",
    "policy_operator",
    "standardise",
]

LU_MAX_ROWS = 5000  # above this the sparse LU fills in (minutes at 1e5 in 4-d): iterate


@dataclass(frozen=True, eq=False)
class Averages:
    """The averaging cells of a batch for a set of query points.

    Attributes
    ----------
    matrix : scipy.sparse.csr_matrix of shape (C, n)
        Row ``c`` holds the weights ``W(c, j)`` of cell ``c`` over the ``n`` transitions
        (non-negative, summing to 1).
    index : ndarray of shape (m, n_actions), int
        ``index[i, a]`` is the cell of query ``i`` and action ``a``; -1 where there is
        none (an action with fewer than ``k`` transitions, or a state-action pair absent
        from the data).
    reason : tuple of str, one per action
        Why an action has no cell (empty where it has them), for the error message.
    """

    __repr__ = short_repr

    matrix: sp.csr_matrix
    index: np.ndarray
    reason: tuple[str, ...]

    def rows(self, lo: int, hi: int) -> Averages:
        """The cells of queries ``lo:hi`` (same matrix)."""
        return Averages(self.matrix, self.index[lo:hi], self.reason)


def standardise(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(points - mean) / std`` per dimension, mean and std over ``reference`` (n, d);
    a constant dimension is only centred."""
    ref = np.asarray(reference, dtype=np.float64).reshape(len(reference), -1)
    x = np.asarray(points, dtype=np.float64).reshape(len(points), -1)
    scale = ref.std(axis=0)
    scale[scale == 0] = 1.0
    return (x - ref.mean(axis=0)) / scale


def _weights(weights: np.ndarray | None, n: int) -> np.ndarray:
    return np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)


def knn_averages(
    points: np.ndarray,
    actions: np.ndarray,
    queries: np.ndarray,
    *,
    n_actions: int,
    k: int = 5,
    weights: np.ndarray | None = None,
) -> Averages:
    """Cells of the ``k`` nearest same-action neighbours (Euclidean, on the given
    coordinates: standardise them first, :func:`standardise`).

    Parameters
    ----------
    points : ndarray of shape (n, d)
        The batch's observations ``s_j``.
    actions : ndarray of shape (n,), int in ``[0, n_actions)``
    queries : ndarray of shape (m, d)
        Where values are wanted (next states, start states).
    k : int
        Neighbours per cell; an action with fewer than ``k`` transitions has no cells.
    weights : ndarray of shape (n,), optional
        Sample weights; a cell's neighbours are averaged with them.

    Notes
    -----
    One KD-tree (``scipy.spatial.cKDTree``) per action, queried once for all queries.
    Ties in distance go to the lower data index (the tree's order is deterministic).
    """
    from scipy.spatial import cKDTree

    x, q = np.asarray(points, dtype=np.float64), np.asarray(queries, dtype=np.float64)
    k = int(k)
    if k < 1:
        raise DataError(f"k: expected at least 1 neighbour, got {k}")
    w = _weights(weights, len(x))
    m = len(q)
    index = np.full((m, n_actions), -1, dtype=np.int64)
    rows, cols, vals, reason = [], [], [], []
    n_cells = 0
    for a in range(n_actions):
        members = np.flatnonzero(actions == a)
        if members.size < k:
            reason.append(
                f"action {a} has {members.size} transitions in the data, fewer than the "
                f"k = {k} neighbours an average needs"
            )
            continue
        reason.append("")
        _, nb = cKDTree(x[members]).query(q, k=k)
        nb = members[np.asarray(nb).reshape(m, k)]
        wn = w[nb]
        total = wn.sum(axis=1, keepdims=True)
        if np.any(total <= 0):
            raise DataError(
                f"weights: expected a positive total weight in every cell, got a cell of "
                f"action {a} whose {k} neighbours all weigh 0"
            )
        rows.append(np.repeat(np.arange(n_cells, n_cells + m), k))
        cols.append(nb.ravel())
        vals.append((wn / total).ravel())
        index[:, a] = np.arange(n_cells, n_cells + m)
        n_cells += m
    matrix = _csr(rows, cols, vals, (n_cells, len(x)))
    return Averages(matrix, index, tuple(reason))


def exact_averages(
    states: np.ndarray,
    actions: np.ndarray,
    queries: np.ndarray,
    *,
    n_actions: int,
    weights: np.ndarray | None = None,
) -> Averages:
    """Cells of exact matches on a finite state space: ``N_a(x) = {j : s_j = x, a_j = a}``.

    ``states`` (n,) and ``queries`` (m,) are integer states. One cell per state-action
    pair present in the data (the empirical model); a pair absent from the data has
    no cell (index -1).
    """
    s, q = np.asarray(states).astype(np.int64), np.asarray(queries).astype(np.int64)
    a = np.asarray(actions).astype(np.int64)
    w = _weights(weights, len(s))
    key = s * n_actions + a
    groups, inverse = np.unique(key, return_inverse=True)
    total = np.bincount(inverse, weights=w, minlength=len(groups))
    if np.any(total <= 0):
        g = groups[np.flatnonzero(total <= 0)[0]]
        raise DataError(
            f"weights: expected a positive total weight for every state-action pair present, "
            f"got 0 at state {g // n_actions}, action {g % n_actions}"
        )
    matrix = _csr([inverse], [np.arange(len(s))], [w / total[inverse]], (len(groups), len(s)))
    index = np.full((len(q), n_actions), -1, dtype=np.int64)
    for b in range(n_actions):
        want = q * n_actions + b
        pos = np.clip(np.searchsorted(groups, want), 0, len(groups) - 1)
        index[:, b] = np.where(groups[pos] == want, pos, -1)
    reason = tuple(
        f"action {b} is never taken in some of these states in the data (the empirical "
        "model is undefined there)"
        for b in range(n_actions)
    )
    return Averages(matrix, index, reason)


def _csr(rows, cols, vals, shape) -> sp.csr_matrix:
    if not rows:
        return sp.csr_matrix(shape)
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape
    )


def policy_operator(averages: Averages, probs: np.ndarray, alive: np.ndarray) -> sp.csr_matrix:
    """``U[i, cell(i, a)] = alive_i pi(a | x_i)``, shape ``(m, C)``: with the cells'
    matrix ``M``, ``U @ M`` is ``P_pi`` of Eq. (1) (rows of queries ``x_i``).

    Parameters
    ----------
    averages : Averages with ``index`` of shape (m, n_actions)
    probs : ndarray of shape (m, n_actions)
        ``pi(a | x_i)`` (one-hot rows for a deterministic policy).
    alive : ndarray of shape (m,), bool
        False where nothing bootstraps (absorbing transitions).

    Notes
    -----
    Raises :class:`DataError` where the policy needs a cell that does not exist.
    """
    p = np.asarray(probs, dtype=np.float64) * np.asarray(alive, dtype=bool)[:, None]
    need = p > 0
    missing = need & (averages.index < 0)
    if missing.any():
        i, a = np.argwhere(missing)[0]
        raise DataError(
            f"averager: the policy takes action {a} (probability {p[i, a]:.3g}) at a query "
            f"state where the data cannot average it: {averages.reason[a]}; expected data "
            "with that action there (or a smaller k)"
        )
    i, a = np.nonzero(need)
    return sp.csr_matrix(
        (p[i, a], (i, averages.index[i, a])), shape=(len(p), averages.matrix.shape[0])
    )


def averager_targets(
    phi_observations: np.ndarray,
    phi_terminal: np.ndarray,
    terminations: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """``T_t = phi(s_t) + gamma term_t phi(s'_t)``, shape ``(n, p)`` (SPEC 2: the terminal
    state's features once). ``phi_terminal`` (n_term, p) are the features of the next
    states of the terminated transitions, in order."""
    out = np.array(phi_observations, dtype=np.float64, copy=True)
    term = np.flatnonzero(terminations)
    out[term] += gamma * np.asarray(phi_terminal, dtype=np.float64)
    return out


def averager_fixed_point(
    targets: np.ndarray,
    operator: sp.csr_matrix,
    cells: sp.csr_matrix,
    gamma: float,
    *,
    solver: str = "auto",
    tol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """The fixed point of Eq. (1): ``mu = T + gamma U M mu``.

    Parameters
    ----------
    targets : ndarray of shape (n, p)
        ``T`` (:func:`averager_targets`).
    operator : sparse matrix of shape (n, C)
        ``U`` (:func:`policy_operator` on the next states).
    cells : sparse matrix of shape (C, n)
        ``M`` (``Averages.matrix``).
    solver : "auto", "lu" or "iterate"
        ``"lu"``: one sparse LU (``scipy.sparse.linalg.splu``) of ``I - gamma P`` on the
        smaller of the two equivalent systems (``P = U M`` on the ``n`` transitions, or
        ``M U`` on the ``C`` cells, where ``q = M mu`` and ``mu = T + gamma U q``).
        ``"iterate"``: ``mu <- T + gamma P mu`` from ``T`` until the update is below
        ``tol (1 - gamma) / gamma`` (the contraction then puts ``mu`` within ``tol`` of
        the fixed point in the sup norm). ``"auto"``: LU up to ``LU_MAX_ROWS`` unknowns
        (the LU of a kNN graph fills in beyond), else iterate.

    Returns
    -------
    mu : ndarray of shape (n, p)
        At the transitions.
    q : ndarray of shape (C, p)
        ``M mu``, the value of every cell.
    """
    t = np.asarray(targets, dtype=np.float64)
    n, n_cells = operator.shape
    if solver not in ("auto", "lu", "iterate"):
        raise DataError(f"solver: expected 'auto', 'lu' or 'iterate', got {solver!r}")
    small = min(n, n_cells)
    if solver == "lu" or (solver == "auto" and small <= LU_MAX_ROWS):
        if n_cells < n:  # the cells' system is smaller (the exact/tabular case)
            a = sp.identity(n_cells, format="csc") - gamma * (cells @ operator).tocsc()
            q = _lu_solve(a, cells @ t)
            return t + gamma * (operator @ q), q
        a = sp.identity(n, format="csc") - gamma * (operator @ cells).tocsc()
        mu = _lu_solve(a, t)
        return mu, cells @ mu
    p_pi = (operator @ cells).tocsr()
    mu = t.copy()
    stop = float(tol) * (1.0 - gamma) / max(gamma, 1e-300)
    for _ in range(100_000):
        new = t + gamma * (p_pi @ mu)
        delta = np.abs(new - mu).max() if new.size else 0.0
        mu = new
        if delta <= stop:
            break
    return mu, cells @ mu


def _lu_solve(a: sp.csc_matrix, b: np.ndarray, trans: str = "N") -> np.ndarray:
    if a.shape[0] == 0:
        return np.zeros(b.shape)
    out = spl.splu(a).solve(np.asarray(b, dtype=np.float64), trans=trans)
    return out.reshape(b.shape)


def averager_start_value(
    targets: np.ndarray,
    operator: sp.csr_matrix,
    cells: sp.csr_matrix,
    start_weights: np.ndarray,
    gamma: float,
    *,
    solver: str = "auto",
    tol: float = 1e-10,
) -> np.ndarray:
    """``w^T mu`` for the fixed point ``mu`` of Eq. (1), by the adjoint system: shape ``(p,)``.

    ``mu(s0)`` is a fixed linear functional of ``mu``: ``w = mean_i u0_i M`` (the start
    states' policy-weighted cells, shape ``(n,)``). Rather than ``mu`` itself (``p``
    right-hand sides), solve ``(I - gamma P_pi)^T z = w`` (one) and return ``z^T T``:
    the same number, ``p`` times cheaper (hundreds of reward features, RBF grids).
    ``solver``, ``tol`` as :func:`averager_fixed_point` (iterating ``z <- w + gamma
    P^T z``, a ``gamma``-contraction in the l1 norm, until ``||dz||_1 gamma / (1 -
    gamma) max|T| <= tol``).
    """
    t = np.asarray(targets, dtype=np.float64)
    w = np.asarray(start_weights, dtype=np.float64).ravel()
    n, n_cells = operator.shape
    if solver not in ("auto", "lu", "iterate"):
        raise DataError(f"solver: expected 'auto', 'lu' or 'iterate', got {solver!r}")
    if solver == "lu" or (solver == "auto" and min(n, n_cells) <= LU_MAX_ROWS):
        if n_cells < n:  # mu = T + gamma U (I - gamma M U)^{-1} M T
            a = sp.identity(n_cells, format="csc") - gamma * (cells @ operator).tocsc()
            y = _lu_solve(a, operator.T @ w, trans="T")
            return w @ t + gamma * (y @ (cells @ t))
        a = sp.identity(n, format="csc") - gamma * (operator @ cells).tocsc()
        return _lu_solve(a, w, trans="T") @ t
    p_t = (operator @ cells).T.tocsr()
    z = w.copy()
    scale = max(float(np.abs(t).max()) if t.size else 0.0, 1e-300)
    stop = float(tol) * (1.0 - gamma) / (max(gamma, 1e-300) * scale)
    for _ in range(100_000):
        new = w + gamma * (p_t @ z)
        delta = float(np.abs(new - z).sum())
        z = new
        if delta <= stop:
            break
    return z @ t


def feature_bounds(
    phi_values: np.ndarray, gamma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per component, the interval every feature expectation lies in: with ``m``, ``M`` the
    minimum and maximum of the feature over ``phi_values`` (n, p), a discounted sum
    ``sum_t gamma^t phi(s_t)`` has weights totalling between 1 and ``1 / (1 - gamma)``,
    so it lies in ``[min(m, m / (1 - gamma)), max(M, M / (1 - gamma))]``."""
    f = np.asarray(phi_values, dtype=np.float64)
    lo, hi = f.min(axis=0), f.max(axis=0)
    h = 1.0 / (1.0 - gamma)
    return np.minimum(lo, lo * h), np.maximum(hi, hi * h)
