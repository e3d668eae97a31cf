"""The batch MDP solvers on CartPole-v1 with the TRUE reward: ``python -m benchmarks.solvers``.

Solver error alone (issue 21): per seed, 10 episodes of the scripted PD expert
(:func:`benchmarks.quality.control.cartpole_expert`) + the first ``--random``
transitions of random-action episodes; each solver re-solves CartPole's own reward
(``R(s) = 1`` at every state, the terminal state's once: SPEC 2) from that batch, and
its greedy policy is run for ``--episodes`` seeded episodes (the same seeds for all).
LSPI on ``rbf:4`` (a 4^4 Gaussian grid over the data's range) at gamma 0.9 is the
reference. Prints the mean return per seed, the mean, and the solve time (seconds,
median over seeds; the machine's load included).

``--solvers`` picks rows by name (default: all but the costly FQI with full ensembles
throughout); ``--seeds 2`` is the small size.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

import lstdmu
from lstdmu.experiments.configs import derive_seed
from lstdmu.features import RBF, StateAction
from lstdmu.irl import make_solver

from .quality.control import cartpole_expert

# name -> (solver, gamma, options)
ROWS: dict[str, tuple[str, float, dict[str, Any]]] = {
    "lspi rbf:4 g0.9": ("lspi", 0.9, {"ridge": 0.1, "eps": 0.01, "max_iter": 30}),
    "lspi rbf:4 g0.99": ("lspi", 0.99, {"ridge": 0.1, "eps": 0.01, "max_iter": 30}),
    "fqi joint g0.9": ("fqi", 0.9, {"model": "joint"}),
    "fqi per-action g0.9": ("fqi", 0.9, {"model": "per_action"}),
    "fqi joint 50 trees throughout g0.9": ("fqi", 0.9, {"model": "joint", "full_iter": 60}),
    "fqi joint g0.99": ("fqi", 0.99, {"model": "joint"}),
    "kernel k=validated g0.9": ("kernel", 0.9, {"k": [5, 10, 20, 50], "bandwidth": [None, 0.3]}),
    "kernel k=50 g0.9": ("kernel", 0.9, {"k": 50}),
}


def batch(seed: int, n_random: int) -> lstdmu.Transitions:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    experts = lstdmu.collect(env, cartpole_expert, n_episodes=10,
                             seed=derive_seed(seed, "solvers", "expert"))  # fmt: skip
    randoms = lstdmu.collect(env, "random", n_episodes=max(1, n_random // 15),
                             seed=derive_seed(seed, "solvers", "random"))  # fmt: skip
    while len(randoms) < n_random:  # random CartPole episodes last about 22 steps
        more_seed = derive_seed(seed, "solvers", "random", len(randoms))
        more = lstdmu.collect(env, "random", n_episodes=max(1, n_random // 15), seed=more_seed)
        randoms = lstdmu.concatenate([randoms, more])
    return lstdmu.concatenate([experts, randoms[:n_random]])


def true_reward(obs: np.ndarray) -> np.ndarray:
    return np.ones(len(np.atleast_2d(obs)))


def main(argv: list[str] | None = None) -> None:
    import gymnasium as gym
    from rich.console import Console
    from rich.table import Table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--random", type=int, default=5000)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--solvers", default=",".join(n for n in ROWS if "throughout" not in n))
    args = ap.parse_args(argv)
    names = [s.strip() for s in args.solvers.split(",") if s.strip()]
    unknown = [s for s in names if s not in ROWS]
    if unknown:
        ap.error(f"--solvers: expected names among {list(ROWS)}, got {unknown[0]!r}")
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 10)
    returns: dict[str, list[float]] = {n: [] for n in names}
    seconds: dict[str, list[float]] = {n: [] for n in names}
    notes: dict[str, str] = {n: "" for n in names}
    for seed in range(args.seeds):
        data = batch(seed, args.random)
        phi = RBF.from_data(np.concatenate([data.observations, data.next_observations]), 4)
        sa = StateAction(phi, 2)
        for name in names:
            kind, gamma, options = ROWS[name]
            if kind != "lspi":
                options = {**options, "rng": derive_seed(seed, "solvers", name)}
            solver = make_solver(kind, data, psi_sa=sa, gamma=gamma, **options)
            t = time.perf_counter()
            policy = solver.solve(true_reward)
            seconds[name].append(time.perf_counter() - t)
            ev = lstdmu.evaluate(policy, envs, args.episodes, derive_seed(seed, "evaluation"))
            returns[name].append(float(ev.mean))
            if kind == "kernel":
                notes[name] += f"k={solver.k_} bw={solver.bandwidth_:g}; "
            if kind == "fqi":
                notes[name] += f"{solver.n_iterations_} it; "
            print(f"seed {seed} {name}: {ev.mean:.1f} ({seconds[name][-1]:.1f} s)", flush=True)
    table = Table(title=f"CartPole-v1, true reward: 10 expert episodes + {args.random} random "
                        f"transitions, {args.episodes} evaluation episodes")  # fmt: skip
    for col in ("solver", "return per seed", "mean", "solve s (median)", "notes"):
        table.add_column(col)
    for name in names:
        r = returns[name]
        table.add_row(name, " / ".join(f"{v:.0f}" for v in r), f"{np.mean(r):.1f}",
                      f"{np.median(seconds[name]):.1f}", notes[name])  # fmt: skip
    Console().print(table)


if __name__ == "__main__":
    main()
