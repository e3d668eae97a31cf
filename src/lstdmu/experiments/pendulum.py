"""The inverted-pendulum experiment: Fig. 2 and 3 (balancing steps vs sub-optimal
samples) and the claims C3 and C4.

Per run: one expert trajectory D_E of 100 steps and a file of random-action walks
from the start distribution (both fixed by the run index, shared by every variant
and every N); LSPI gets the first N walk transitions (with D_E in the LSTD
variant, D_E alone in ``lstd_expert_only``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..data import concatenate
from ..envs.pendulum import InvertedPendulumEnv
from ..errors import DataError
from ..features.bases import pendulum_features
from ..interaction.rollouts import montecarlo_mu, rollout, simulate
from ..irl import (
    ApprenticeshipLearner,
    ApprenticeshipResult,
    LSPISolver,
    LSTDEstimator,
    MonteCarloEstimator,
    run_apprenticeship_batch,
)
from ..policies.base import ConstantPolicy, GreedyBank, UniformPolicy
from ..td.lspi import lspi
from .base import IRL_STOP, LSPI_STOP, Claim, Experiment, register
from .configs import PendulumExperiment, derive_seed
from .report import (
    COLORS,
    LABELS,
    Summary,
    band,
    legend_outside,
    metric_table,
    parts_text,
    save_figure,
    verdict,
)
from .sweep import Task

__all__ = ["Pendulum", "pendulum_expert", "pendulum_features", "pendulum_run"]

PENDULUM_FN = "lstdmu.experiments.pendulum:pendulum_run"

VARIANTS = ("lstd", "mc", "lstd_expert_only")


def pendulum_expert(cfg: PendulumExperiment, base_seed: int):
    """The expert of ``cfg`` (computed once per process): LSPI on ``expert_episodes`` random
    episodes with the true reward; the first of ``expert_attempts`` seeds whose policy
    balances ``max_steps`` steps on ``expert_test_episodes`` test episodes.

    Returns ``(env, policy, seed attempt)``.
    """
    return _expert(
        cfg.noise,
        cfg.expert_gamma,
        cfg.expert_episodes,
        cfg.expert_ridge,
        cfg.expert_lspi_eps,
        cfg.expert_lspi_max_iter,
        cfg.expert_attempts,
        cfg.expert_test_episodes,
        int(base_seed),
        cfg.max_steps,
    )


@lru_cache(maxsize=4)
def _expert(
    noise: str,
    gamma: float,
    episodes: int,
    ridge: float,
    eps: float,
    max_iter: int,
    attempts: int,
    test_episodes: int,
    base_seed: int,
    max_steps: int,
):
    env = InvertedPendulumEnv(noise=noise)
    _, sa = pendulum_features()
    for attempt in range(attempts):
        rng = np.random.default_rng(derive_seed(base_seed, "pendulum-expert", attempt))
        data = simulate(env, UniformPolicy(3), n_episodes=episodes, horizon=max_steps, seed=rng)
        pol = lspi(
            data,
            env.state_rewards,
            sa,
            gamma=gamma,
            ridge=ridge,
            eps=eps,
            max_iter=max_iter,
            stop=LSPI_STOP,
        ).policy
        test = rollout(env, pol, n_rollouts=test_episodes, horizon=max_steps, seed=rng)
        if np.all(test.lengths >= max_steps):
            return env, pol, attempt
    raise DataError(
        f"pendulum expert: expected an LSPI policy that balances {max_steps} steps on "
        f"{test_episodes} test episodes, got none in {attempts} attempts"
    )


@lru_cache(maxsize=512)
def run_data(cfg: PendulumExperiment, base_seed: int, run: int):
    """D_E, the random walks and the start-state sample of run ``run``.

    Independent of the variant and of N, so computed once per process and run.
    """
    env, expert, _ = pendulum_expert(cfg, base_seed)
    rng = np.random.default_rng(derive_seed(base_seed, "pendulum-data", run))
    d_e = simulate(env, expert, n_episodes=1, horizon=cfg.expert_steps, seed=rng)
    n_max = max(cfg.suboptimal_samples)
    walks = simulate(
        env, UniformPolicy(3), n_episodes=max(1, n_max // 4), horizon=cfg.max_steps, seed=rng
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
                    seed=rng,
                ),
            ]
        )
    starts = env.reset_batch(cfg.n_start_states, rng)
    return d_e, walks, starts


def run_pendulum_variant(
    cfg: PendulumExperiment, variant: str, n_sub: int, run: int, base_seed: int, seed: int
) -> ApprenticeshipResult:
    """One run of one variant: LSPI on D_E + the first ``n_sub`` walk transitions (``lstd``),
    D_E alone (``lstd_expert_only``) or the walks alone with Monte Carlo (``mc``)."""
    if variant == "mc":
        return run_pendulum_mc_batch(cfg, n_sub, [run], base_seed, seed)[0]
    if variant not in VARIANTS:
        raise DataError(f"variant: expected one of {VARIANTS}, got {variant!r}")
    _, expert, _ = pendulum_expert(cfg, base_seed)
    phi, sa = pendulum_features()
    d_e, walks, starts = run_data(cfg, base_seed, run)
    data = concatenate([d_e, walks[:n_sub]]) if variant == "lstd" else d_e
    estimator = LSTDEstimator(
        phi, phi, sa, gamma=cfg.gamma, data=data, ridge=cfg.ridge, start_observations=starts
    )
    solver = LSPISolver(
        data,
        sa,
        gamma=cfg.gamma,
        ridge=cfg.ridge,
        eps=cfg.lspi_eps,
        max_iter=cfg.lspi_max_iter,
        stop=LSPI_STOP,
    )
    learner = ApprenticeshipLearner(
        estimator,
        solver,
        phi,
        method="projection",
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        stop=IRL_STOP,
    ).fit(d_e, expert_policy=expert)
    return learner.result_


def run_pendulum_mc_batch(
    cfg: PendulumExperiment, n_sub: int, runs: list[int], base_seed: int, seed: int
) -> list[ApprenticeshipResult]:
    """The MC variant for several runs in lockstep: at each iteration the new policies of
    every run are simulated together (one Monte-Carlo stream, seeded by ``seed``)."""
    phi, sa = pendulum_features()
    env, _, _ = pendulum_expert(cfg, base_seed)
    mc = MonteCarloEstimator(
        env,
        phi,
        gamma=cfg.gamma,
        n_rollouts=cfg.mc_rollouts,
        horizon=cfg.mc_horizon,
        seed=np.random.default_rng(seed),
        expert_source="trajectories",
    )
    mu_es, solvers = [], []
    for run in runs:
        d_e, walks, _ = run_data(cfg, base_seed, run)
        mu_es.append(mc.expert(d_e))
        solvers.append(
            LSPISolver(
                walks[:n_sub],
                sa,
                gamma=cfg.gamma,
                ridge=cfg.ridge,
                eps=cfg.lspi_eps,
                max_iter=cfg.lspi_max_iter,
                stop=LSPI_STOP,
            ).solve
        )
    return run_apprenticeship_batch(
        mu_es,
        mc.policies,
        solvers,
        phi,
        method="projection",
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        stop=IRL_STOP,
    )


def _bank_eval(
    cfg: PendulumExperiment, env, policies: list[Any], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """True mu(s0) (Monte Carlo) and balancing steps of many greedy policies, batched."""
    phi, _ = pendulum_features()
    bank = GreedyBank(policies)
    c = len(policies)
    g = np.repeat(np.arange(c), cfg.true_rollouts)
    sums = rollout(
        env,
        bank,
        n_rollouts=len(g),
        horizon=cfg.true_horizon,
        seed=rng,
        gamma=cfg.gamma,
        phi=phi,
        groups=g,
    ).feature_sums
    mus = sums.reshape(c, cfg.true_rollouts, -1).mean(axis=1)
    g = np.repeat(np.arange(c), cfg.test_episodes)
    lengths = rollout(
        env, bank, n_rollouts=len(g), horizon=cfg.max_steps, seed=rng, groups=g
    ).lengths
    return mus, lengths.reshape(c, cfg.test_episodes).mean(axis=1)


@lru_cache(maxsize=4)
def _shared_evaluations(config_json: str, base_seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """True mu of the expert and of pi^(0), and pi^(0)'s balancing steps (fixed seeds)."""
    cfg = PendulumExperiment.from_dict(json.loads(config_json))
    env, expert, _ = pendulum_expert(cfg, base_seed)
    phi, _ = pendulum_features()
    rng = np.random.default_rng(derive_seed(base_seed, "pendulum-shared-evaluations"))
    pi0 = ConstantPolicy(0)

    def mu(policy: Any) -> np.ndarray:
        return montecarlo_mu(
            env,
            policy,
            phi,
            gamma=cfg.gamma,
            n_rollouts=cfg.true_rollouts,
            horizon=cfg.true_horizon,
            seed=rng,
        ).mean

    steps0 = rollout(env, pi0, n_rollouts=cfg.test_episodes, horizon=cfg.max_steps, seed=rng)
    return mu(expert), mu(pi0), float(steps0.lengths.mean())


