"""Estimators at the bound: ``lstd_mu``, ``lstd_mu_q`` and one LSPI iteration.

The bound is what any implementation must spend on the dense products, timed with
bare numpy on feature arrays computed beforehand **and already grouped** by action
block (contiguous, so no gather is timed): one ``k x k`` Gram product per action
block, one ``k x k`` bootstrap product per pair (action, next action), the terminal
part of ``B``, the greedy policy's ``Q`` values and ``argmax`` at the next states
(state-action forms), and one LU solve. For tabular features it is ``np.bincount``
over the (precomputed) pair index. The bound does **not** include evaluating the
RBF features; that cost is timed separately (the library's own RBF on the
observations and next observations, as any implementation must evaluate them once)
and two ratios are reported:

- ``impl / bound``: the library on the pendulum data whose observations *are* the
  feature vectors (an identity feature map: no feature evaluation at all), against the
  bound; this is the estimator's own overhead.
- ``impl+RBF / (bound + RBF)``: the library with the RBF basis, against the bound plus
  the feature evaluation.

The loop is a plain per-transition Python loop (features of one state at a time and
``np.outer`` updates, as most public LSTD code is written), timed at 1e4 transitions;
its result is checked against the library's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from lstdmu import lstd_mu, lstd_mu_q, prepare
from lstdmu._design import Dense
from lstdmu.estimators import lstd_statistics, solve_system
from lstdmu.features import FeatureMap, StateAction
from lstdmu.policies import GreedyPolicy

from ._common import (
    GAMMA,
    RIDGE,
    gridworld_chunk,
    gridworld_features,
    gridworld_reward,
    interleaved_medians,
    pendulum_chunk,
    pendulum_features,
)


class Identity(FeatureMap):
    """Observations that are already feature vectors: no evaluation, no copy."""

    def __init__(self, n_features: int) -> None:
        self.n_features = n_features

    def design(self, observations: np.ndarray) -> Dense:
        return Dense(observations)


@dataclass
class Row:
    problem: str
    estimator: str
    n: int
    impl: float  # seconds, the library (features included)
    bound: float  # seconds, products on precomputed grouped features
    impl_identity: float | None = None  # the library on identity features (pendulum)
    features: float | None = None  # seconds, RBF evaluation (pendulum)
    loop: float | None = None  # seconds, per-transition loop (1e4 only)
    loop_error: float | None = None  # max relative difference loop vs library

    @property
    def ratio_bound(self) -> float:
        own = self.impl if self.impl_identity is None else self.impl_identity
        return own / self.bound

    @property
    def ratio_total(self) -> float | None:
        if self.features is None:
            return None
        return self.impl / (self.bound + self.features)

    @property
    def loop_speedup(self) -> float | None:
        return None if self.loop is None else self.loop / self.impl


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return sla.lu_solve(sla.lu_factor(a, check_finite=False), b, check_finite=False)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# ----------------------------------------------------------------- pendulum data
@dataclass
class PendulumArrays:
    """Precomputed features of the pendulum data, grouped by action (for the bounds)."""

    x: np.ndarray  # (n, k) features of s
    xn_alive: np.ndarray  # (n_alive, k) features of s' (non-absorbing rows)
    x_alive: np.ndarray  # (n_alive, k)
    x_term: np.ndarray  # (n_term, k)
    xn_term: np.ndarray
    a: np.ndarray  # actions
    alive: np.ndarray
    term: np.ndarray
    x_by_a: list[np.ndarray]  # contiguous rows of each action
    x_term_by_a: list[np.ndarray]
    xn_term_by_a: list[np.ndarray]


def pendulum_arrays(t, f) -> PendulumArrays:
    x = f._dense(t.observations)
    xn = f._dense(t.next_observations)
    alive = np.flatnonzero(~t.terminations)
    term = np.flatnonzero(t.terminations)
    a = t.actions
    return PendulumArrays(
        x,
        np.ascontiguousarray(xn[alive]),
        np.ascontiguousarray(x[alive]),
        np.ascontiguousarray(x[term]),
        np.ascontiguousarray(xn[term]),
        a,
        alive,
        term,
        [np.ascontiguousarray(x[a == b]) for b in range(3)],
        [np.ascontiguousarray(x[term][a[term] == b]) for b in range(3)],
        [np.ascontiguousarray(xn[term][a[term] == b]) for b in range(3)],
    )


def _pairs(
    arr: PendulumArrays, next_actions: np.ndarray
) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Contiguous (x, x') rows of each (action, next action) pair among the alive rows."""
    a_alive = arr.a[arr.alive]
    out = []
    for a in range(3):
        for b in range(3):
            m = (a_alive == a) & (next_actions == b)
            if m.any():
                out.append(
                    (
                        a,
                        b,
                        np.ascontiguousarray(arr.x_alive[m]),
                        np.ascontiguousarray(arr.xn_alive[m]),
                    )
                )
    return out


