"""GridWorld runs: Fig. 1 (error vs expert samples), Fig. 4 (criteria vs iteration), Fig. 5.

A run function takes ``(params, seed)`` and returns long-form rows
``{figure, variant, x, run, seed, metric, value}``; it depends on nothing else.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from .. import exact
from ..envs.gridworld import GridWorldEnv
from ..features import StateAction, Tabular
from ..irl import (
    ApprenticeshipLearner,
    ApprenticeshipResult,
    ExactEstimator,
    LSPISolver,
    LSTDEstimator,
    MonteCarloEstimator,
)
from ..policies import TabularPolicy, UniformPolicy
from ..rollouts import simulate
from .configs import GridWorldExperiment, derive_seed

__all__ = ["grid_run", "grid_setup", "run_grid_variant"]


@lru_cache(maxsize=1)
def grid_setup() -> dict[str, Any]:
    """The model, the true reward and the expert (value iteration), computed once per process."""
    env = GridWorldEnv()
    p, term, r = env.transition_matrix(), env.terminal_states(), env.state_rewards()
    _, _, best = exact.value_iteration(p, r, 0.9, term)
    return {
        "env": env,
        "P": p,
        "terminal": term,
        "reward": r,
        "d0": env.start_distribution(),
        "expert": TabularPolicy(best, n_actions=4),
    }


def expert_data(cfg: GridWorldExperiment, base_seed: int, run: int, n_episodes: int):
    """The first ``n_episodes`` of run ``run``'s expert episodes (nested across x)."""
    g = grid_setup()
    rng = np.random.default_rng(derive_seed(base_seed, "grid-expert-data", run))
    data = simulate(
        g["env"], g["expert"], n_episodes=max(cfg.expert_trajectories), horizon=cfg.horizon, rng=rng
    )
    ends = np.flatnonzero(data.episode_starts)
    stop = ends[n_episodes] if n_episodes < len(ends) else len(data)
    return data[:stop]


def covering_data(cfg: GridWorldExperiment, rng: np.random.Generator):
    """Random walks from uniformly random non-goal cells with uniformly random actions."""
    g = grid_setup()
    starts = np.flatnonzero(~g["terminal"])
    return simulate(
        g["env"],
        UniformPolicy(4),
        n_episodes=cfg.mc_walks,
        horizon=cfg.mc_walk_length,
        rng=rng,
        start_observations=starts,
    )


def run_grid_variant(
    cfg: GridWorldExperiment, variant: str, n_episodes: int, run: int, base_seed: int, seed: int
) -> tuple[ApprenticeshipResult, int, np.ndarray]:
    """One apprenticeship run; returns the result, |D_E| and the infinite-horizon true mu's."""
    g = grid_setup()
    phi = Tabular(25)
    sa = StateAction(phi, 4)
    eye = np.eye(25)
    rng = np.random.default_rng(seed)
    d_e = expert_data(cfg, base_seed, run, n_episodes)
    truth = ExactEstimator(g["P"], g["terminal"], eye, cfg.gamma, g["d0"], horizon=cfg.horizon)
    if variant == "lstd":
        estimator = LSTDEstimator(
            phi,
            phi,
            sa,
            cfg.gamma,
            data=d_e,
            ridge=cfg.ridge,
            truncation_as_terminal=cfg.truncation_as_terminal,
        )
        solver_data = d_e
    elif variant == "mc":
        estimator = MonteCarloEstimator(g["env"], phi, cfg.gamma, cfg.mc_rollouts, cfg.horizon, rng)
        solver_data = covering_data(cfg, rng)
    else:
        raise ValueError(f"variant: expected 'lstd' or 'mc', got {variant!r}")
    solver = LSPISolver(
        solver_data,
        sa,
        cfg.gamma,
        ridge=cfg.ridge,
        eps=cfg.lspi_eps,
        max_iter=cfg.lspi_max_iter,
        truncation_as_terminal=cfg.truncation_as_terminal,
    )
    learner = ApprenticeshipLearner(
        estimator,
        solver,
        phi,
        method=cfg.method,
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        evaluator=truth,
        true_theta=g["reward"],
    ).fit(d_e, expert_policy=g["expert"])
    inf = ExactEstimator(g["P"], g["terminal"], eye, cfg.gamma, g["d0"])
    mu_inf = np.stack([inf.policy(r.policy) for r in learner.result_.records])
    mu_inf_e = inf.policy(g["expert"])
    return learner.result_, len(d_e), np.linalg.norm(mu_inf - mu_inf_e, axis=1)


def grid_run(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """Sweep task: one run of Fig. 1 / Fig. 5 (``kind="point"``) or Fig. 4 (``kind="fig4"``)."""
    cfg = GridWorldExperiment.from_dict(params["config"])
    variant, x, run = params["variant"], int(params["x"]), int(params["run"])
    res, n_trans, inf_err = run_grid_variant(cfg, variant, x, run, params["base_seed"], seed)

    def row(figure: str, metric: str, value: float, xx: float = x) -> dict[str, Any]:
        return {
            "figure": figure,
            "variant": variant,
            "x": xx,
            "run": run,
            "seed": seed,
            "metric": metric,
            "value": float(value),
        }

    if params.get("kind") == "fig4":
        out = []
        for r in res.records:
            out += [
                row("fig4", "true_error", r.true_error, r.iteration),
                row("fig4", "estimated_error", r.estimated_error, r.iteration),
                row("fig4", "t", r.t, r.iteration),
                row("fig4", "objective", res.true_value_expert - r.true_value, r.iteration),
            ]
        return out
    best, pick = res.best_by_true_error, res.best_by_estimate
    mus = np.stack([r.true_mu for r in res.records])
    lam = res.mixture().weights
    rows = [
        row("fig1", "expert_transitions", n_trans),
        row("fig1", "best_true_error", best.true_error),
        row("fig1", "best_iteration", best.iteration),
        row("fig1", "best_estimated_error", pick.true_error),
        row("fig1", "best_true_error_infinite", inf_err[best.iteration]),
        row("fig1", "mixture_true_error", np.linalg.norm(lam @ mus - res.true_mu_expert)),
        row("fig1", "n_iterations", len(res.records) - 1),
    ]
    if variant == "lstd":
        rows += [
            row("fig5", "true_error", best.true_error),
            row("fig5", "estimated_error", best.estimated_error),
            row("fig5", "t", res.final_t),
            row("fig5", "objective", res.true_value_expert - best.true_value),
        ]
    return rows