def run_seed(base_seed: int, variant: str, x: int, run: int) -> int:
    """The recorded seed of one run (independent of how runs are grouped into tasks)."""
    return derive_seed(base_seed, "pendulum", variant, x, run)


def pendulum_run(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """Sweep task: the runs ``params["runs"]`` at one N for one variant.

    Each run's loop uses its own seed (:func:`run_seed`); the policies of all the
    task's runs are then evaluated together in batched rollouts seeded by ``seed``.
    """
    cfg = PendulumExperiment.from_dict(params["config"])
    variant, x, base = params["variant"], int(params["x"]), int(params["base_seed"])
    runs = [int(r) for r in params["runs"]]
    env = pendulum_expert(cfg, base)[0]
    if variant == "mc":  # the task's runs in lockstep, their policies simulated together
        results = run_pendulum_mc_batch(cfg, x, runs, base, derive_seed(seed, "mc-estimates"))
    else:
        results = [
            run_pendulum_variant(cfg, variant, x, run, base, run_seed(base, variant, x, run))
            for run in runs
        ]
    # pi^(0) (action 0 everywhere) and the expert are the same in every run: evaluated once
    mu_e, mu_0, steps_0 = _shared_evaluations(json.dumps(params["config"], sort_keys=True), base)
    later = [p for res in results for p in res.policies[1:]]
    rng = np.random.default_rng(derive_seed(seed, "evaluation"))
    mus, steps = _bank_eval(cfg, env, later, rng) if later else (np.zeros((0, len(mu_e))), [])
    rows, k = [], 0
    for run, res in zip(runs, results, strict=True):
        n_more = len(res.policies) - 1
        true_err = [float(np.linalg.norm(mu_0 - mu_e))] + [
            float(np.linalg.norm(m - mu_e)) for m in mus[k : k + n_more]
        ]
        run_steps = [steps_0] + [float(v) for v in steps[k : k + n_more]]
        k += n_more
        by_true = int(np.argmin(true_err))
        metrics = {
            "balancing_steps": run_steps[by_true],
            "balancing_steps_by_estimate": run_steps[res.best_by_estimate.iteration],
            "balancing_steps_first": run_steps[1 if n_more else 0],
            "best_iteration": by_true,
            "lspi_transitions": {"lstd": x + cfg.expert_steps, "mc": x}.get(
                variant, cfg.expert_steps
            ),
            "test_episodes": cfg.test_episodes,
        }
        rs = run_seed(base, variant, x, run)
        for f in ["fig3"] + (["fig2"] if run == 0 else []):
            rows += [
                {
                    "figure": f,
                    "variant": variant,
                    "x": x,
                    "run": run,
                    "seed": rs,
                    "metric": m,
                    "value": float(v),
                }
                for m, v in metrics.items()
            ]
    return rows


# ----------------------------------------------------------------------------- figures
PICKS = {
    "balancing_steps": "lowest true error",
    "balancing_steps_by_estimate": "lowest estimated error",
    "balancing_steps_first": "first policy",
}


def _success_share(a: np.ndarray, cfg: PendulumExperiment) -> float:
    return float(np.mean(a >= cfg.success_steps))


def plot_fig23(s: Summary, out: Path, figure: str, cfg: PendulumExperiment) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1,
        2 if figure == "fig3" else 1,
        figsize=(17 if figure == "fig3" else 9, 4.2),
        squeeze=False,
        layout="constrained",
    )
    ax = axes[0, 0]
    for v in s.variants(figure):
        c = s.curve(figure, v, "balancing_steps", ci=figure == "fig3")
        if figure == "fig2":
            ax.plot(c[0], c[1], marker="o", ms=4, color=COLORS[v], label=LABELS[v])
        else:
            band(ax, c, COLORS[v], LABELS[v])
    ax.set_xlabel("sub-optimal transitions given to LSPI")
    ax.set_ylabel("balancing steps (policy with the lowest true error)")
    ax.set_ylim(-100, 3200)
    ax.grid(alpha=0.3)
    legend_outside(ax, fontsize=8)
    if figure == "fig3":
        ax2 = axes[0, 1]
        for v in s.variants(figure):
            for metric, style in (
                ("balancing_steps", "-"),
                ("balancing_steps_by_estimate", "--"),
                ("balancing_steps_first", ":"),
            ):
                xs = s.xs(figure, v, metric)
                share = [np.mean(s.get(figure, v, metric, x) >= cfg.success_steps) for x in xs]
                ax2.plot(
                    xs,
                    share,
                    style,
                    color=COLORS[v],
                    label=f"{LABELS[v]}: {PICKS[metric]}",
                )
        ax2.set_xlabel("sub-optimal transitions given to LSPI")
        ax2.set_ylabel(f"share of runs balancing {cfg.success_steps:g} steps")
        ax2.set_ylim(-0.05, 1.05)
        ax2.grid(alpha=0.3)
        legend_outside(ax2, fontsize=7)
        fig.suptitle(
            "Fig. 3 - pendulum: balancing steps vs sub-optimal samples "
            "(mean and 95% bootstrap CI; right: success share by policy choice)"
        )
    else:
        fig.suptitle("Fig. 2 - pendulum: balancing steps vs sub-optimal samples (one run per N)")
    return save_figure(fig, out, figure)


