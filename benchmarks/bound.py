"""Estimators at the bound: ``lstd_mu``, ``lstd_mu_q`` and one LSPI iteration.

The **bound** is the cost of the products any implementation needs, timed with bare
numpy on feature arrays computed beforehand (``X = psi(s)``, ``X' = psi(s')`` as
``(n, k)`` arrays; for tabular features the state, action and next-state index
arrays), written the plain vectorised way: per action block the rows of that block
(a boolean mask) and one ``k x k`` product ``X_a^T X_a``; per pair (action, next
action) one ``k x k`` bootstrap product; the terminal part of ``B``; ``Q`` values and
``argmax`` of the greedy policy at the next states (state-action forms); one LU
solve. Never a dense ``(3k) x (3k)`` product over zero-padded rows. For tabular
features, ``np.bincount`` over the pair index. It does **not** include evaluating the
RBF features; that is timed on its own: the library's RBF on the observations and
the next observations, which any implementation evaluates once, on the whole arrays
(``RBF ms``) and in blocks of 16384 rows as the library does (``RBF blocked ms``:
in cache, several times cheaper at 1e6 rows).

Also timed, stricter still: **products only**, the same BLAS calls on arrays already
grouped by action and contiguous (no mask, no gather), a floor no implementation
that must find the rows of each block reaches.

Ratios (figures of the same run, medians of interleaved repeats):

- ``lib / bound``: the library on the pendulum data whose observations *are* the
  feature vectors (an identity feature map: no feature evaluation), or on the
  tabular data, against the bound: the estimator's own overhead.
- ``lib / (bound + RBF blocked)``: the library with the RBF basis against the bound
  plus the cheaper of the two feature evaluations.

The **loop** is a plain per-transition Python loop (features of one state at a time,
``np.outer`` updates: how most public LSTD code is written), timed at 1e4
transitions; its result is checked against the library's. For "LSPI iteration" it is
one LSTD-Q solve by the loop, features included (public LSPI code recomputes them
at every iteration), against the library's iteration on prepared data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from lstdmu import lstd_mu, lstd_mu_q, lstd_q, prepare
from lstdmu.features import FeatureMap, StateAction
from lstdmu.features.design import Dense
from lstdmu.policies import GreedyPolicy
from lstdmu.td.statistics import lstd_statistics, solve_system

from ._common import (
    GAMMA,
    RIDGE,
    gridworld_chunk,
    gridworld_features,
    gridworld_reward,
    interleaved_medians,
    pendulum_chunk,
    pendulum_features,
    pendulum_reward,
)

BLOCK = 1 << 14  # rows per block when timing the RBF the way the library evaluates it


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
    bound: float  # seconds, bare numpy on precomputed features
    products: float  # seconds, products only on pre-grouped contiguous features
    impl_identity: float | None = None  # the library on identity features (pendulum)
    features: float | None = None  # seconds, RBF evaluation on whole arrays (pendulum)
    features_blocked: float | None = None  # seconds, RBF evaluation in 16384-row blocks
    loop: float | None = None  # seconds, per-transition loop (1e4 only)
    loop_error: float | None = None  # max relative difference loop vs library

    @property
    def own(self) -> float:
        return self.impl if self.impl_identity is None else self.impl_identity

    @property
    def ratio_bound(self) -> float:
        return self.own / self.bound

    @property
    def ratio_products(self) -> float:
        return self.own / self.products

    @property
    def ratio_total(self) -> float | None:
        if self.features_blocked is None:
            return None
        return self.impl / (self.bound + self.features_blocked)

    @property
    def loop_speedup(self) -> float | None:
        return None if self.loop is None else self.loop / self.impl


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return sla.lu_solve(sla.lu_factor(a, check_finite=False), b, check_finite=False)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def lspi_iteration(prepared, sa, policy, b: np.ndarray):
    """One iteration of :func:`lstdmu.lspi` on prepared data, exactly its loop body: ``A``
    for the greedy policy (``with_b=False``: ``B`` is computed once per run) and one solve."""
    stats = lstd_statistics(prepared, None, sa, gamma=GAMMA, policy=policy, with_b=False)
    return solve_system(stats.system(RIDGE)[0], b)


# ----------------------------------------------------------- pendulum bounds
@dataclass
class Dense3:
    """Precomputed pendulum features (3 actions) and their grouped, contiguous copies."""

    x: np.ndarray  # (n, k) psi(s)
    xn: np.ndarray  # (n, k) psi(s')
    act: np.ndarray
    term: np.ndarray  # bool
    alive: np.ndarray  # bool
    x_alive: np.ndarray  # contiguous rows (what prepared LSPI data keeps)
    xn_alive: np.ndarray
    act_alive: np.ndarray
    x_by_a: list[np.ndarray]  # pre-grouped, for "products only"
    x_term: np.ndarray
    xn_term: np.ndarray
    x_term_by_a: list[np.ndarray]
    xn_term_by_a: list[np.ndarray]


def dense3(t, f) -> Dense3:
    x, xn = f._dense(t.observations), f._dense(t.next_observations)
    term = t.terminations.copy()
    alive, act = ~term, t.actions
    c = np.ascontiguousarray
    return Dense3(
        x,
        xn,
        act,
        term,
        alive,
        c(x[alive]),
        c(xn[alive]),
        c(act[alive]),
        [c(x[act == a]) for a in range(3)],
        c(x[term]),
        c(xn[term]),
        [c(x[term & (act == a)]) for a in range(3)],
        [c(xn[term & (act == a)]) for a in range(3)],
    )


def _greedy_next(xn: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.argmax(xn @ w.reshape(3, -1).T, axis=1)


def grouped_pairs(d: Dense3, w: np.ndarray) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Contiguous (x, x') rows of each (action, next action) pair among the alive rows."""
    nb = _greedy_next(d.xn_alive, w)
    out = []
    for a in range(3):
        for b in range(3):
            m = (d.act_alive == a) & (nb == b)
            if m.any():
                out.append(
                    (a, b, np.ascontiguousarray(d.x_alive[m]), np.ascontiguousarray(d.xn_alive[m]))
                )
    return out


