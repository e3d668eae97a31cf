"""Which estimator and selection rule to use by default: measured on the pendulum and CartPole.

``python -m benchmarks.selection [--runs 20] [--cartpole-seeds 5] [--record FILE]``

- **Pendulum** (``lstdmu.experiments.pendulum``: the expert, the data and the
  evaluation of the reproduction; SPEC 3-4): per run, D_E = the expert's 100 steps and
  N in {500, 1000, 3000} random-walk transitions; the LSTD variant of the loop
  (projection, at most ``irl_max_iter`` = 2 policies after pi^(0), LSPI on D_E + N)
  with each estimator (``lstd``: state-action LSTD-mu, ridge 0.1; ``averager``: the
  kNN averager, k = 5). Every candidate is rolled out ``--test-episodes`` times from
  the start distribution; a pick **succeeds** when it balances 3000 steps in every
  test episode. Cells: the share of runs whose pick succeeds (the mixture: its
  expected share, ``sum_j lambda_j success_j``, one component per episode). ``oracle``:
  a run where some candidate succeeds (no rule can do better). ``bc``: behaviour
  cloning from D_E alone (independent of N and of the estimator).
- **CartPole-v1** (``examples/cartpole_apprenticeship.py``'s set-up): 10 episodes of
  the scripted expert, 300 random episodes, a 4^4 RBF grid, gamma 0.9, projection
  with at most 12 policies; the mean true return (at most 500) of each rule's pick
  over ``--cartpole-episodes`` episodes, mean over seeds.
- **Ridge** (``--ridge``): the expert's bias-feature expectation (truly ~10) by
  state-action LSTD-mu from D_E + N random transitions at several ridges, on-policy
  LSTD-mu on D_E, and the averager, means over the runs.
"""

from __future__ import annotations

import argparse
import time
import warnings
from typing import Any

import numpy as np

from lstdmu.data import concatenate
from lstdmu.experiments.configs import PendulumExperiment, derive_seed
from lstdmu.experiments.pendulum import pendulum_expert, pendulum_features, run_data
from lstdmu.interaction.rollouts import montecarlo_mu, rollout
from lstdmu.irl import (
    SELECTION_RULES,
    ApprenticeshipLearner,
    AveragerEstimator,
    LSPISolver,
    UnboundedEstimateWarning,
    make_estimator,
)
from lstdmu.irl.bc import BehaviourCloning
from lstdmu.policies import GreedyBank
from lstdmu.td.lstd import lstd_mu, lstd_mu_q

RULES = tuple(SELECTION_RULES)
ESTIMATOR_NAMES = ("lstd", "averager")
BASE_SEED = 0


def _learn(name: str, cfg: PendulumExperiment, data, d_e, starts, phi, sa) -> Any:
    est = make_estimator(
        name, phi=phi, psi_sa=sa, gamma=cfg.gamma, data=data, ridge=cfg.ridge,
        start_observations=starts,
    )  # fmt: skip
    solver = LSPISolver(
        data, sa, gamma=cfg.gamma, ridge=cfg.ridge, eps=cfg.lspi_eps, max_iter=cfg.lspi_max_iter
    )
    learner = ApprenticeshipLearner(
        est,
        solver,
        phi,
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        stop="absolute",
        select="estimate",
    )
    return learner.fit(d_e).result_


def pendulum(runs: int, sizes: list[int], test_episodes: int, irl_max_iter: int) -> dict[str, Any]:
    """Success share per (N, estimator, rule), the oracle and BC."""
    cfg = PendulumExperiment(suboptimal_samples=tuple(sizes), runs=runs, irl_max_iter=irl_max_iter)
    env, _, _ = pendulum_expert(cfg, BASE_SEED)
    phi, sa = pendulum_features()
    results: dict[tuple[int, str], list[Any]] = {}
    bc_success = []
    for run in range(runs):
        d_e, walks, starts = run_data(cfg, BASE_SEED, run)
        rng = np.random.default_rng(derive_seed(BASE_SEED, "selection-bc", run))
        bc = BehaviourCloning(phi).fit(d_e).policy_
        lengths = rollout(env, bc, n_rollouts=test_episodes, horizon=cfg.max_steps, seed=rng)
        bc_success.append(bool(np.all(lengths.lengths >= cfg.max_steps)))
        for n in sizes:
            data = concatenate([d_e, walks[:n]])
            for name in ESTIMATOR_NAMES:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UnboundedEstimateWarning)
                    results.setdefault((n, name), []).append(
                        _learn(name, cfg, data, d_e, starts, phi, sa)
                    )
    # every candidate of every run, rolled out together (pi^(0) is action 0: it falls)
    table: dict[str, Any] = {"bc": float(np.mean(bc_success)), "cells": {}, "oracle": {}}
    for (n, name), res_list in results.items():
        pols = [p for res in res_list for p in res.policies[1:]]
        g = np.repeat(np.arange(len(pols)), test_episodes)
        rng = np.random.default_rng(derive_seed(BASE_SEED, "selection-eval", n, name))
        lengths = rollout(
            env, GreedyBank(pols), n_rollouts=len(g), horizon=cfg.max_steps, rng=rng, groups=g
        ).lengths.reshape(len(pols), test_episodes)
        ok = np.all(lengths >= cfg.max_steps, axis=1)
        k = 0
        per_rule = {r: [] for r in RULES}
        oracle = []
        for res in res_list:
            success = np.concatenate([[False], ok[k : k + len(res.policies) - 1]])
            k += len(res.policies) - 1
            oracle.append(bool(success.any()))
            for r in RULES:
                if r == "mixture":
                    per_rule[r].append(float(res.mixture().weights @ success))
                else:
                    per_rule[r].append(float(success[res.picks[r]]))
        table["oracle"][(n, name)] = float(np.mean(oracle))
        for r in RULES:
            table["cells"][(n, name, r)] = float(np.mean(per_rule[r]))
    return table


