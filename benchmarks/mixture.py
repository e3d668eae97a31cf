"""The mixture step: numpy (Wolfe) against the cvxpy QP it replaced, and a fig1 task.

    python -m benchmarks.mixture [--before /path/to/other/src] [--rounds 3] [--tasks 6]

Two figures, both medians of runs interleaved in one invocation so that the machine's
load hits both sides alike:

- one mixture solve (the 41 policies x 25 features of a fig1 run that reached
  ``max_iter``): ``lstdmu.irl.mixture_weights`` against the simplex QP by cvxpy
  (Clarabel), in this process;
- a fig1 grid run (``lstdmu.experiments.gridworld:grid_run``, the tasks of the
  committed reproduction, both variants) by this tree and by ``--before`` (a ``src``
  folder of another checkout, e.g. the main branch's), each in a fresh subprocess per
  round; per task the median over rounds, and the sum over tasks; a worker's one-time
  imports (cvxpy before) are paid in a warm-up task and reported apart.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _tasks(n: int) -> list:
    from benchmarks.check_reproduction import REFERENCE, load_reference, reference_tasks

    _, meta = load_reference(REFERENCE)
    grid = [t for t in reference_tasks(meta) if t.key.startswith("grid/")]
    step = max(len(grid) // n, 1)
    return grid[::step][:n]


def child(n: int) -> dict:
    """Time ``n`` grid tasks in this process (after one warm-up task)."""
    from lstdmu.experiments.sweep.tasks import _resolve

    tasks = _tasks(n + 1)
    t0 = time.perf_counter()
    _resolve(tasks[0].fn)(tasks[0].params, tasks[0].seed)  # warm-up: the imports
    warm = time.perf_counter() - t0
    times = []
    for t in tasks[1:]:
        fn = _resolve(t.fn)
        t0 = time.perf_counter()
        fn(t.params, t.seed)
        times.append(time.perf_counter() - t0)
    import lstdmu

    return {"warmup_s": warm, "task_s": times, "src": str(Path(lstdmu.__file__).parents[1])}


def _run_child(src: str, n: int) -> dict:
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{ROOT}", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.mixture", "--child", str(n)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def solve_times(repeats: int) -> dict[str, float]:
    import cvxpy as cp

    from benchmarks._common import interleaved_medians
    from lstdmu.irl import mixture_weights

    rng = np.random.default_rng(0)
    mus = rng.uniform(0, 3, (41, 25))
    mu_e = rng.uniform(0, 3, 25)

    def qp():
        lam = cp.Variable(len(mus), nonneg=True)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(mus.T @ lam - mu_e)), [cp.sum(lam) == 1])
        prob.solve(solver=cp.CLARABEL)

    return interleaved_medians({"numpy": lambda: mixture_weights(mus, mu_e), "cvxpy": qp}, repeats)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=None, help="src folder of the checkout to compare")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tasks", type=int, default=6)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child)))
        return
    print(f"load: {os.getloadavg()}")
    s = solve_times(50)
    print(
        f"one mixture solve (41 x 25): numpy {s['numpy'] * 1e3:.2f} ms, "
        f"cvxpy QP {s['cvxpy'] * 1e3:.2f} ms, ratio {s['numpy'] / s['cvxpy']:.3f}"
    )
    if args.before is None:
        return
    sides = {"after": str(ROOT / "src"), "before": args.before}
    task: dict[str, list[list[float]]] = {k: [] for k in sides}
    warm: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(args.rounds):
        for name, src in sides.items():
            out = _run_child(src, args.tasks)
            task[name].append(out["task_s"])
            warm[name].append(out["warmup_s"])
    keys = [t.key for t in _tasks(args.tasks + 1)[1:]]
    med = {k: np.median(np.array(v), axis=0) for k, v in task.items()}  # per task
    for i, key in enumerate(keys):
        print(
            f"{key}: before {med['before'][i]:.3f} s, after {med['after'][i]:.3f} s, "
            f"ratio {med['after'][i] / med['before'][i]:.3f}"
        )
    total = {k: float(v.sum()) for k, v in med.items()}
    w = {k: float(np.median(v)) for k, v in warm.items()}
    print(
        f"all {len(keys)} tasks: before {total['before']:.3f} s, after {total['after']:.3f} s, "
        f"ratio {total['after'] / total['before']:.3f}; a worker's warm-up task (its imports): "
        f"before {w['before']:.3f} s, after {w['after']:.3f} s; load: {os.getloadavg()}"
    )


if __name__ == "__main__":
    main()