def bound_lstd_mu_dense(arr: PendulumArrays):
    g = arr.x.T @ arr.x
    a = g - GAMMA * (arr.x_alive.T @ arr.xn_alive) + RIDGE * np.eye(g.shape[0])
    b = g + GAMMA * (arr.x_term.T @ arr.xn_term)
    return _solve(a, b)


def _greedy_next(xn_alive: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.argmax(xn_alive @ w.reshape(3, -1).T, axis=1)


def bound_lstd_mu_q_dense(arr: PendulumArrays, w: np.ndarray, pairs):
    k = arr.x.shape[1]
    q = 3 * k
    gram = np.zeros((q, q))
    for a in range(3):
        xa = arr.x_by_a[a]
        gram[a * k : (a + 1) * k, a * k : (a + 1) * k] = xa.T @ xa
    _greedy_next(arr.xn_alive, w)  # the policy at s' (the grouping below used its result)
    boot = np.zeros((q, q))
    for a, b, xs, xns in pairs:
        boot[a * k : (a + 1) * k, b * k : (b + 1) * k] = xs.T @ xns
    bmat = np.concatenate([gram[a * k : (a + 1) * k, a * k : (a + 1) * k] for a in range(3)])
    for a in range(3):
        bmat[a * k : (a + 1) * k] += GAMMA * (arr.x_term_by_a[a].T @ arr.xn_term_by_a[a])
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(q), bmat)


def bound_lspi_iteration_dense(arr: PendulumArrays, w: np.ndarray, pairs, gram, b):
    k = arr.x.shape[1]
    q = 3 * k
    _greedy_next(arr.xn_alive, w)
    boot = np.zeros((q, q))
    for a, bb, xs, xns in pairs:
        boot[a * k : (a + 1) * k, bb * k : (bb + 1) * k] = xs.T @ xns
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(q), b)


# ---------------------------------------------------------------- loop baselines
def _rbf_one(s: np.ndarray, centers: np.ndarray) -> np.ndarray:
    return np.concatenate(([1.0], np.exp(-0.5 * np.sum((s - centers) ** 2, axis=1))))


def loop_lstd_mu_rbf(t, centers: np.ndarray) -> np.ndarray:
    k = len(centers) + 1
    a = RIDGE * np.eye(k)
    b = np.zeros((k, k))
    for i in range(len(t)):
        f = _rbf_one(t.observations[i], centers)
        fn = _rbf_one(t.next_observations[i], centers)
        if t.terminations[i]:
            a += np.outer(f, f)
            b += np.outer(f, f + GAMMA * fn)
        else:
            a += np.outer(f, f - GAMMA * fn)
            b += np.outer(f, f)
    return np.linalg.solve(a, b)


def _phi_sa(s: np.ndarray, action: int, centers: np.ndarray, n_actions: int) -> np.ndarray:
    f = _rbf_one(s, centers)
    out = np.zeros(len(f) * n_actions)
    out[action * len(f) : (action + 1) * len(f)] = f
    return out


def loop_lstd_q_rbf(t, centers: np.ndarray, w: np.ndarray, targets: str) -> np.ndarray:
    """LSTD-Q (``targets="reward"``) or state-action LSTD-mu (``"features"``), greedy in ``w``."""
    k = len(centers) + 1
    q = 3 * k
    p = 1 if targets == "reward" else k
    a = RIDGE * np.eye(q)
    b = np.zeros((q, p))
    for i in range(len(t)):
        s, s2 = t.observations[i], t.next_observations[i]
        f = _phi_sa(s, int(t.actions[i]), centers, 3)
        r = np.array([-1.0 if abs(s[0]) > np.pi / 2 else 0.0]) if p == 1 else _rbf_one(s, centers)
        if t.terminations[i]:
            r2 = (
                np.array([-1.0 if abs(s2[0]) > np.pi / 2 else 0.0])
                if p == 1
                else _rbf_one(s2, centers)
            )
            a += np.outer(f, f)
            b += np.outer(f, r + GAMMA * r2)
        else:
            best = max(range(3), key=lambda act: w @ _phi_sa(s2, act, centers, 3))
            a += np.outer(f, f - GAMMA * _phi_sa(s2, best, centers, 3))
            b += np.outer(f, r)
    return np.linalg.solve(a, b)


