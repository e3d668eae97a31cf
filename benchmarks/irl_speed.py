"""``python -m benchmarks.irl_speed [--repeats N]``: SCIRL and CSI against Abbeel & Ng.

SCIRL's paper reports one SCIRL run about 100 times faster than projection
apprenticeship learning (70 iterations): SCIRL and CSI solve no MDP inside their
loop, only once at the end. Measured here on the same data, the inverted pendulum
(SPEC 3; gamma 0.9, ridge 0.1): D_E is one expert trajectory of 100 steps (the
expert: LSPI with the true reward on 300 random episodes), the batch for LSPI and
LSTD-mu is D_E plus 2000 transitions of random-action episodes. Timed, each a fit:

- Abbeel & Ng, LSTD variant: ``ApprenticeshipLearner`` with ``LSTDEstimator`` +
  ``LSPISolver`` (eps 0.01, at most 50 iterations), projection with ``eps=0`` so that
  it makes all ``--iterations`` (default 40) policies;
- SCIRL: LSTD-mu on D_E, the classifier (40 subgradient steps), one LSPI solve;
- CSI: logistic regression, ridge regression, one LSPI solve.

Medians of ``--repeats`` interleaved runs (after one warm-up each); the ratios are of
the medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from lstdmu import concatenate, lspi
from lstdmu.envs.pendulum import InvertedPendulumEnv
from lstdmu.features import pendulum_features
from lstdmu.interaction.rollouts import simulate
from lstdmu.irl import CSI, SCIRL, ApprenticeshipLearner, LSPISolver, LSTDEstimator
from lstdmu.policies import UniformPolicy

GAMMA, RIDGE = 0.9, 0.1


def pendulum_problem(seed: int = 0):
    """``(phi, psi_sa, expert data, batch)`` of the module docstring."""
    env = InvertedPendulumEnv()
    phi, sa = pendulum_features()
    rng = np.random.default_rng(seed)
    train = simulate(env, UniformPolicy(3), n_episodes=300, horizon=3000, seed=rng)
    expert = lspi(
        train, env.state_rewards, sa, gamma=GAMMA, ridge=RIDGE, eps=0.01, max_iter=50
    ).policy
    d_e = simulate(env, expert, n_episodes=1, horizon=100, seed=rng)
    random = simulate(env, UniformPolicy(3), n_episodes=400, horizon=3000, seed=rng)
    random = random[: min(2000, len(random))]
    return phi, sa, d_e, concatenate([d_e, random])


def fits(phi, sa, d_e, batch, iterations: int) -> dict:
    def solver() -> LSPISolver:
        return LSPISolver(batch, sa, gamma=GAMMA, ridge=RIDGE, eps=0.01, max_iter=50)

    def abbeel_ng():
        est = LSTDEstimator(phi, phi, sa, gamma=GAMMA, data=batch, ridge=RIDGE)
        return ApprenticeshipLearner(est, solver(), phi, eps=0.0, max_iter=iterations).fit(d_e)

    def scirl():
        return SCIRL(phi, psi_sa=sa, gamma=GAMMA, solver=solver(), missing_next="absorbing").fit(
            d_e
        )

    def csi():
        return CSI(phi, n_actions=3, gamma=GAMMA, solver=solver()).fit(d_e)

    return {"abbeel-ng": abbeel_ng, "scirl": scirl, "csi": csi}


def measure(repeats: int = 5, iterations: int = 40, seed: int = 0) -> dict[str, float]:
    """Median seconds per fit, interleaved runs after a warm-up."""
    phi, sa, d_e, batch = pendulum_problem(seed)
    fns = fits(phi, sa, d_e, batch, iterations)
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(int(repeats)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()} | {
        "n_expert": len(d_e),
        "n_batch": len(batch),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=40)
    args = ap.parse_args(argv)
    m = measure(args.repeats, args.iterations)
    print(
        f"pendulum: {m['n_expert']} expert transitions, {m['n_batch']} in the batch; "
        f"medians of {args.repeats} runs"
    )
    base = m["abbeel-ng"]
    print(f"{'algorithm':<36}{'median ms':>12}{'Abbeel & Ng / it':>20}")
    print(f"{f'Abbeel & Ng LSTD ({args.iterations} projections)':<36}{1e3 * base:>12.1f}{1:>20.1f}")
    for name in ("scirl", "csi"):
        print(f"{name.upper():<36}{1e3 * m[name]:>12.1f}{base / m[name]:>20.1f}")


if __name__ == "__main__":
    main()
