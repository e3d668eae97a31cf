"""An LSPI iteration with many state-action features, against the bound of its products.

The case of ``lstdmu learn`` on Acrobot-v1 with ``--features rbf:3``: 6-d observations,
a 3^6 Gaussian grid plus a bias (730 state features), 3 actions (2190 state-action
features), random-action transitions recorded from Gymnasium. One LSPI iteration
after the first is, as :func:`lstdmu.lspi` runs it on prepared data, the bootstrap
product ``sum_t psi(s_t, a_t) psi(s'_t, pi(s'_t))^T`` for the current greedy policy
(its greedy actions included) and one solve. The bound is what no implementation
avoids: the block-diagonal Gram ``sum_t psi_t psi_t^T`` (one ``k x k`` product per
action on rows already grouped, bare numpy) and one LU solve of the ``q x q`` system.
The first iteration also evaluates the next states' features; it is timed too.

The Gram matrix is symmetric (numpy computes ``X^T X`` with SYRK, half the
multiplications of a general product), while the bootstrap product is a general
``X^T Y``: an iteration's own products alone cost about twice the bound. So the
benchmark also times those products on rows grouped beforehand (bare numpy GEMMs,
``pairs``): the iteration against them shows the library's own overhead (grouping the
rows by action pair, greedy actions, accumulation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

import lstdmu
from lstdmu.features import StateAction
from lstdmu.features.spec import parse_features
from lstdmu.policies import GreedyPolicy
from lstdmu.td.statistics import lstd_statistics, prepare, solve_system

GAMMA = 0.99
RIDGE = 0.1


@dataclass
class Row:
    n: int
    q: int
    rbf: float  # seconds: the state features of n observations
    first: float  # the first iteration (next-state features included)
    iteration: float  # a later iteration: bootstrap product, greedy actions, solve
    gram: float  # bound part: block-diagonal Gram, bare numpy (SYRK: A^T A)
    solve: float  # bound part: one LU solve
    pairs: float  # the bootstrap's own products on rows grouped beforehand, bare numpy (GEMM)

    @property
    def bound(self) -> float:
        return self.gram + self.solve

    @property
    def ratio(self) -> float:
        return self.iteration / self.bound

    @property
    def ratio_products(self) -> float:
        """Against the products an iteration cannot avoid: the bootstrap's GEMMs + solve."""
        return self.iteration / (self.pairs + self.solve)


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run(n: int = 50_000, repeats: int = 3, seed: int = 0) -> Row:
    import gymnasium as gym

    data = lstdmu.collect(gym.make("Acrobot-v1"), "random", n_transitions=n, seed=seed)
    obs = np.concatenate([data.observations, data.next_observations])
    phi = parse_features("rbf:3", obs, observation_space=gym.make("Acrobot-v1").observation_space)
    sa = StateAction(phi, 3)
    q = sa.n_features
    rbf = _median(lambda: phi(data.observations), repeats)
    prepared = prepare(data, sa)
    w = np.random.default_rng(seed).normal(size=q)

    def iteration(policy: GreedyPolicy, b: np.ndarray) -> None:
        stats = lstd_statistics(prepared, None, sa, gamma=GAMMA, policy=policy, with_b=False)
        solve_system(stats.system(RIDGE)[0], b)

    b = np.ones((q, 1))
    t0 = time.perf_counter()
    iteration(GreedyPolicy(w, sa), b)  # evaluates and caches the next states' features
    first = time.perf_counter() - t0
    f = phi(data.observations)
    groups = [np.ascontiguousarray(f[data.actions == a]) for a in range(3)]
    fn = phi(data.next_observations)
    b_next = GreedyPolicy(w, sa)(data.next_observations)
    pair_rows = [(data.actions == a) & (b_next == b) for a in range(3) for b in range(3)]
    pairs = [(np.ascontiguousarray(f[r]), np.ascontiguousarray(fn[r])) for r in pair_rows]
    stats = lstd_statistics(
        prepared, None, sa, gamma=GAMMA, policy=GreedyPolicy(w, sa), with_b=False
    )
    a_mat = stats.system(RIDGE)[0]
    times = {"it": [], "gram": [], "solve": [], "pairs": []}
    for k in range(repeats):  # interleaved: the machine's load falls on all alike
        pol = GreedyPolicy(w + k * 1e-3, sa)
        t0 = time.perf_counter()
        iteration(pol, b)
        times["it"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for g in groups:
            g.T @ g
        times["gram"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sla.lu_solve(sla.lu_factor(a_mat), b)
        times["solve"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for x, y in pairs:
            x.T @ y
        times["pairs"].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    return Row(n, q, rbf, first, med["it"], med["gram"], med["solve"], med["pairs"])


@dataclass
class BeforeAfter:
    """Issue 19's two changes, each against the code path it replaced, interleaved in one run
    (medians): a later iteration with the rows gathered into a fresh array per piece
    (``before``) or into one reused buffer (``after``), and LSPI's first iteration with
    the reward ``theta . phi`` evaluated again (a reward the loop cannot look into) or
    from the prepared base features."""

    n: int
    q: int
    iteration_before: float
    iteration_after: float
    first_before: float
    first_after: float
    bound: float  # the products an iteration cannot avoid: the bootstrap's GEMMs + solve

    def line(self) -> str:
        return (
            f"n={self.n} q={self.q}: iteration {self.iteration_before:.2f} -> "
            f"{self.iteration_after:.2f} s ({self.iteration_before / self.bound:.2f}x -> "
            f"{self.iteration_after / self.bound:.2f}x its GEMMs + solve {self.bound:.2f} s); "
            f"first iteration {self.first_before:.2f} -> {self.first_after:.2f} s"
        )


def before_after(n: int = 50_000, repeats: int = 3, seed: int = 0) -> BeforeAfter:
    import gymnasium as gym

    import lstdmu.features.design as design
    from lstdmu.policies.rewards import LinearReward

    env = gym.make("Acrobot-v1")
    data = lstdmu.collect(env, "random", n_transitions=n, seed=seed)
    obs = np.concatenate([data.observations, data.next_observations])
    phi = parse_features("rbf:3", obs, observation_space=env.observation_space)
    sa = StateAction(phi, 3)
    q = sa.n_features
    prepared = prepare(data, sa)
    rng = np.random.default_rng(seed)
    w = rng.normal(size=q)
    reward = LinearReward(rng.normal(size=phi.n_features), phi)
    b = np.ones((q, 1))
    fast_take = design._GatherBuffer.take

    def iteration(k: int, buffered: bool) -> float:
        design._GatherBuffer.take = (
            fast_take if buffered else (lambda s, x, i: design._gather(x, i))
        )
        try:
            t0 = time.perf_counter()
            stats = lstd_statistics(
                prepared, None, sa, gamma=GAMMA, policy=GreedyPolicy(w + k * 1e-3, sa),
                with_b=False,
            )  # fmt: skip
            solve_system(stats.system(RIDGE)[0], b)
            return time.perf_counter() - t0
        finally:
            design._GatherBuffer.take = fast_take

    def first(own: bool) -> float:
        r = reward if own else (lambda o: reward(o))
        t0 = time.perf_counter()
        lstdmu.lspi(prepared, r, sa, gamma=GAMMA, ridge=RIDGE, max_iter=1)
        return time.perf_counter() - t0

    iteration(0, True)  # caches the next states' features
    f = phi(data.observations)
    fn = phi(data.next_observations)
    b_next = GreedyPolicy(w, sa)(data.next_observations)
    pair_rows = [(data.actions == a) & (b_next == c) for a in range(3) for c in range(3)]
    pairs = [(np.ascontiguousarray(f[r]), np.ascontiguousarray(fn[r])) for r in pair_rows]
    stats = lstd_statistics(
        prepared, None, sa, gamma=GAMMA, policy=GreedyPolicy(w, sa), with_b=False
    )
    a_mat = stats.system(RIDGE)[0]
    t = {"ib": [], "ia": [], "fb": [], "fa": [], "bound": []}
    for k in range(repeats):  # interleaved: the machine's load falls on all alike
        t["ib"].append(iteration(k, False))
        t["ia"].append(iteration(k, True))
        t["fb"].append(first(False))
        t["fa"].append(first(True))
        t0 = time.perf_counter()
        for x, y in pairs:
            x.T @ y
        sla.lu_solve(sla.lu_factor(a_mat), b)
        t["bound"].append(time.perf_counter() - t0)
    m = {k: float(np.median(v)) for k, v in t.items()}
    return BeforeAfter(n, q, m["ib"], m["ia"], m["fb"], m["fa"], m["bound"])


if __name__ == "__main__":
    import sys

    if "--before-after" in sys.argv:
        print(before_after().line())
        raise SystemExit(0)
    r = run()
    print(
        f"n={r.n} q={r.q}: RBF {r.rbf:.2f} s, first iteration {r.first:.2f} s, iteration "
        f"{r.iteration:.2f} s, bound {r.bound:.2f} s (Gram {r.gram:.2f} + solve {r.solve:.2f}), "
        f"iteration / bound {r.ratio:.2f}, iteration / (its GEMMs + solve) {r.ratio_products:.2f}"
    )