def _onehot(i: int, size: int) -> np.ndarray:
    v = np.zeros(size)
    v[i] = 1.0
    return v


def loop_lstd_mu_tab(t) -> np.ndarray:
    a = RIDGE * np.eye(25)
    b = np.zeros((25, 25))
    for i in range(len(t)):
        f = _onehot(int(t.observations[i]), 25)
        fn = _onehot(int(t.next_observations[i]), 25)
        if t.terminations[i]:
            a += np.outer(f, f)
            b += np.outer(f, f + GAMMA * fn)
        else:
            a += np.outer(f, f - GAMMA * fn)
            b += np.outer(f, f)
    return np.linalg.solve(a, b)


def loop_lstd_q_tab(t, w: np.ndarray, targets: str) -> np.ndarray:
    q = 100
    p = 1 if targets == "reward" else 25
    a = RIDGE * np.eye(q)
    b = np.zeros((q, p))

    def phi_sa(s: int, act: int) -> np.ndarray:
        return _onehot(act * 25 + s, q)

    for i in range(len(t)):
        s, s2 = int(t.observations[i]), int(t.next_observations[i])
        f = phi_sa(s, int(t.actions[i]))
        r = np.array([float(s == 24)]) if p == 1 else _onehot(s, 25)
        if t.terminations[i]:
            r2 = np.array([float(s2 == 24)]) if p == 1 else _onehot(s2, 25)
            a += np.outer(f, f)
            b += np.outer(f, r + GAMMA * r2)
        else:
            best = max(range(4), key=lambda act: w @ phi_sa(s2, act))
            a += np.outer(f, f - GAMMA * phi_sa(s2, best))
            b += np.outer(f, r)
    return np.linalg.solve(a, b)


# ------------------------------------------------------------------- benchmarks
def lspi_iteration(prepared, sa, policy, b: np.ndarray):
    """One iteration of :func:`lstdmu.lspi` on prepared data, exactly its loop body: ``A``
    for the greedy policy (``with_b=False``: ``B`` is computed once per run) and one solve."""
    stats = lstd_statistics(prepared, sa, None, gamma=GAMMA, policy=policy, with_b=False)
    return solve_system(stats.system(RIDGE)[0], b)