def bare_lstd_mu_dense(d: Dense3):
    g = d.x.T @ d.x
    a = g - GAMMA * (d.x[d.alive].T @ d.xn[d.alive]) + RIDGE * np.eye(g.shape[0])
    b = g + GAMMA * (d.x[d.term].T @ d.xn[d.term])
    return _solve(a, b)


def products_lstd_mu_dense(d: Dense3):
    g = d.x.T @ d.x
    a = g - GAMMA * (d.x_alive.T @ d.xn_alive) + RIDGE * np.eye(g.shape[0])
    b = g + GAMMA * (d.x_term.T @ d.xn_term)
    return _solve(a, b)


def _blocks_b(gram: np.ndarray, k: int, terms) -> np.ndarray:
    out = np.concatenate([gram[a * k : (a + 1) * k, a * k : (a + 1) * k] for a in range(3)])
    for a, part in enumerate(terms):
        out[a * k : (a + 1) * k] += GAMMA * part
    return out


def bare_lstd_mu_q_dense(d: Dense3, w: np.ndarray):
    k = d.x.shape[1]
    q = 3 * k
    gram, boot = np.zeros((q, q)), np.zeros((q, q))
    for a in range(3):
        xa = d.x[d.act == a]
        gram[a * k : (a + 1) * k, a * k : (a + 1) * k] = xa.T @ xa
    nb = _greedy_next(d.xn, w)
    for a in range(3):
        for b in range(3):
            m = d.alive & (d.act == a) & (nb == b)
            boot[a * k : (a + 1) * k, b * k : (b + 1) * k] = d.x[m].T @ d.xn[m]
    terms = []
    for a in range(3):
        m = d.term & (d.act == a)
        terms.append(d.x[m].T @ d.xn[m])
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(q), _blocks_b(gram, k, terms))


def products_lstd_mu_q_dense(d: Dense3, w: np.ndarray, pairs):
    k = d.x.shape[1]
    q = 3 * k
    gram, boot = np.zeros((q, q)), np.zeros((q, q))
    for a in range(3):
        xa = d.x_by_a[a]
        gram[a * k : (a + 1) * k, a * k : (a + 1) * k] = xa.T @ xa
    _greedy_next(d.xn_alive, w)  # the policy at s' (the grouping used its result)
    for a, b, xs, xns in pairs:
        boot[a * k : (a + 1) * k, b * k : (b + 1) * k] = xs.T @ xns
    terms = [d.x_term_by_a[a].T @ d.xn_term_by_a[a] for a in range(3)]
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(q), _blocks_b(gram, k, terms))


