"""Inverted-pendulum runs: Fig. 2 and 3 (balancing steps vs sub-optimal samples).

Per run: one expert trajectory D_E of 100 steps and a file of random-action walks
from the start distribution (both fixed by the run index, shared by every variant
and every N); LSPI gets the first N walk transitions (with D_E in the LSTD
variant, D_E alone in ``lstd_expert_only``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from ..data import concatenate
from ..envs.pendulum import InvertedPendulumEnv
from ..errors import DataError
from ..features import RBF, StateAction, grid
from ..irl import (
    ApprenticeshipLearner,
    ApprenticeshipResult,
    LSPISolver,
    LSTDEstimator,
    MonteCarloEstimator,
)
from ..lspi import lspi
from ..policies import UniformPolicy
from ..rollouts import montecarlo_mu, rollout, simulate
from .configs import PendulumExperiment, derive_seed

__all__ = ["pendulum_expert", "pendulum_features", "pendulum_run"]

VARIANTS = ("lstd", "mc", "lstd_expert_only")


def pendulum_features() -> tuple[RBF, StateAction]:
    """Lagoudakis & Parr's basis: [1, 9 Gaussians] per action (SPEC 3)."""
    phi = RBF(grid([-np.pi / 4, 0.0, np.pi / 4], [-1.0, 0.0, 1.0]), sigma=1.0)
    return phi, StateAction(phi, 3)


@lru_cache(maxsize=4)
def pendulum_expert(
    noise: str, gamma: float, episodes: int, ridge: float, base_seed: int, max_steps: int
):
    """LSPI on random episodes with the true reward; the first seed whose policy balances
    ``max_steps`` steps on 100 test episodes. Returns (env, policy, seed attempt)."""
    env = InvertedPendulumEnv(noise=noise)
    _, sa = pendulum_features()
    for attempt in range(20):
        rng = np.random.default_rng(derive_seed(base_seed, "pendulum-expert", attempt))
        data = simulate(env, UniformPolicy(3), n_episodes=episodes, horizon=max_steps, rng=rng)
        pol = lspi(
            data, env.state_rewards, sa, gamma=gamma, ridge=ridge, eps=0.01, max_iter=50
        ).policy
        test = rollout(env, pol, n_rollouts=100, horizon=max_steps, rng=rng)
        if np.all(test.lengths >= max_steps):
            return env, pol, attempt
    raise DataError("pendulum expert: no LSPI policy balanced 3000 steps in 20 attempts")


def run_data(cfg: PendulumExperiment, env, expert, base_seed: int, run: int):
    """D_E and the random walks of run ``run`` (independent of variant and N)."""
    rng = np.random.default_rng(derive_seed(base_seed, "pendulum-data", run))
    d_e = simulate(env, expert, n_episodes=1, horizon=cfg.expert_steps, rng=rng)
    n_max = max(cfg.suboptimal_samples)
    walks = simulate(
        env, UniformPolicy(3), n_episodes=max(1, n_max // 4), horizon=cfg.max_steps, rng=rng
    )
    while len(walks) < n_max:
        walks = concatenate(
            [
                walks,
                simulate(
                    env,
                    UniformPolicy(3),
                    n_episodes=max(1, n_max // 4),
                    horizon=cfg.max_steps,
                    rng=rng,
                ),
            ]
        )
    starts = env.reset_batch(cfg.n_start_states, rng)
    return d_e, walks, starts


def run_pendulum_variant(
    cfg: PendulumExperiment, variant: str, n_sub: int, run: int, base_seed: int, seed: int
) -> tuple[ApprenticeshipResult, Any, Any]:
    env, expert, _ = pendulum_expert(
        cfg.noise, cfg.expert_gamma, cfg.expert_episodes, cfg.expert_ridge, base_seed, cfg.max_steps
    )
    phi, sa = pendulum_features()
    d_e, walks, starts = run_data(cfg, env, expert, base_seed, run)
    sub = walks[:n_sub]
    rng = np.random.default_rng(seed)
    if variant == "lstd":
        data = concatenate([d_e, sub])
    elif variant == "lstd_expert_only":
        data = d_e
    elif variant == "mc":
        data = sub
    else:
        raise DataError(f"variant: expected one of {VARIANTS}, got {variant!r}")
    if variant == "mc":
        estimator = MonteCarloEstimator(
            env, phi, cfg.gamma, cfg.mc_rollouts, cfg.mc_horizon, rng, expert_source="trajectories"
        )
    else:
        estimator = LSTDEstimator(
            phi, phi, sa, cfg.gamma, data=data, ridge=cfg.ridge, start_observations=starts
        )
    solver = LSPISolver(
        data, sa, cfg.gamma, ridge=cfg.ridge, eps=cfg.lspi_eps, max_iter=cfg.lspi_max_iter
    )
    learner = ApprenticeshipLearner(
        estimator, solver, phi, method="projection", eps=cfg.irl_eps, max_iter=cfg.irl_max_iter
    ).fit(d_e, expert_policy=expert)
    return learner.result_, env, expert


def pendulum_run(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """Sweep task: one run at one N for one variant."""
    cfg = PendulumExperiment.from_dict(params["config"])
    variant, x, run = params["variant"], int(params["x"]), int(params["run"])
    res, env, expert = run_pendulum_variant(cfg, variant, x, run, params["base_seed"], seed)
    rng = np.random.default_rng(derive_seed(seed, "evaluation"))
    phi, _ = pendulum_features()
    policies = res.policies

    def true_mu(policy: Any) -> np.ndarray:
        return montecarlo_mu(
            env,
            policy,
            phi,
            gamma=cfg.gamma,
            n_rollouts=cfg.true_rollouts,
            horizon=cfg.true_horizon,
            seed=rng,
        ).mean

    mu_e = true_mu(expert)
    true_err = [float(np.linalg.norm(true_mu(p) - mu_e)) for p in policies]
    steps = [
        float(
            rollout(
                env, p, n_rollouts=cfg.test_episodes, horizon=cfg.max_steps, rng=rng
            ).lengths.mean()
        )
        for p in policies
    ]
    by_true = int(np.argmin(true_err))
    by_est = res.best_by_estimate.iteration
    first = 1 if len(policies) > 1 else 0
    metrics = {
        "balancing_steps": steps[by_true],
        "balancing_steps_by_estimate": steps[by_est],
        "balancing_steps_first": steps[first],
        "best_iteration": by_true,
        "lspi_transitions": {"lstd": x + cfg.expert_steps, "mc": x}.get(variant, cfg.expert_steps),
        "test_episodes": cfg.test_episodes,
    }
    figures = ["fig3"] + (["fig2"] if run == 0 else [])
    return [
        {
            "figure": f,
            "variant": variant,
            "x": x,
            "run": run,
            "seed": seed,
            "metric": m,
            "value": float(v),
        }
        for f in figures
        for m, v in metrics.items()
    ]