# ----------------------------------------------------------------------------- claims
def _claim_figure(s: Summary) -> str:
    """Fig. 3 (100 runs per N) when present, else Fig. 2 (one run per N)."""
    return "fig3" if s.xs("fig3", "mc", "balancing_steps") else "fig2"


def _succ(s: Summary, cfg: PendulumExperiment, fig: str, v: str, x: float) -> float:
    a = s.get(fig, v, "balancing_steps", x)
    return _success_share(a, cfg) if a.size else float("nan")


def claim_c3(s: Summary, cfg: PendulumExperiment) -> Claim | None:
    """C3: the LSTD variant with D_E alone fails; the MC variant succeeds from one trajectory."""
    fig = _claim_figure(s)
    nx = s.xs(fig, "mc", "balancing_steps")
    if not nx:
        return None
    eo = [
        _succ(s, cfg, fig, "lstd_expert_only", x)
        for x in s.xs(fig, "lstd_expert_only", "balancing_steps")
    ]
    eo_mean = float(np.nanmean(eo)) if eo else float("nan")
    mc_best = max(_succ(s, cfg, fig, "mc", x) for x in nx)
    parts = {
        f"D_E alone fails (<= {cfg.c3_fail_share:.0%} successes)": eo_mean <= cfg.c3_fail_share,
        f"MC succeeds from one trajectory (>= {cfg.c3_success_share:.0%} at some N)": mc_best
        >= cfg.c3_success_share,
    }
    return Claim(
        "C3",
        "pendulum: LSTD variant with D_E alone fails; MC variant succeeds from one expert "
        "trajectory",
        verdict(parts),
        f"success share ({cfg.success_steps:g} steps), LSTD with D_E only: {eo_mean:.0%} "
        f"(mean over N); MC variant: best over N {mc_best:.0%} (at N={nx[-1]:g}: "
        f"{_succ(s, cfg, fig, 'mc', nx[-1]):.0%}); {parts_text(parts)}",
        fig,
    )