def bare_lspi_iteration_dense(d: Dense3, w: np.ndarray, gram: np.ndarray, b: np.ndarray):
    """On what prepared data keep (the alive rows' features and actions)."""
    k = d.x.shape[1]
    q = 3 * k
    boot = np.zeros((q, q))
    nb = _greedy_next(d.xn_alive, w)
    for a in range(3):
        for bb in range(3):
            m = (d.act_alive == a) & (nb == bb)
            boot[a * k : (a + 1) * k, bb * k : (bb + 1) * k] = d.x_alive[m].T @ d.xn_alive[m]
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(q), b)


def products_lspi_iteration_dense(d: Dense3, w: np.ndarray, pairs, gram, b):
    k = d.x.shape[1]
    q = 3 * k
    _greedy_next(d.xn_alive, w)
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
def bench_pendulum(n: int, repeats: int, with_loop: bool) -> list[Row]:
    f, sa = pendulum_features()
    t = pendulum_chunk(n, 1)
    d = dense3(t, f)
    ident = Identity(f.n_features)
    sa_id = StateAction(ident, 3)
    t_id = t.replace(observations=d.x, next_observations=d.xn)
    w = np.random.default_rng(7).normal(size=sa.n_features)
    pol, pol_id = GreedyPolicy(w, sa), GreedyPolicy(w, sa_id)
    pairs = grouped_pairs(d, w)
    prepared, prepared_id = prepare(t, sa), prepare(t_id, sa_id)
    k = f.n_features
    gram = np.zeros((3 * k, 3 * k))  # computed once per LSPI run, as B
    for a in range(3):
        gram[a * k : (a + 1) * k, a * k : (a + 1) * k] = d.x_by_a[a].T @ d.x_by_a[a]
    b_lspi = np.ones((3 * k, 1))
    kw = dict(gamma=GAMMA, ridge=RIDGE)
    fns = {
        "mu": lambda: lstd_mu(t, f, f, **kw),
        "mu_id": lambda: lstd_mu(t_id, ident, ident, **kw),
        "mu_bound": lambda: bare_lstd_mu_dense(d),
        "mu_prod": lambda: products_lstd_mu_dense(d),
        "muq": lambda: lstd_mu_q(t, pol, f, sa, **kw),
        "muq_id": lambda: lstd_mu_q(t_id, pol_id, ident, sa_id, **kw),
        "muq_bound": lambda: bare_lstd_mu_q_dense(d, w),
        "muq_prod": lambda: products_lstd_mu_q_dense(d, w, pairs),
        "lspi": lambda: lspi_iteration(prepared, sa, pol, b_lspi),
        "lspi_id": lambda: lspi_iteration(prepared_id, sa_id, pol_id, b_lspi),
        "lspi_bound": lambda: bare_lspi_iteration_dense(d, w, gram, b_lspi),
        "lspi_prod": lambda: products_lspi_iteration_dense(d, w, pairs, gram, b_lspi),
        "features": lambda: (f._dense(t.observations), f._dense(t.next_observations)),
        "features_blocked": lambda: [
            f._dense(obs[lo : lo + BLOCK])
            for obs in (t.observations, t.next_observations)
            for lo in range(0, n, BLOCK)
        ],
    }
    med = interleaved_medians(fns, repeats)
    name = "pendulum RBF"
    rows = [
        Row(
            name,
            "lstd_mu",
            n,
            med["mu"],
            med["mu_bound"],
            med["mu_prod"],
            med["mu_id"],
            med["features"],
            med["features_blocked"],
        ),
        Row(
            name,
            "lstd_mu_q",
            n,
            med["muq"],
            med["muq_bound"],
            med["muq_prod"],
            med["muq_id"],
            med["features"],
            med["features_blocked"],
        ),
        # on prepared data the features are computed once: no RBF in an iteration
        Row(
            name,
            "LSPI iteration",
            n,
            med["lspi"],
            med["lspi_bound"],
            med["lspi_prod"],
            med["lspi_id"],
        ),
    ]
    # the bounds compute the same systems as the library
    want_mu = lstd_mu(t, f, f, **kw).weights
    want_muq = lstd_mu_q(t, pol, f, sa, **kw).weights
    assert (
        max(_rel(bare_lstd_mu_dense(d), want_mu), _rel(products_lstd_mu_dense(d), want_mu)) < 1e-8
    )
    assert _rel(bare_lstd_mu_q_dense(d, w), want_muq) < 1e-8
    assert _rel(products_lstd_mu_q_dense(d, w, pairs), want_muq) < 1e-8
    want_it = lspi_iteration(prepared, sa, pol, b_lspi)[0]
    assert _rel(bare_lspi_iteration_dense(d, w, gram, b_lspi), want_it) < 1e-8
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
        rows[0].loop, rows[0].loop_error = loops["mu"], _rel(loop_lstd_mu_rbf(t, c), want_mu)
        rows[1].loop = loops["muq"]
        rows[1].loop_error = _rel(loop_lstd_q_rbf(t, c, w, "features"), want_muq)
        rows[2].loop = loops["q"]
        rows[2].loop_error = _rel(
            loop_lstd_q_rbf(t, c, w, "reward"), lstd_q(t, pol, pendulum_reward, sa, **kw).weights
        )
    return rows


