"""The kNN averager at scale: ``python -m benchmarks.averager [--sizes 10000,100000]``.

On synthetic pendulum transitions (``_common.pendulum_chunk``: 2-d states, 3 actions,
the real dynamics) and 4-d ones of CartPole's shape (states normal, next states a
small step away, 2 actions), with the pendulum's 10 RBF reward features (on the
first two coordinates for the 4-d data), k = 5 and 100 start states: the time to
build the neighbour cells once per batch (one KD-tree per action, queried for every
next state and start state: ``prepare``), then the time of one policy evaluation
(a greedy policy: ``evaluate``, the fixed point solved by the default solver) and,
where it is affordable, by one sparse LU (``lu``; it fills in on a kNN graph: the
solver iterates beyond ``LU_MAX_ROWS`` unknowns). Medians of ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lstdmu.data import Transitions
from lstdmu.features import RBF, StateAction, grid, pendulum_features
from lstdmu.irl import AveragerEstimator
from lstdmu.policies import GreedyPolicy
from lstdmu.td.averagers import LU_MAX_ROWS

from ._common import median_time, pendulum_chunk


def _four_d(n: int, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 4))
    term = rng.random(n) < 0.05
    return Transitions(
        observations=obs,
        actions=rng.integers(2, size=n),
        next_observations=obs + 0.1 * rng.normal(size=(n, 4)),
        terminations=term,
        truncations=np.zeros(n, bool),
    )


def run(sizes: list[int], repeats: int) -> list[dict]:
    rbf = pendulum_features()[0]
    rows = []
    for kind in ("pendulum 2-d", "cartpole-like 4-d"):
        for n in sizes:
            if kind.startswith("pendulum"):
                data, phi, n_a = pendulum_chunk(n, 0), rbf, 3
            else:
                data, n_a = _four_d(n, 0), 2

                def phi(s):
                    return rbf(np.asarray(s)[:, :2])

            starts = data.observations[:100]
            w = np.random.default_rng(1).normal(size=10 * n_a)
            policy = GreedyPolicy(w, StateAction(rbf, n_a)) if n_a == 3 else _Greedy4(w, rbf)

            def fresh(solver="auto", data=data, phi=phi, starts=starts):
                return AveragerEstimator(phi, gamma=0.9, data=data, start_observations=starts,
                                         solver=solver)  # fmt: skip

            def prepare(fresh=fresh):
                _ = fresh().prepared

            est = fresh()
            _ = est.prepared
            row = {
                "data": kind,
                "n": n,
                "prepare s": median_time(prepare, repeats, warmup=0),
                "evaluate s": median_time(lambda est=est, p=policy: est.policy(p), repeats),
            }
            if n <= 2 * LU_MAX_ROWS:
                lu = fresh("lu")
                _ = lu.prepared
                row["lu s"] = median_time(lambda lu=lu, p=policy: lu.policy(p), repeats)
                row["|auto - lu|"] = float(np.abs(est.policy(policy) - lu.policy(policy)).max())
            rows.append(row)
            print(row, flush=True)
    return rows


class _Greedy4:
    """Greedy in RBF features of the first two coordinates (4-d states, 2 actions)."""

    def __init__(self, w, rbf):
        self.p = GreedyPolicy(w, StateAction(rbf, 2))

    def __call__(self, obs):
        return self.p(np.asarray(obs)[:, :2])


def greedy_reuse(n: int, per_dim: int, repeats: int) -> dict:
    """Issue 19: a greedy policy's evaluation with its basis at the next and start states
    kept (``after``) against the same policy as a plain callable (``before``: the basis
    evaluated at every call), interleaved; pendulum data, a ``per_dim^2`` RBF grid plus a
    bias as the policy's basis (the loop's LSPI basis), medians."""
    data = pendulum_chunk(n, 0)
    basis = RBF(grid(np.linspace(-1.5, 1.5, per_dim), np.linspace(-3, 3, per_dim)), sigma=0.5)
    sa = StateAction(basis, 3)
    phi = pendulum_features()[0]
    est = AveragerEstimator(phi, gamma=0.9, data=data, start_observations=data.observations[:100])
    t0 = time.perf_counter()
    _ = est.prepared
    cells = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    before, after = [], []
    for _ in range(repeats):
        pol = GreedyPolicy(rng.normal(size=sa.n_features), sa)
        t0 = time.perf_counter()
        a = est.policy(lambda o, pol=pol: pol(o))
        before.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        b = est.policy(pol)
        after.append(time.perf_counter() - t0)
        assert np.array_equal(a, b)
    return {"n": n, "basis": basis.n_features, "cells s": cells,
            "before s": float(np.median(before)), "after s": float(np.median(after))}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.averager", description=__doc__)
    p.add_argument("--sizes", default="1000,10000,100000")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--greedy-reuse", action="store_true", help="issue 19's before/after")
    args = p.parse_args(argv)
    start = time.time()
    if args.greedy_reuse:
        for n in (int(s) for s in args.sizes.split(",")):
            print(greedy_reuse(n, 8, args.repeats), flush=True)
        return 0
    rows = run([int(s) for s in args.sizes.split(",")], args.repeats)
    cols = ["data", "n", "prepare s", "evaluate s", "lu s", "|auto - lu|"]
    print("\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        cells = [r.get(c, "") for c in cols]
        print("| " + " | ".join(f"{c:.3g}" if isinstance(c, float) else str(c)
                                for c in cells) + " |")  # fmt: skip
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