def claim_c4(s: Summary, cfg: PendulumExperiment) -> Claim | None:
    """C4: all or nothing, and the share of successes grows with N."""
    fig = _claim_figure(s)
    if not s.xs(fig, "mc", "balancing_steps"):
        return None
    lx = s.xs(fig, "lstd", "balancing_steps")
    allv = np.concatenate([s.get(fig, v, "balancing_steps", x) for v in ("lstd", "mc") for x in lx])
    lo_mid, hi_mid = cfg.c4_margin, cfg.success_steps - cfg.c4_margin
    middle = float(np.mean((allv > lo_mid) & (allv < hi_mid))) if allv.size else np.nan
    low_n = float(cfg.c4_low_n)
    top = _succ(s, cfg, fig, "lstd", lx[-1])
    low = _succ(s, cfg, fig, "lstd", low_n) if low_n in lx else float("nan")
    almost = cfg.c4_almost_always
    parts = {
        f"no middle ground (at most {cfg.c4_middle_share:.0%} of runs between {lo_mid:g} "
        f"and {hi_mid:g} steps)": middle <= cfg.c4_middle_share,
        f"almost always with {lx[-1]:g} (>= {almost:.0%})": top >= almost,
        f"sometimes with {low_n:g} (between 0 and {almost:.0%})": 0 < low < almost,
    }
    return Claim(
        "C4",
        "all or nothing (about 3000 steps or an early fall); the share of successes grows "
        "with N: almost always with 3000, sometimes with 200",
        verdict(parts),
        f"runs with {lo_mid:g}-{hi_mid:g} steps (mean over the test episodes): {middle:.1%}; "
        f"LSTD success share at N={lx[-1]:g}: {top:.0%}, at N={low_n:g}: {low:.0%}; "
        f"{parts_text(parts)}",
        fig,
    )


