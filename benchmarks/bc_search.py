"""Behaviour cloning's search of ``C``: the former default against today's.

``python -m benchmarks.bc_search [--episodes 10] [--seed 0] [--configs legacy,default]``

CartPole-v1 as ``examples/cartpole_apprenticeship.py``: the scripted expert's episodes
(``--episodes``, 500 steps each) and 300 random episodes, a 4^4 Gaussian grid over the
data's range (257 features). Each configuration of :class:`lstdmu.irl.bc.BehaviourCloning`
is fitted on the expert's episodes and scored on 10 other expert episodes (another seed):
*held-out accuracy* is the share of their states where the clone takes the expert's action.

- *legacy*: the former default, 10 values of ``C`` log-spaced in ``[1e-4, 1e4]``, 5 folds,
  ``lbfgs`` up to 2000 iterations (``LogisticRegressionCV`` warm-starts along the path).
- *default*: today's defaults (see ``BehaviourCloning``): 6 values in ``[1e-2, 1e3]``,
  5 folds (3 from 20000 transitions on), ``lbfgs`` up to 1000 iterations.

*return* is the clone's mean return over 20 CartPole episodes (at most 500). One run per
configuration (a fit of several minutes is its own average); the machine
load is printed with them.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import lstdmu
from lstdmu.features import RBF
from lstdmu.irl.bc import BehaviourCloning

LEGACY = {"Cs": 10, "n_splits": 5, "c_range": (1e-4, 1e4), "max_iter": 2000, "large": None}
CONFIGS = {
    "legacy": LEGACY,
    "default": {},
    "wide": {"Cs": 7, "c_range": (1e-2, 1e4)},
    "a": {"Cs": 6, "c_range": (1e-2, 1e3), "large": None},
    "b": {"Cs": 5, "c_range": (1e-1, 1e3), "large": None},
    "legacy-3folds": {**LEGACY, "large": 2000},
}


def expert(obs: np.ndarray) -> np.ndarray:
    x, x_dot, theta, theta_dot = np.atleast_2d(np.asarray(obs, dtype=np.float64)).T
    return (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(np.int64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--configs", default="legacy,default")
    args = parser.parse_args()
    experts = lstdmu.collect("CartPole-v1", expert, n_episodes=args.episodes, seed=args.seed)
    held_out = lstdmu.collect("CartPole-v1", expert, n_episodes=10, seed=args.seed + 1000)
    randoms = lstdmu.collect("CartPole-v1", "random", n_episodes=300, seed=args.seed + 1)
    data = lstdmu.concatenate([experts, randoms])
    phi = RBF.from_data(np.concatenate([data.observations, data.next_observations]), 4)
    print(
        f"CartPole-v1: {len(experts)} expert transitions, {phi.n_features} features; "
        f"held out: {len(held_out)}; load {os.getloadavg()[0]:.1f}"
    )
    print(
        "| episodes | seed | configuration | fit s | C | held-out accuracy | return (20 ep.) "
        "| load |"
    )
    print("|---:|---:|---|---:|---:|---:|---:|---:|")
    for name in args.configs.split(","):
        start = time.perf_counter()
        bc = BehaviourCloning(phi, n_actions=2, **CONFIGS[name]).fit(experts)
        seconds = time.perf_counter() - start
        acc = float(np.mean(bc.policy_(held_out.observations) == held_out.actions))
        ret = lstdmu.evaluate(bc.policy_, "CartPole-v1", 20, seed=args.seed + 2000).mean
        print(
            f"| {args.episodes} | {args.seed} | {name} | {seconds:.1f} | {bc.C_:.3g} | "
            f"{100 * acc:.2f}% | {ret:.1f} | {os.getloadavg()[0]:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