def ridge_sweep(runs: int, sizes: list[int], ridges: list[float]) -> dict[str, Any]:
    """The expert's bias-feature expectation by each estimator (mean over runs)."""
    cfg = PendulumExperiment(suboptimal_samples=tuple(sizes), runs=runs)
    env, expert, _ = pendulum_expert(cfg, BASE_SEED)
    phi, sa = pendulum_features()
    truth = montecarlo_mu(env, expert, phi, gamma=cfg.gamma, n_rollouts=2000, horizon=200,
                          seed=np.random.default_rng(1)).mean[0]  # fmt: skip
    out: dict[Any, list[float]] = {}
    for run in range(runs):
        d_e, walks, starts = run_data(cfg, BASE_SEED, run)
        out.setdefault("on-policy LSTD-mu on D_E (ridge 0.1)", []).append(
            lstd_mu(d_e, phi, phi, gamma=cfg.gamma, ridge=0.1).at_start(starts)[0]
        )
        for n in sizes:
            data = concatenate([d_e, walks[:n]])
            for ridge in ridges:
                est = lstd_mu_q(data, expert, phi, sa, gamma=cfg.gamma, ridge=ridge)
                out.setdefault((n, ridge), []).append(est.at_start(starts)[0])
            avg = AveragerEstimator(phi, gamma=cfg.gamma, data=data, start_observations=starts)
            out.setdefault((n, "averager"), []).append(avg.policy(expert)[0])
    return {"truth": float(truth), "values": {k: float(np.mean(v)) for k, v in out.items()}}


# ---------------------------------------------------------------------- CartPole
def _cartpole_expert(obs: np.ndarray) -> np.ndarray:
    x, x_dot, theta, theta_dot = np.asarray(obs, dtype=np.float64).T
    return (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(np.int64)


def _returns(policy: Any, n_episodes: int, seed: int) -> np.ndarray:
    import gymnasium as gym

    import lstdmu

    envs = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 10)
    try:
        data = lstdmu.collect(envs, policy, n_episodes=n_episodes, seed=seed)
    finally:
        envs.close()
    return np.add.reduceat(data.rewards, np.flatnonzero(data.episode_starts))


def cartpole(seeds: int, episodes: int) -> dict[str, Any]:
    import gymnasium as gym

    import lstdmu
    from lstdmu.features import RBF, StateAction

    cells: dict[tuple[str, str], list[float]] = {}
    bc_returns, oracle = [], {e: [] for e in ESTIMATOR_NAMES}
    for seed in range(seeds):
        env = gym.make("CartPole-v1")
        expert_data = lstdmu.collect(env, _cartpole_expert, n_episodes=10, seed=seed)
        random_data = lstdmu.collect(env, "random", n_episodes=300, seed=seed + 1)
        data = lstdmu.concatenate([expert_data, random_data])
        phi = RBF.from_data(np.concatenate([data.observations, data.next_observations]), 4)
        sa = StateAction(phi, 2)
        bc = BehaviourCloning(phi).fit(expert_data).policy_
        bc_returns.append(float(_returns(bc, episodes, 1000 + seed).mean()))
        for name in ESTIMATOR_NAMES:
            est = make_estimator(name, phi=phi, psi_sa=sa, gamma=0.9, data=data)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UnboundedEstimateWarning)
                res = ApprenticeshipLearner(
                    est, LSPISolver(data, sa, gamma=0.9, eps=0.01, max_iter=30), phi,
                    eps=0.01, max_iter=12, stop="absolute", select="estimate",
                ).fit(expert_data).result_  # fmt: skip
            ret = np.array([_returns(p, episodes, 1000 + seed).mean() for p in res.policies])
            oracle[name].append(float(ret.max()))
            for r in RULES:
                value = float(res.mixture().weights @ ret) if r == "mixture" else ret[res.picks[r]]
                cells.setdefault((name, r), []).append(float(value))
            print(f"  cartpole seed {seed} {name}: returns {np.round(ret).tolist()} "
                  f"picks {res.picks}", flush=True)  # fmt: skip
    return {
        "cells": {k: (float(np.mean(v)), float(np.std(v))) for k, v in cells.items()},
        "bc": (float(np.mean(bc_returns)), float(np.std(bc_returns))),
        "oracle": {k: float(np.mean(v)) for k, v in oracle.items()},
        "raw": {f"{k[0]}/{k[1]}": v for k, v in cells.items()},
    }


