"""The GridWorld experiment: Fig. 1 (error vs expert samples), Fig. 4 (criteria vs
iteration), Fig. 5 (criteria vs expert samples), and the claims C1, C2 and C5.

A run function takes ``(params, seed)`` and returns long-form rows
``{figure, variant, x, run, seed, metric, value}``; it depends on nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.gridworld import GridWorldEnv
from ..features.maps import StateAction, Tabular
from ..interaction.rollouts import simulate
from ..irl import (
    ApprenticeshipLearner,
    ApprenticeshipResult,
    ExactEstimator,
    LSPISolver,
    LSTDEstimator,
    MonteCarloEstimator,
)
from ..policies.base import TabularPolicy, UniformPolicy
from ..td import exact
from .base import IRL_STOP, LSPI_STOP, Claim, Experiment, register
from .configs import GridWorldExperiment, derive_seed
from .report import COLORS, LABELS, Summary, band, metric_table, parts_text, save_figure, verdict
from .sweep import Task

__all__ = ["GridWorld", "grid_run", "grid_setup", "run_grid_variant"]

GRID_FN = "lstdmu.experiments.gridworld:grid_run"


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
        g["env"],
        g["expert"],
        n_episodes=max(cfg.expert_trajectories),
        horizon=cfg.horizon,
        seed=rng,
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
        seed=rng,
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
    truth = ExactEstimator(
        g["P"], g["terminal"], eye, gamma=cfg.gamma, start_distribution=g["d0"], horizon=cfg.horizon
    )
    if variant == "lstd":
        estimator = LSTDEstimator(
            phi,
            phi,
            sa,
            gamma=cfg.gamma,
            data=d_e,
            ridge=cfg.ridge,
            truncation_as_terminal=cfg.truncation_as_terminal,
        )
        solver_data = d_e
    elif variant == "mc":
        estimator = MonteCarloEstimator(
            g["env"],
            phi,
            gamma=cfg.gamma,
            n_rollouts=cfg.mc_rollouts,
            horizon=cfg.horizon,
            seed=rng,
        )
        solver_data = covering_data(cfg, rng)
    else:
        raise ValueError(f"variant: expected 'lstd' or 'mc', got {variant!r}")
    solver = LSPISolver(
        solver_data,
        sa,
        gamma=cfg.gamma,
        ridge=cfg.ridge,
        eps=cfg.lspi_eps,
        max_iter=cfg.lspi_max_iter,
        truncation_as_terminal=cfg.truncation_as_terminal,
        stop=LSPI_STOP,
    )
    learner = ApprenticeshipLearner(
        estimator,
        solver,
        phi,
        method=cfg.method,
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        stop=IRL_STOP,
        evaluator=truth,
        true_theta=g["reward"],
    ).fit(d_e, expert_policy=g["expert"])
    inf = ExactEstimator(g["P"], g["terminal"], eye, gamma=cfg.gamma, start_distribution=g["d0"])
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
    lam = res.mixture_weights()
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


# ----------------------------------------------------------------------------- figures
def _expert_x(s: Summary, variant: str) -> dict[float, float]:
    """Mean number of expert transitions at each number of expert trajectories."""
    return {
        x: float(s.get("fig1", variant, "expert_transitions", x).mean())
        for x in s.xs("fig1", variant, "expert_transitions")
    }


def plot_fig1(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [
        ("best_true_error", r"best $\|\mu^{\pi_j}(s_0)-\mu^{\pi_E}(s_0)\|_2$ (by true error)"),
        ("best_estimated_error", "true error of the policy picked by the estimate"),
        ("best_iteration", "iteration of the best policy"),
    ]
    for ax, (metric, title) in zip(axes, panels, strict=True):
        for v in s.variants("fig1"):
            c = s.curve("fig1", v, metric)
            tx = _expert_x(s, v)
            c[0] = [tx.get(x, x) for x in c[0]]
            band(ax, c, COLORS[v], LABELS[v])
        ax.set_xscale("log")
        ax.set_xlabel("expert transitions (mean over runs)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(
        "Fig. 1 - GridWorld: error vs number of expert samples (mean and 95% bootstrap CI)"
    )
    return save_figure(fig, out, "fig1")


CRITERIA = [
    ("true_error", r"true $\|\mu^{\pi_j}-\mu^{\pi_E}\|$"),
    ("estimated_error", r"estimated $\|\hat\mu^{\pi_j}-\hat\mu_E\|$"),
    ("t", r"halting criterion $t^{(j)}$"),
    ("objective", r"$V^{\pi_E}(s_0)-V^{\pi_j}(s_0)$"),
]


def plot_fig4(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for metric, label in CRITERIA:
        c = s.curve("fig4", "mc", metric, ci=False)
        ax.plot(c[0], c[1], marker="o", ms=3, label=label)
    ax.set_xlabel("iteration j")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Fig. 4 - criteria vs iteration, one run of the MC variant (GridWorld)")
    return save_figure(fig, out, "fig4")


def plot_fig5(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    tx = _expert_x(s, "lstd")
    for i, (metric, label) in enumerate(CRITERIA):
        c = s.curve("fig5", "lstd", metric)
        c[0] = [tx.get(x, x) for x in c[0]]
        band(ax, c, f"C{i}", label)
    ax.set_xscale("log")
    ax.set_xlabel("expert transitions (mean over runs)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(
        "Fig. 5 - criteria vs expert samples, LSTD variant (best policy; t at halt)", fontsize=10
    )
    return save_figure(fig, out, "fig5")


# ----------------------------------------------------------------------------- claims
def claim_c1(s: Summary, cfg: GridWorldExperiment) -> Claim | None:
    """C1: LSTD worse than MC with very few expert samples, both about the same at the end."""
    xs = s.xs("fig1", "lstd", "best_true_error")
    if not (xs and s.xs("fig1", "mc", "best_true_error")):
        return None
    lo, hi = xs[0], xs[-1]
    l_lo, m_lo = (
        s.mean("fig1", "lstd", "best_true_error", lo),
        s.mean("fig1", "mc", "best_true_error", lo),
    )
    l_hi, m_hi = (
        s.mean("fig1", "lstd", "best_true_error", hi),
        s.mean("fig1", "mc", "best_true_error", hi),
    )
    tol = cfg.c1_same_share * max(l_lo, m_lo)
    parts = {
        "LSTD worse with 1 trajectory": l_lo > m_lo,
        "about the same at the end": abs(l_hi - m_hi) <= tol,
        "LSTD lower at the end": l_hi < m_hi,
    }
    return Claim(
        "C1",
        "LSTD worse than MC with very few expert samples; both converge to about the "
        "same error, LSTD slightly lower",
        verdict(parts),
        f"mean best true error at {lo:g} trajectories: LSTD {l_lo:.3f}, MC {m_lo:.3f}; at "
        f"{hi:g}: LSTD {l_hi:.3f}, MC {m_hi:.3f} (about the same: within {tol:.3f}, "
        f"{cfg.c1_same_share:.0%} of the larger error at {lo:g}); {parts_text(parts)}",
        "fig1",
    )


def claim_c2(s: Summary, cfg: GridWorldExperiment) -> Claim | None:
    """C2: the LSTD variant's best policy comes at iteration 1, the MC variant's after ~10."""
    xs = s.xs("fig1", "lstd", "best_true_error")
    if not (xs and s.xs("fig1", "mc", "best_true_error")):
        return None
    it_l = np.concatenate([s.get("fig1", "lstd", "best_iteration", x) for x in xs])
    it_m = np.concatenate(
        [s.get("fig1", "mc", "best_iteration", x) for x in s.xs("fig1", "mc", "best_iteration")]
    )
    share1 = float(np.mean(it_l == 1))
    med_m = float(np.median(it_m))
    parts = {
        f"LSTD best at iteration 1 (>= {cfg.c2_first_share:.0%} of runs)": share1
        >= cfg.c2_first_share,
        f"MC best after about {cfg.c2_mc_median:g} (median >= {cfg.c2_mc_median:g})": med_m
        >= cfg.c2_mc_median,
    }
    return Claim(
        "C2",
        "LSTD variant's best policy at iteration 1, MC variant's after about 10 or more",
        verdict(parts),
        f"LSTD runs with best at iteration 1: {share1:.0%}; MC best iteration median "
        f"{med_m:g} (IQR {np.percentile(it_m, 25):g}-{np.percentile(it_m, 75):g}); "
        f"{parts_text(parts)}",
        "fig1",
    )


def claim_c5(s: Summary, cfg: GridWorldExperiment) -> Claim | None:
    """C5: the MC variant's estimated and true errors coincide; LSTD's estimate is blind."""
    if not (s.xs("fig4", "mc", "true_error") and s.xs("fig5", "lstd", "estimated_error")):
        return None
    it = s.xs("fig4", "mc", "true_error")
    gap = max(
        abs(s.mean("fig4", "mc", "true_error", x) - s.mean("fig4", "mc", "estimated_error", x))
        for x in it
    )
    x5 = s.xs("fig5", "lstd", "estimated_error")
    est = s.mean("fig5", "lstd", "estimated_error", x5[-1])
    tru = s.mean("fig5", "lstd", "true_error", x5[-1])
    tru0 = s.mean("fig5", "lstd", "true_error", x5[0])
    # coincide / near zero: within a share of the largest true error of the MC run
    scale = max(s.mean("fig4", "mc", "true_error", x) for x in it)
    tol = cfg.c5_share * scale
    parts = {
        "MC estimate = true error (within tol)": gap <= tol,
        "LSTD estimate near zero (within tol)": est <= tol,
        "LSTD true error small (below its value at the fewest samples)": tru < tru0,
    }
    return Claim(
        "C5",
        "MC variant's estimated and true errors coincide; LSTD variant's estimate is near "
        "zero (blind) although its true error is small",
        verdict(parts),
        f"MC: max |estimated - true| over iterations {gap:.3f}; LSTD at {x5[-1]:g} "
        f"trajectories: estimated {est:.4f}, true {tru:.3f} (at {x5[0]:g}: true {tru0:.3f}); "
        f"tol {tol:.3f} ({cfg.c5_share:.0%} of the MC run's largest true error); "
        f"{parts_text(parts)}",
        "fig4, fig5",
    )


# ----------------------------------------------------------------------------- experiment
@register
class GridWorld(Experiment):
    """Fig. 1, 4 and 5 on the 5x5 GridWorld (:class:`GridWorldExperiment`)."""

    name = "gridworld"
    figures = ("fig1", "fig4", "fig5")
    config_type = GridWorldExperiment
    claims = (claim_c1, claim_c2, claim_c5)
    notes = {
        "fig1": "Best policy by the true error (as in the paper). The middle panel is the "
        "choice a user without a simulator can make (lowest estimated error).",
        "fig4": "x = iteration; t is the criterion that produced policy j (none for pi^(0)).",
        "fig5": "Criteria of each run's best policy; t is the halting criterion at the end.",
    }

    def tasks(self, figures: Sequence[str], config: GridWorldExperiment, seed: int) -> list[Task]:
        """One task per (variant, x, run); Fig. 1 and 5 share the LSTD runs."""
        cfg = config.task_dict()
        tasks = []
        variants = (["lstd", "mc"] if "fig1" in figures else []) + (
            ["lstd"] if "fig5" in figures else []
        )
        for variant in dict.fromkeys(variants):
            for x in config.expert_trajectories:
                for run in range(config.runs):
                    tasks.append(
                        Task(
                            f"grid/{variant}/x={x}/run={run:03d}",
                            GRID_FN,
                            {
                                "config": cfg,
                                "variant": variant,
                                "x": x,
                                "run": run,
                                "base_seed": seed,
                            },
                            derive_seed(seed, "grid", variant, x, run),
                        )
                    )
        if "fig4" in figures:
            run, x = config.fig4_seed_run, max(config.expert_trajectories)
            params = {"config": cfg, "variant": "mc", "x": x, "run": run, "base_seed": seed}
            tasks.append(
                Task(
                    f"grid-fig4/mc/run={run:03d}",
                    GRID_FN,
                    params | {"kind": "fig4"},
                    derive_seed(seed, "grid-fig4", run),
                )
            )
        return tasks

    def plot(self, figure: str, summary: Summary, out: Path, config: Any) -> list[Path]:
        return {"fig1": plot_fig1, "fig4": plot_fig4, "fig5": plot_fig5}[figure](summary, out)

    def tables(self, summary: Summary, figures: Sequence[str], config: Any) -> list[str]:
        return metric_table(summary, "fig1", "best_true_error") if "fig1" in figures else []