# ------------------------------------------------------------- tabular bounds
@dataclass
class Tab:
    s: np.ndarray
    a: np.ndarray
    s2: np.ndarray
    term: np.ndarray  # bool
    alive: np.ndarray  # bool
    sa_alive: np.ndarray  # what prepared LSPI data keep
    s2_alive: np.ndarray
    pair_alive: np.ndarray  # precomputed pair indices, for "products only"
    pair_term: np.ndarray
    sa: np.ndarray
    sa_pair_term: np.ndarray


def tab(t) -> Tab:
    s, s2, a = t.observations, t.next_observations, t.actions
    term = t.terminations.copy()
    alive = ~term
    sa = a * 25 + s
    return Tab(
        s,
        a,
        s2,
        term,
        alive,
        sa[alive],
        s2[alive],
        s[alive] * 25 + s2[alive],
        s[term] * 25 + s2[term],
        sa,
        sa[term] * 25 + s2[term],
    )


def _tab_system(d_counts: np.ndarray, pair_alive: np.ndarray, pair_term: np.ndarray):
    d = np.diag(d_counts.astype(float))
    a = d - GAMMA * np.bincount(pair_alive, minlength=625).reshape(25, 25) + RIDGE * np.eye(25)
    b = d + GAMMA * np.bincount(pair_term, minlength=625).reshape(25, 25)
    return _solve(a, b)


def bare_lstd_mu_tab(g: Tab):
    m, e = g.alive, g.term
    return _tab_system(np.bincount(g.s, minlength=25), g.s[m] * 25 + g.s2[m], g.s[e] * 25 + g.s2[e])


def products_lstd_mu_tab(g: Tab):
    return _tab_system(np.bincount(g.s, minlength=25), g.pair_alive, g.pair_term)


def _greedy_table(w: np.ndarray) -> np.ndarray:
    return np.argmax(w.reshape(4, 25).T, axis=1)


def _tab_q_system(counts: np.ndarray, boot_pairs: np.ndarray, sa_pair_term: np.ndarray):
    boot = np.bincount(boot_pairs, minlength=10000).reshape(100, 100)
    b = np.zeros((100, 25))
    idx = np.arange(100)
    b[idx, idx % 25] = counts
    b += GAMMA * np.bincount(sa_pair_term, minlength=2500).reshape(100, 25)
    return _solve(np.diag(counts) - GAMMA * boot + RIDGE * np.eye(100), b)


def bare_lstd_mu_q_tab(g: Tab, w: np.ndarray):
    sa = g.a * 25 + g.s
    counts = np.bincount(sa, minlength=100).astype(float)
    m, e = g.alive, g.term
    s2 = g.s2[m]
    nxt = _greedy_table(w)[s2] * 25 + s2
    return _tab_q_system(counts, sa[m] * 100 + nxt, sa[e] * 25 + g.s2[e])


