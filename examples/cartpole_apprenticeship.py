"""Apprenticeship learning on CartPole-v1 from 10 recorded expert episodes (LSTD variant).

The expert is a scripted controller. Its 10 episodes are written to a Parquet file
and read back, as a user would receive them; the true reward (+1 per step) is
never shown to the learner. Besides them the learner has 300 episodes of random
actions, with which LSPI and state-action LSTD-mu evaluate other policies: no
simulator is used inside the loop (Klein, Geist & Pietquin 2011, with the library's
defaults: the kNN averager for every policy's feature expectation, and the policy kept
by the agreement rule). The simulator only evaluates the results at the end: mean true
return over 100 episodes of the learnt policy, behaviour cloning on the same features,
the expert and a random policy, all on the same 100 start states.

Run:  python examples/cartpole_apprenticeship.py [--seed 0] [--out out/cartpole] [--figure PATH]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import lstdmu
from lstdmu import io as lio
from lstdmu.features import RBF, StateAction
from lstdmu.irl import ApprenticeshipLearner, BatchProblem
from lstdmu.irl.bc import BehaviourCloning
from lstdmu.policies.serialize import load_policy, save_policy, save_reward

ENV_ID = "CartPole-v1"
GAMMA = 0.9  # horizon ~10 steps: enough to see a fall coming


def expert(obs: np.ndarray) -> np.ndarray:
    """Push towards where the pole is falling, with a little cart centring: 500 steps."""
    x, x_dot, theta, theta_dot = np.asarray(obs, dtype=np.float64).T
    return (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(np.int64)


def returns(policy, n_episodes: int, seed: int) -> np.ndarray:
    """True (undiscounted) return of each of ``n_episodes`` episodes (seeded start states)."""
    return lstdmu.evaluate(policy, ENV_ID, n_episodes=n_episodes, seed=seed).returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/cartpole"))
    parser.add_argument(
        "--figure", default="docs/cartpole_apprenticeship.png", help="PNG path; '' for none"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    env = gym.make(ENV_ID)

    # 1. The expert's transitions, recorded by "someone else" and handed over as a file.
    path = lio.save(
        lstdmu.collect(env, expert, n_episodes=10, seed=args.seed), args.out / "expert.parquet"
    )
    expert_data = lio.load(path, action_space=env.action_space, obs_shape=(4,))
    # 2. Non-expert transitions: random actions from the start distribution.
    random_data = lstdmu.collect(env, "random", n_episodes=300, seed=args.seed + 1)
    data = lstdmu.concatenate([expert_data, random_data])
    print(f"expert data: {expert_data}\nrandom data: {random_data}")

    # 3. Features: a 4^4 Gaussian grid over the range of the data (CartPole's velocity
    #    bounds are infinite), the same for the reward, LSTD-mu and LSPI.
    phi = RBF.from_data(np.concatenate([data.observations, data.next_observations]), 4)
    psi_sa = StateAction(phi, 2)
    problem = BatchProblem(
        expert=expert_data, data=data, phi=phi, psi_sa=psi_sa, gamma=GAMMA, lspi_eps=0.01,
        lspi_max_iter=30,
    )
    learner = ApprenticeshipLearner.from_problem(problem, eps=0.01, max_iter=12).fit(expert_data)
    result = learner.result_
    best = result.records[result.picks[result.selected]]
    print(
        f"apprenticeship: {len(result.records) - 1} policies after pi^(0), final t = "
        f"{result.final_t:.3f}; rule '{result.selected}' keeps iteration {best.iteration} "
        f"(every rule's pick: {result.picks})"
    )
    bc = BehaviourCloning(phi).fit(expert_data).policy_  # the baseline a user tries first

    # 4. Saved and reloaded: the learnt policy and reward are plain JSON + .npz files.
    save_reward(learner.reward_, args.out / "reward")
    policy = load_policy(save_policy(learner.policy_, args.out / "policy"))

    # 5. Evaluation with the simulator, 100 episodes each (the same seeds for every policy).
    evaluated = {
        "expert (scripted)": returns(expert, 100, seed=1000),
        f"learnt (iteration {best.iteration}, {result.selected} rule)": returns(
            policy, 100, seed=1000
        ),
        "learnt (iteration 1)": returns(result.records[1].policy, 100, seed=1000),
        "behaviour cloning": returns(bc, 100, seed=1000),
        "random actions": returns("random", 100, seed=1000),
    }
    mix = result.mixture()  # one component per episode: its expected return, exactly
    component = [returns(p, 100, seed=1000).mean() if w > 0 else 0.0 for p, w in
                 zip(mix.components, mix.weights, strict=True)]
    mixture_mean = float(np.dot(mix.weights, component))

    print(f"\ntrue return over 100 episodes (CartPole-v1, at most 500), gamma = {GAMMA}:")
    width = max(map(len, evaluated))
    for name, r in evaluated.items():
        print(f"  {name:<{width}}  {r.mean():6.1f} +- {r.std():5.1f}   (min {r.min():.0f})")
    print(f"  {'Abbeel & Ng mixture (expected)':<{width}}  {mixture_mean:6.1f}")
    print(f"({time.perf_counter() - start:.0f} s)")

    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4), width_ratios=[1.3, 1])
        names = [*evaluated, "Abbeel & Ng mixture (expected)"]
        means = [r.mean() for r in evaluated.values()] + [mixture_mean]
        stds = [r.std() for r in evaluated.values()] + [np.nan]  # the mixture: no spread shown
        y = np.arange(len(means))[::-1]
        ax.barh(y, means, xerr=stds, capsize=4, color=["C2", "C0", "C0", "C3", "C7", "C1"])
        ax.set_yticks(y, names, fontsize=8)
        for yi, m, sd in zip(y, means, stds, strict=True):
            ax.text(m + np.nan_to_num(sd) + 8, yi, f"{m:.0f}", va="center", fontsize=8)
        ax.set_xlim(0, 560)
        ax.set_xlabel("true return, mean +- sd over 100 episodes (at most 500)")
        ax.set_title("CartPole-v1: 10 expert episodes + 300 random ones")
        its = [r.iteration for r in result.records]
        bx.plot(its, [r.estimated_error for r in result.records], "o-")
        bx.axvline(best.iteration, color="grey", ls=":")
        bx.set_xlabel("iteration j")
        bx.set_ylabel("estimated ||mu_hat_j - mu_hat_E||")
        bx.set_title("the estimated error per iteration (no simulator)")
        fig.tight_layout()
        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=110)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
