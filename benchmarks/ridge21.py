"""The pendulum's ridge on the Gymnasium tasks (issue 21): would ridge 0.003 do as a shared
default?

``python -m benchmarks.ridge21 [--seeds 5] [--tasks cartpole,mountaincar,acrobot]
[--episodes 5] [--ridges 0.1,0.003]``: on the quality benchmark's batches and evaluation
seeds (:mod:`benchmarks.quality.control`: its experts, random batches, features, discount
and loop), the default (``abbeel-ng``, the library's estimator and rule, built by
``from_problem`` with the task's loop settings) at each ridge; prints one line per
(task, seed, ridge) and the means with 95% t intervals over seeds. Results:
``benchmarks/PENDULUM21.md``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import replace

import numpy as np

import lstdmu
from lstdmu.features import StateAction
from lstdmu.irl import ALGORITHMS, BatchProblem

from .pendulum21 import t_interval
from .quality import TASKS
from .quality.control import features, seeded_batches


def run(task: str, seed: int, episodes: int, ridges: list[float]) -> dict[float, float]:
    s = TASKS[task].settings
    env, experts, randoms, n_actions, ev = seeded_batches(s, seed, task)
    starts = np.flatnonzero(experts.episode_starts)
    d_e = experts[: starts[episodes] if episodes < len(starts) else len(experts)]
    data = lstdmu.concatenate([d_e, randoms])
    phi = features(s, np.concatenate([data.observations, data.next_observations]), env)
    base = BatchProblem(expert=d_e, data=data, phi=phi, psi_sa=StateAction(phi, n_actions),
                        gamma=s.gamma, ridge=s.ridge, lspi_eps=s.lspi_eps,
                        lspi_max_iter=s.lspi_max_iter)  # fmt: skip
    out = {}
    for r in ridges:
        p = replace(base, ridge=r)
        learner = ALGORITHMS["abbeel-ng"].from_problem(
            p, eps=s.irl_eps, max_iter=s.irl_max_iter, stop="absolute"
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            policy = learner.fit(d_e).policy_
        out[r] = float(ev(policy)["return"])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.ridge21", description=__doc__)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--tasks", default="cartpole,mountaincar,acrobot")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--ridges", default="0.1,0.003")
    args = p.parse_args(argv)
    ridges = [float(r) for r in args.ridges.split(",")]
    for task in args.tasks.split(","):
        got: dict[float, list[float]] = {r: [] for r in ridges}
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            vals = run(task, seed, args.episodes, ridges)
            for r, v in vals.items():
                got[r].append(v)
            print(f"{task} seed {seed}: " + ", ".join(f"ridge {r:g} {v:.1f}"
                                                     for r, v in vals.items())
                  + f" ({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
        for r, v in got.items():
            m, lo, hi = t_interval(np.array(v))
            print(f"{task}, {args.episodes} expert episodes, ridge {r:g}: {m:.1f} [{lo:.1f}, "
                  f"{hi:.1f}] over {len(v)} seeds", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
