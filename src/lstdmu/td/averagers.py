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
    "expected_iterations",
    "feature_bounds",
    "knn_averages",
    "policy_operator",
    "standardise",
]

LU_MAX_ROWS = 5000  # above this the sparse LU fills in (minutes at 1e5 in 4-d): iterate
#: above ``LU_MAX_ROWS`` unknowns, "auto" iterates when the iteration is expected to need
#: at most this many products, else BiCGSTAB (measured: benchmarks/averager.py --solvers)
ITERATE_MAX_EXPECTED = 100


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

    ``solver``: ``"lu"`` and ``"iterate"`` as :func:`averager_fixed_point` (iterating
    ``z <- w + gamma P^T z``, a ``gamma``-contraction in the l1 norm, until ``||dz||_1
    gamma / (1 - gamma) max|T| <= tol``); ``"krylov"``: BiCGSTAB on the same system,
    accepted when its true residual certifies ``||r||_1 max|T| / (1 - gamma) <= tol``
    (``||(I - gamma P^T)^{-1}||_1 <= 1 / (1 - gamma)``), else finished by the iteration:
    the same bound on the error as ``"iterate"``, in far fewer products when the
    iteration would need many. ``"auto"``: LU up to ``LU_MAX_ROWS`` unknowns, else by
    :func:`expected_iterations`: the iteration up to ``ITERATE_MAX_EXPECTED`` of them,
    BiCGSTAB beyond.
    """
    t = np.asarray(targets, dtype=np.float64)
    w = np.asarray(start_weights, dtype=np.float64).ravel()
    n, n_cells = operator.shape
    if solver not in ("auto", "lu", "iterate", "krylov"):
        raise DataError(f"solver: expected 'auto', 'lu', 'iterate' or 'krylov', got {solver!r}")
    if solver == "lu" or (solver == "auto" and min(n, n_cells) <= LU_MAX_ROWS):
        if n_cells < n:  # mu = T + gamma U (I - gamma M U)^{-1} M T
            a = sp.identity(n_cells, format="csc") - gamma * (cells @ operator).tocsc()
            y = _lu_solve(a, operator.T @ w, trans="T")
            return w @ t + gamma * (y @ (cells @ t))
        a = sp.identity(n, format="csc") - gamma * (operator @ cells).tocsc()
        return _lu_solve(a, w, trans="T") @ t
    # P^T as the CSC view of P's CSR: the same sums in the same order as P^T in CSR
    # (bit for bit), 2-3x faster (no scattered writes, no conversion)
    p_t = (operator @ cells).tocsr().T
    scale = max(float(np.abs(t).max()) if t.size else 0.0, 1e-300)
    stop = float(tol) * (1.0 - gamma) / (max(gamma, 1e-300) * scale)
    alive = float(np.mean(operator.getnnz(axis=1) > 0)) if n else 0.0
    expected = expected_iterations(gamma, alive, tol)
    if solver == "auto":
        solver = "krylov" if expected > ITERATE_MAX_EXPECTED else "iterate"
    z = None
    if solver == "krylov":
        # the residual that certifies the same error bound as the iteration's stop; at most
        # the iteration's expected products, so a failure costs at most about twice its time
        budget = int(min(max(expected, 2.0 * ITERATE_MAX_EXPECTED), 20_000))
        z, certified = _bicgstab(p_t, w, gamma, float(tol) * (1.0 - gamma) / scale, budget)
        if certified:
            return z @ t
    return _adjoint_iterate(p_t, w, gamma, stop, w.copy() if z is None else z) @ t


def expected_iterations(gamma: float, alive: float, tol: float = 1e-10) -> float:
    """About how many products ``z <- w + gamma P^T z`` take to reach ``tol``: the error
    shrinks by about ``gamma * alive`` per product (``alive``: the share of transitions
    that bootstrap, rows of ``P`` that sum to 1; the others leak), so about ``log(tol) /
    log(gamma alive)``."""
    rate = float(gamma) * float(alive)
    if rate <= 0.0:
        return 1.0
    if rate >= 1.0:
        return float("inf")
    return max(1.0, np.log(max(float(tol), 1e-300)) / np.log(rate))


def _adjoint_iterate(p_t, w: np.ndarray, gamma: float, stop: float, z: np.ndarray) -> np.ndarray:
    """``z <- w + gamma P^T z`` from ``z`` until ``||dz||_1 <= stop`` (buffers reused;
    the same operations, so the same numbers, as fresh arrays)."""
    new, diff = np.empty_like(w), np.empty_like(w)
    for _ in range(100_000):
        np.multiply(p_t @ z, gamma, out=new)
        np.add(w, new, out=new)
        np.subtract(new, z, out=diff)
        delta = float(np.abs(diff, out=diff).sum())
        z, new = new, z
        if delta <= stop:
            break
    return z


def _bicgstab(
    p_t, b: np.ndarray, gamma: float, stop: float, max_products: int = 20_000
) -> tuple[np.ndarray, bool]:
    """BiCGSTAB (van der Vorst 1992) on ``(I - gamma P^T) z = b`` from ``z = b``, until
    the recurrence's residual is below ``stop`` in the l1 norm, then checked on the true
    residual (restarted from there, at most 3 times). Returns ``(z, certified)``.
    In place on a few buffers: the vector work is comparable to the sparse products."""
    tmp = np.empty_like(b)

    def apply(y: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.multiply(p_t @ y, -gamma, out=out)
        out += y
        return out

    def l1(y: np.ndarray) -> float:
        return float(np.abs(y, out=tmp).sum())

    x = b.copy()
    r, v, p, s, tv = (np.empty_like(b) for _ in range(5))
    products = 0
    for _ in range(4):
        np.subtract(b, apply(x, r), out=r)
        products += 1
        if l1(r) <= stop:
            return x, True
        r_hat = r.copy()
        rho = alpha = omega = 1.0
        v.fill(0.0)
        p.fill(0.0)
        while products < max_products:
            rho_new = float(r_hat @ r)
            if rho_new == 0.0 or omega == 0.0:
                break  # breakdown: restart from x
            beta = (rho_new / rho) * (alpha / omega)
            p -= np.multiply(v, omega, out=tmp)  # p = r + beta (p - omega v)
            p *= beta
            p += r
            apply(p, v)
            products += 1
            denom = float(r_hat @ v)
            if denom == 0.0:
                break
            alpha = rho_new / denom
            np.subtract(r, np.multiply(v, alpha, out=tmp), out=s)
            if l1(s) <= stop:
                x += np.multiply(p, alpha, out=tmp)
                break
            apply(s, tv)
            products += 1
            tt = float(tv @ tv)
            omega = float(tv @ s) / tt if tt > 0.0 else 0.0
            x += np.multiply(p, alpha, out=tmp)
            x += np.multiply(s, omega, out=tmp)
            np.subtract(s, np.multiply(tv, omega, out=tmp), out=r)
            rho = rho_new
            if l1(r) <= stop or not np.isfinite(rho):
                break
        if not np.all(np.isfinite(x)):
            return b.copy(), False
    return x, l1(b - apply(x, r)) <= stop


def feature_bounds(phi_values: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Per component, the interval every feature expectation lies in: with ``m``, ``M`` the
    minimum and maximum of the feature over ``phi_values`` (n, p), a discounted sum
    ``sum_t gamma^t phi(s_t)`` has weights totalling between 1 and ``1 / (1 - gamma)``,
    so it lies in ``[min(m, m / (1 - gamma)), max(M, M / (1 - gamma))]``."""
    f = np.asarray(phi_values, dtype=np.float64)
    lo, hi = f.min(axis=0), f.max(axis=0)
    h = 1.0 / (1.0 - gamma)
    return np.minimum(lo, lo * h), np.maximum(hi, hi * h)