def products_lstd_mu_q_tab(g: Tab, w: np.ndarray):
    counts = np.bincount(g.sa, minlength=100).astype(float)
    nxt = _greedy_table(w)[g.s2_alive] * 25 + g.s2_alive
    return _tab_q_system(counts, g.sa_alive * 100 + nxt, g.sa_pair_term)


def lspi_iteration_tab(g: Tab, w: np.ndarray, gram: np.ndarray, b: np.ndarray):
    """On what prepared data keep (bare numpy and products only are the same here)."""
    nxt = _greedy_table(w)[g.s2_alive] * 25 + g.s2_alive
    boot = np.bincount(g.sa_alive * 100 + nxt, minlength=10000).reshape(100, 100)
    return _solve(gram - GAMMA * boot + RIDGE * np.eye(100), b)


def bench_gridworld(n: int, repeats: int, with_loop: bool) -> list[Row]:
    tabular, sa = gridworld_features()
    t = gridworld_chunk(n, 2)
    g = tab(t)
    w = np.random.default_rng(8).normal(size=100)
    pol = GreedyPolicy(w, sa)
    prepared = prepare(t, sa)
    gram = np.diag(np.bincount(g.sa, minlength=100).astype(float))
    b_lspi = np.ones((100, 1))
    kw = dict(gamma=GAMMA, ridge=RIDGE)
    fns = {
        "mu": lambda: lstd_mu(t, tabular, tabular, **kw),
        "mu_bound": lambda: bare_lstd_mu_tab(g),
        "mu_prod": lambda: products_lstd_mu_tab(g),
        "muq": lambda: lstd_mu_q(t, pol, tabular, sa, **kw),
        "muq_bound": lambda: bare_lstd_mu_q_tab(g, w),
        "muq_prod": lambda: products_lstd_mu_q_tab(g, w),
        "lspi": lambda: lspi_iteration(prepared, sa, pol, b_lspi),
        "lspi_bound": lambda: lspi_iteration_tab(g, w, gram, b_lspi),
    }
    med = interleaved_medians(fns, repeats)
    name = "GridWorld tabular"
    rows = [
        Row(name, "lstd_mu", n, med["mu"], med["mu_bound"], med["mu_prod"]),
        Row(name, "lstd_mu_q", n, med["muq"], med["muq_bound"], med["muq_prod"]),
        Row(name, "LSPI iteration", n, med["lspi"], med["lspi_bound"], med["lspi_bound"]),
    ]
    want_mu = lstd_mu(t, tabular, tabular, **kw).weights
    want_muq = lstd_mu_q(t, pol, tabular, sa, **kw).weights
    assert max(_rel(bare_lstd_mu_tab(g), want_mu), _rel(products_lstd_mu_tab(g), want_mu)) < 1e-8
    assert _rel(bare_lstd_mu_q_tab(g, w), want_muq) < 1e-8
    assert _rel(products_lstd_mu_q_tab(g, w), want_muq) < 1e-8
    assert (
        _rel(lspi_iteration_tab(g, w, gram, b_lspi), lspi_iteration(prepared, sa, pol, b_lspi)[0])
        < 1e-8
    )
    if with_loop:
        loops = interleaved_medians(
            {
                "mu": lambda: loop_lstd_mu_tab(t),
                "muq": lambda: loop_lstd_q_tab(t, w, "features"),
                "q": lambda: loop_lstd_q_tab(t, w, "reward"),
            },
            max(1, repeats // 3),
        )
        rows[0].loop, rows[0].loop_error = loops["mu"], _rel(loop_lstd_mu_tab(t), want_mu)
        rows[1].loop = loops["muq"]
        rows[1].loop_error = _rel(loop_lstd_q_tab(t, w, "features"), want_muq)
        rows[2].loop = loops["q"]
        rows[2].loop_error = _rel(
            loop_lstd_q_tab(t, w, "reward"), lstd_q(t, pol, gridworld_reward, sa, **kw).weights
        )
    return rows


def run(sizes: list[int], repeats: int) -> list[Row]:
    rows: list[Row] = []
    for n in sizes:
        loop = n == 10_000
        rows += bench_pendulum(n, repeats, loop)
        rows += bench_gridworld(n, repeats, loop)
    return rows