def bench_pendulum(n: int, repeats: int, with_loop: bool) -> list[Row]:
    f, sa = pendulum_features()
    t = pendulum_chunk(n, 1)
    arr = pendulum_arrays(t, f)
    ident = Identity(f.n_features)
    sa_id = StateAction(ident, 3)
    t_id = t.replace(
        observations=f._dense(t.observations), next_observations=f._dense(t.next_observations)
    )
    rng = np.random.default_rng(7)
    w = rng.normal(size=sa.n_features)
    pol, pol_id = GreedyPolicy(w, sa), GreedyPolicy(w, sa_id)
    pairs = _pairs(arr, _greedy_next(arr.xn_alive, w))
    prepared, prepared_id = prepare(t, sa), prepare(t_id, sa_id)
    # gram and B of the LSPI iteration bound (computed once by LSPI too)
    k = f.n_features
    gram = np.zeros((3 * k, 3 * k))
    for a in range(3):
        gram[a * k : (a + 1) * k, a * k : (a + 1) * k] = arr.x_by_a[a].T @ arr.x_by_a[a]
    b_lspi = np.ones((3 * k, 1))

    fns = {
        "mu": lambda: lstd_mu(t, f, f, gamma=GAMMA, ridge=RIDGE),
        "mu_id": lambda: lstd_mu(t_id, ident, ident, gamma=GAMMA, ridge=RIDGE),
        "mu_bound": lambda: bound_lstd_mu_dense(arr),
        "muq": lambda: lstd_mu_q(t, pol, f, sa, gamma=GAMMA, ridge=RIDGE),
        "muq_id": lambda: lstd_mu_q(t_id, pol_id, ident, sa_id, gamma=GAMMA, ridge=RIDGE),
        "muq_bound": lambda: bound_lstd_mu_q_dense(arr, w, pairs),
        "lspi_bound": lambda: bound_lspi_iteration_dense(arr, w, pairs, gram, b_lspi),
        "features": lambda: (f._dense(t.observations), f._dense(t.next_observations)),
        "lspi": lambda: lspi_iteration(prepared, sa, pol, b_lspi),
        "lspi_id": lambda: lspi_iteration(prepared_id, sa_id, pol_id, b_lspi),
    }
    med = interleaved_medians(fns, repeats)
    per_iter, per_iter_id = med["lspi"], med["lspi_id"]
    rows = [
        Row(
            "pendulum RBF", "lstd_mu", n, med["mu"], med["mu_bound"], med["mu_id"], med["features"]
        ),
        Row(
            "pendulum RBF",
            "lstd_mu_q",
            n,
            med["muq"],
            med["muq_bound"],
            med["muq_id"],
            med["features"],
        ),
        # LSPI on prepared data: features are cached after the first iteration
        Row("pendulum RBF", "LSPI iteration", n, per_iter, med["lspi_bound"], per_iter_id, None),
    ]
    # correctness of the bounds themselves (they compute the same systems)
    assert _rel(bound_lstd_mu_dense(arr), lstd_mu(t, f, f, gamma=GAMMA, ridge=RIDGE).weights) < 1e-8
    assert (
        _rel(
            bound_lstd_mu_q_dense(arr, w, pairs),
            lstd_mu_q(t, pol, f, sa, gamma=GAMMA, ridge=RIDGE).weights,
        )
        < 1e-8
    )
    if with_loop:
        c = f.centers
        loops = interleaved_medians(
            {
                "mu": lambda: loop_lstd_mu_rbf(t, c),
                "muq": lambda: loop_lstd_q_rbf(t, c, w, "features"),
                "q": lambda: loop_lstd_q_rbf(t, c, w, "reward"),
            },
            max(1, repeats // 3),
        )
        rows[0].loop, rows[0].loop_error = (
            loops["mu"],
            _rel(loop_lstd_mu_rbf(t, c), lstd_mu(t, f, f, gamma=GAMMA).weights),
        )
        rows[1].loop = loops["muq"]
        rows[1].loop_error = _rel(
            loop_lstd_q_rbf(t, c, w, "features"), lstd_mu_q(t, pol, f, sa, gamma=GAMMA).weights
        )
        from lstdmu import lstd_q

        rows[2].loop = loops["q"]
        rows[2].loop_error = _rel(
            loop_lstd_q_rbf(t, c, w, "reward"),
            lstd_q(t, pol, pendulum_reward_fn(), sa, gamma=GAMMA).weights,
        )
    return rows


def pendulum_reward_fn():
    from ._common import pendulum_reward

    return pendulum_reward


@dataclass
class GridArrays:
    s: np.ndarray
    sa: np.ndarray  # a * 25 + s
    s2_alive: np.ndarray
    sa_alive: np.ndarray
    pair_alive: np.ndarray  # s * 25 + s' (alive)
    pair_term: np.ndarray  # s * 25 + s' (terminated)
    sa_pair_term: np.ndarray  # (a * 25 + s) * 25 + s' (terminated)


def grid_arrays(t) -> GridArrays:
    s, s2, a = t.observations, t.next_observations, t.actions
    alive, term = ~t.terminations, t.terminations
    sa = a * 25 + s
    return GridArrays(
        s,
        sa,
        np.ascontiguousarray(s2[alive]),
        np.ascontiguousarray(sa[alive]),
        s[alive] * 25 + s2[alive],
        s[term] * 25 + s2[term],
        sa[term] * 25 + s2[term],
    )


def bound_lstd_mu_tab(g: GridArrays):
    d = np.diag(np.bincount(g.s, minlength=25).astype(float))
    a = d - GAMMA * np.bincount(g.pair_alive, minlength=625).reshape(25, 25) + RIDGE * np.eye(25)
    b = d + GAMMA * np.bincount(g.pair_term, minlength=625).reshape(25, 25)
    return _solve(a, b)


def _greedy_table(w: np.ndarray) -> np.ndarray:
    return np.argmax(w.reshape(4, 25).T, axis=1)


def bound_lstd_mu_q_tab(g: GridArrays, w: np.ndarray):
    counts = np.bincount(g.sa, minlength=100).astype(float)
    nxt = _greedy_table(w)[g.s2_alive] * 25 + g.s2_alive
    boot = np.bincount(g.sa_alive * 100 + nxt, minlength=10000).reshape(100, 100)
    b = np.zeros((100, 25))
    idx = np.arange(100)
    b[idx, idx % 25] = counts
    b += GAMMA * np.bincount(g.sa_pair_term, minlength=2500).reshape(100, 25)
    return _solve(np.diag(counts) - GAMMA * boot + RIDGE * np.eye(100), b)


def bound_lspi_iteration_tab(g: GridArrays, w: np.ndarray, gram: np.ndarray, b: np.ndarray):
    nxt = _greedy_table(w)[g.s2_alive] * 25 + g.s2_alive
    boot = np.bincount(g.sa_alive * 100 + nxt, minlength=10000).reshape(100, 100)
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(100), b)


