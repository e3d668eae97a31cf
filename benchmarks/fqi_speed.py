"""FQI's numpy parts before and after (issue 19, stop 24), interleaved in one process.

    python -m benchmarks.fqi_speed [--task cartpole] [--seed 0] [--episodes 10] [--rounds 3]

On one batch of the quality benchmark (``benchmarks.quality.control``: the task's
scripted expert episodes + its random episodes, seeds as the benchmark derives them),
two timings, each *before* (the code paths this stop replaced, restored here by
monkeypatching) and *after* (as shipped), the sides in turn, ``--rounds`` times:

- *solve*: ``FQISolver.solve(None)`` (the recorded rewards, as the benchmark's
  ``reward:true:fqi``): before, every leaf refresh a weighted ``np.bincount`` over
  (sample, tree) and every leaf prediction a fancy-indexed gather of the F-ordered
  ``apply`` output; after, the sparse product and the tree-major ``np.take``;
- *evaluate*: its greedy :class:`~lstdmu.policies.nonparametric.TreeQPolicy` run by
  :func:`lstdmu.evaluate` for the task's evaluation episodes (10 environments at once):
  before, one walk per action that tests at each level which nodes are leaves; after,
  one walk for every action with leaves as their own children.

Medians of wall and CPU seconds, the load average, and whether both sides' policies
and evaluations are the same bit for bit.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import lstdmu
from lstdmu.experiments.configs import derive_seed
from lstdmu.irl import solvers as solvers_mod
from lstdmu.irl.solvers import FQISolver
from lstdmu.policies import nonparametric as np_mod


# ----------------------------------------------------------------------------- before
def _old_refresh(self, y):
    num = np.bincount(self.index, weights=self.w * np.repeat(y, self.n_trees),
                      minlength=self.n_nodes)  # fmt: skip
    self.values[self.leaf] = num[self.leaf] / self.den[self.leaf]


def _old_leaf_predict(self, i):
    return self.values[self.queries[i].T].mean(axis=1)  # the F-ordered (queries, trees)


def _old_tree_predict(self, x, trees):
    x = x.astype(np.float32).astype(np.float64)
    node = np.broadcast_to(self.roots[trees], (len(x), len(trees))).copy()
    rows = np.arange(len(x))[:, None]
    while True:
        inner = self.left[node] >= 0
        if not inner.any():
            break
        f = np.maximum(self.feature[node], 0)
        go_left = x[rows, f] <= self.threshold[node]
        node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)
    return self.value[node].mean(axis=1)


def _old_tree_q(self, batch):
    x = np.asarray(batch, dtype=np.float64).reshape(len(batch), -1)
    q = np.empty((len(x), self.n_actions))
    all_trees = np.arange(len(self.roots))
    for a in range(self.n_actions):
        if self.mode == "joint":
            onehot = np.zeros((len(x), self.n_actions))
            onehot[:, a] = 1.0
            q[:, a] = self._predict(np.hstack([x, onehot]), all_trees)
        else:
            q[:, a] = self._predict(x, np.flatnonzero(self.tree_action == a))
    return q


NEW = {
    (solvers_mod._Leaves, "refresh"): solvers_mod._Leaves.refresh,
    (solvers_mod._Leaves, "predict"): solvers_mod._Leaves.predict,
    (np_mod.TreeQPolicy, "_predict"): np_mod.TreeQPolicy._predict,
    (np_mod.TreeQPolicy, "_q"): np_mod.TreeQPolicy._q,
}
OLD = {
    (solvers_mod._Leaves, "refresh"): _old_refresh,
    (solvers_mod._Leaves, "predict"): _old_leaf_predict,
    (np_mod.TreeQPolicy, "_predict"): _old_tree_predict,
    (np_mod.TreeQPolicy, "_q"): _old_tree_q,
}


def use(old: bool) -> None:
    for (owner, name), fn in (OLD if old else NEW).items():
        setattr(owner, name, fn)


# ----------------------------------------------------------------------------- cases
def batch(task: str, seed: int, episodes: int):
    from benchmarks.quality import TASKS
    from benchmarks.quality.control import expert_policy, make_env, random_batch

    s = TASKS[task].settings
    env = make_env(s)
    experts = lstdmu.collect(env, expert_policy(s), n_episodes=episodes,
                             seed=derive_seed(seed, task, "expert"))  # fmt: skip
    data = lstdmu.concatenate([experts, random_batch(s, derive_seed(seed, task, "random"))])
    return s, data, int(env.action_space.n)


def main(argv: list[str] | None = None) -> None:
    from benchmarks.quality.control import episode_evaluator

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="cartpole", choices=["cartpole", "acrobot", "mountaincar"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    s, data, n_actions = batch(args.task, args.seed, args.episodes)
    ev = episode_evaluator(s, derive_seed(args.seed, args.task, "evaluation"))
    print(f"{args.task}: {len(data)} transitions, gamma {s.gamma}; load {os.getloadavg()[0]:.1f}",
          flush=True)  # fmt: skip
    times: dict[tuple[str, bool], list[tuple[float, float]]] = {}
    out: dict[bool, tuple] = {}
    try:
        for r in range(args.rounds):
            for old in (True, False) if r % 2 == 0 else (False, True):
                use(old)
                solver = FQISolver(data, n_actions, gamma=s.gamma, rng=args.seed)
                t0, c0 = time.perf_counter(), time.process_time()
                pol = solver.solve(None)
                times.setdefault(("solve", old), []).append(
                    (time.perf_counter() - t0, time.process_time() - c0))
                t0, c0 = time.perf_counter(), time.process_time()
                res = ev.fn(pol)
                times.setdefault(("evaluate", old), []).append(
                    (time.perf_counter() - t0, time.process_time() - c0))
                out[old] = (pol.value.copy(), res, solver.history_)
    finally:
        use(False)
    same = (np.array_equal(out[True][0], out[False][0]) and out[True][1] == out[False][1]
            and out[True][2] == out[False][2])  # fmt: skip
    for part in ("solve", "evaluate"):
        b = np.median(np.array(times[(part, True)]), axis=0)
        a = np.median(np.array(times[(part, False)]), axis=0)
        print(f"{part}: before {b[0]:.2f} s (CPU {b[1]:.2f}), after {a[0]:.2f} s "
              f"(CPU {a[1]:.2f}); after / before wall {a[0] / b[0]:.2f}, CPU {a[1] / b[1]:.2f}",
              flush=True)  # fmt: skip
    verdict = "bit for bit the same" if same else "DIFFERENT"
    print(f"policies, their evaluation and the solve's history {verdict}; "
          f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