# ----------------------------------------------------------------------------- experiment
@register
class Pendulum(Experiment):
    """Fig. 2 and 3 on the inverted pendulum (:class:`PendulumExperiment`)."""

    name = "pendulum"
    figures = ("fig2", "fig3")
    config_type = PendulumExperiment
    claims = (claim_c3, claim_c4)
    notes = {
        "fig2": "One run per N (run 0 of Fig. 3).",
        "fig3": "`balancing_steps` uses the policy with the lowest true error (Monte Carlo on "
        "the simulator, as the authors did). `balancing_steps_by_estimate` is what a user "
        "without a simulator gets. `balancing_steps_first` is pi^(1).",
    }

    def tasks(self, figures: Sequence[str], config: PendulumExperiment, seed: int) -> list[Task]:
        """Tasks of ``runs_per_task`` runs per (variant, N); Fig. 2 is run 0 of Fig. 3."""
        cfg = config.task_dict()
        n_runs = config.runs if "fig3" in figures else 1 if "fig2" in figures else 0
        size = max(1, int(config.runs_per_task))
        tasks = []
        for variant in VARIANTS:
            for x in config.suboptimal_samples:
                for lo in range(0, n_runs, size):
                    runs = list(range(lo, min(lo + size, n_runs)))
                    params = {
                        "config": cfg,
                        "variant": variant,
                        "x": x,
                        "runs": runs,
                        "base_seed": seed,
                    }
                    tasks.append(
                        Task(
                            f"pendulum/{variant}/x={x}/runs={runs[0]:03d}-{runs[-1]:03d}",
                            PENDULUM_FN,
                            params,
                            derive_seed(seed, "pendulum-task", variant, x, lo, len(runs)),
                        )
                    )
        return tasks

    def plot(self, figure: str, summary: Summary, out: Path, config: Any) -> list[Path]:
        return plot_fig23(summary, out, figure, config)

    def tables(self, summary: Summary, figures: Sequence[str], config: Any) -> list[str]:
        if "fig3" not in figures or not summary.variants("fig3"):
            return []
        lines = metric_table(summary, "fig3", "balancing_steps")
        top = max(summary.xs("fig3", summary.variants("fig3")[0], "balancing_steps"))
        lines += [
            f"### Which policy a run returns (Fig. 3, N = {top:g}): share of runs balancing "
            f"{config.success_steps:g} steps",
            "",
            "The paper's figures pick each run's policy by its true error, which needs a "
            "simulator. Without one, a user picks by the estimated error (or takes pi^(1)).",
            "",
            "| variant | " + " | ".join(PICKS.values()) + " |",
            "| --- |" + " --- |" * len(PICKS),
        ]
        for v in summary.variants("fig3"):
            cells = [f"{_success_share(summary.get('fig3', v, m, top), config):.0%}" for m in PICKS]
            lines.append(f"| {LABELS[v]} | " + " | ".join(cells) + " |")
        lines.append("")
        return lines