def bench_gridworld(n: int, repeats: int, with_loop: bool) -> list[Row]:
    tab, sa = gridworld_features()
    t = gridworld_chunk(n, 2)
    g = grid_arrays(t)
    w = np.random.default_rng(8).normal(size=100)
    pol = GreedyPolicy(w, sa)
    prepared = prepare(t, sa)
    gram = np.diag(np.bincount(g.sa, minlength=100).astype(float))
    b_lspi = np.ones((100, 1))
    fns = {
        "mu": lambda: lstd_mu(t, tab, tab, gamma=GAMMA, ridge=RIDGE),
        "mu_bound": lambda: bound_lstd_mu_tab(g),
        "muq": lambda: lstd_mu_q(t, pol, tab, sa, gamma=GAMMA, ridge=RIDGE),
        "muq_bound": lambda: bound_lstd_mu_q_tab(g, w),
        "lspi_bound": lambda: bound_lspi_iteration_tab(g, w, gram, b_lspi),
        "lspi": lambda: lspi_iteration(prepared, sa, pol, b_lspi),
    }
    med = interleaved_medians(fns, repeats)
    per_iter = med["lspi"]
    rows = [
        Row("GridWorld tabular", "lstd_mu", n, med["mu"], med["mu_bound"]),
        Row("GridWorld tabular", "lstd_mu_q", n, med["muq"], med["muq_bound"]),
        Row("GridWorld tabular", "LSPI iteration", n, per_iter, med["lspi_bound"]),
    ]
    assert _rel(bound_lstd_mu_tab(g), lstd_mu(t, tab, tab, gamma=GAMMA, ridge=RIDGE).weights) < 1e-8
    assert (
        _rel(
            bound_lstd_mu_q_tab(g, w), lstd_mu_q(t, pol, tab, sa, gamma=GAMMA, ridge=RIDGE).weights
        )
        < 1e-8
    )
    if with_loop:
        from lstdmu import lstd_q

        loops = interleaved_medians(
            {
                "mu": lambda: loop_lstd_mu_tab(t),
                "muq": lambda: loop_lstd_q_tab(t, w, "features"),
                "q": lambda: loop_lstd_q_tab(t, w, "reward"),
            },
            max(1, repeats // 3),
        )
        rows[0].loop, rows[0].loop_error = (
            loops["mu"],
            _rel(loop_lstd_mu_tab(t), lstd_mu(t, tab, tab, gamma=GAMMA).weights),
        )
        rows[1].loop = loops["muq"]
        rows[1].loop_error = _rel(
            loop_lstd_q_tab(t, w, "features"), lstd_mu_q(t, pol, tab, sa, gamma=GAMMA).weights
        )
        rows[2].loop = loops["q"]
        rows[2].loop_error = _rel(
            loop_lstd_q_tab(t, w, "reward"),
            lstd_q(t, pol, gridworld_reward, sa, gamma=GAMMA).weights,
        )
    return rows


def run(sizes: list[int], repeats: int) -> list[Row]:
    rows: list[Row] = []
    for n in sizes:
        loop = n == 10_000
        rows += bench_pendulum(n, repeats, loop)
        rows += bench_gridworld(n, repeats, loop)
    return rows