# ----------------------------------------------------------------------- report
def report(pends, sweep, cart, args) -> str:
    lines = ["# Selection rules x estimators (generated by `python -m benchmarks.selection`)", ""]
    for max_iter, pend in pends.items():
        sizes = sorted({n for n, _ in pend["oracle"]})
        lines += [
            f"## Pendulum: share of {args.runs} runs whose pick balances 3000 steps "
            f"({args.test_episodes} test episodes each; at most {max_iter} policies after "
            "pi^(0))",
            "",
            "| N | estimator | " + " | ".join(RULES) + " | oracle |",
            "|---|---|" + "---:|" * (len(RULES) + 1),
        ]
        for n in sizes:
            for name in ESTIMATOR_NAMES:
                row = [f"{100 * pend['cells'][(n, name, r)]:.0f}%" for r in RULES]
                row.append(f"{100 * pend['oracle'][(n, name)]:.0f}%")
                lines.append(f"| {n} | {name} | " + " | ".join(row) + " |")
        lines += ["", f"Behaviour cloning from D_E alone: {100 * pend['bc']:.0f}% of runs.", ""]
    if cart is not None:
        lines += [
            f"## CartPole-v1: mean true return of the pick ({args.cartpole_episodes} episodes, "
            f"mean +- sd over {args.cartpole_seeds} seeds)",
            "",
            "| estimator | " + " | ".join(RULES) + " | oracle |",
            "|---|" + "---:|" * (len(RULES) + 1),
        ]
        for name in ESTIMATOR_NAMES:
            row = [f"{cart['cells'][(name, r)][0]:.0f} +- {cart['cells'][(name, r)][1]:.0f}"
                   for r in RULES]  # fmt: skip
            lines.append(f"| {name} | " + " | ".join(row) + f" | {cart['oracle'][name]:.0f} |")
        lines += ["", f"Behaviour cloning: {cart['bc'][0]:.0f} +- {cart['bc'][1]:.0f}.", ""]
    if sweep is not None:
        lines += [
            f"## The expert's bias-feature expectation (Monte Carlo truth {sweep['truth']:.2f}; "
            f"bound 10), mean over {args.runs} runs",
            "",
            "| data | estimator | value |",
            "|---|---|---:|",
        ]
        for key, v in sweep["values"].items():
            if isinstance(key, str):
                lines.append(f"| D_E | {key} | {v:.2f} |")
            else:
                n, what = key
                label = "averager (k = 5)" if what == "averager" else f"LSTD-mu, ridge {what:g}"
                lines.append(f"| D_E + {n} | {label} | {v:.2f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.selection", description=__doc__)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--sizes", default="500,1000,3000")
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--irl-max-iter", default="2,10", help="pendulum loop lengths (2: SPEC's)")
    p.add_argument("--cartpole-seeds", type=int, default=5)
    p.add_argument("--cartpole-episodes", type=int, default=30)
    p.add_argument("--only", default="pendulum,cartpole,ridge")
    p.add_argument("--ridges", default="0,0.01,0.1,1,10")
    p.add_argument("--record", default=None, help="also write the tables as Markdown here")
    args = p.parse_args(argv)
    only = set(args.only.split(","))
    sizes = [int(s) for s in args.sizes.split(",")]
    start = time.time()
    pends = {}
    if "pendulum" in only:
        for m in args.irl_max_iter.split(","):
            pends[int(m)] = pendulum(args.runs, sizes, args.test_episodes, int(m))
    sweep = None
    if "ridge" in only:
        sweep = ridge_sweep(args.runs, sizes, [float(r) for r in args.ridges.split(",")])
    cart = cartpole(args.cartpole_seeds, args.cartpole_episodes) if "cartpole" in only else None
    text = report(pends, sweep, cart, args) + f"\n({time.time() - start:.0f} s)\n"
    print(text)
    if args.record:
        with open(args.record, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
