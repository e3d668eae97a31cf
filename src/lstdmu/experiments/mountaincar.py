"""The mountain-car experiment of SCIRL (Klein et al. 2012) and CSI (Klein et al. 2013):
Fig. 6 (steps to the goal vs expert samples, per method) and a verdict per row of the
authors' published means.

Per run (all fixed by the run index, shared by every method and every number of
expert samples N):

- expert episodes of the expert that pushes in the direction of the velocity, from
  position U[-1.2, -0.9] and velocity U[-0.07, 0], to the goal; D_E is their first N
  transitions (the last one marked truncated: the sample budget cuts the episode);
- a batch of random-action episodes of a few steps from uniform start states, the data
  of every LSPI (and of the LSTD-mu estimates of Abbeel & Ng's loop);
- the evaluation start states, uniform outside the goal.

Methods (``variant``): SCIRL with LSTD-mu (``scirl``) and with Monte-Carlo mu
(``scirl_mc``), CSI (``csi``), classification, i.e. behaviour cloning with CSI's
classifier rule pi_C (``classification``), the batch LSTD variant of Abbeel & Ng with
the default selection rule (``abbeel_ng``), and the expert (``expert``). Each
is built by its ``from_problem`` on one :class:`~lstdmu.irl.BatchProblem`, so the
algorithms' own defaults apply. Metric ``steps``: steps to the goal, capped at
``max_steps``, averaged over the run's start states.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..data import Transitions, concatenate
from ..envs.mountaincar import HIGH, LOW, MountainCarEnv
from ..errors import DataError
from ..features.maps import RBF, StateAction
from ..interaction.rollouts import simulate
from ..irl import CSI, SCIRL, ApprenticeshipLearner, BatchProblem
from ..policies.base import ConstantPolicy, GreedyBank, GreedyPolicy, UniformPolicy
from .base import IRL_STOP, LSPI_STOP, Claim, Experiment, register
from .configs import ExperimentConfig, _report, derive_seed
from .report import Summary, bootstrap_ci, save_figure
from .sweep import Task

__all__ = [
    "PUBLISHED",
    "MountainCar",
    "MountainCarExperiment",
    "expert_policy",
    "mountaincar_features",
    "mountaincar_run",
    "row_verdict",
    "steps_to_goal",
]

MOUNTAINCAR_FN = "lstdmu.experiments.mountaincar:mountaincar_run"

VARIANTS = ("csi", "scirl", "scirl_mc", "classification", "abbeel_ng", "expert")
LABELS = {
    "csi": "CSI",
    "scirl": "SCIRL (LSTD-mu)",
    "scirl_mc": "SCIRL (MC mu)",
    "classification": "classification",
    "abbeel_ng": "Abbeel & Ng (LSTD)",
    "expert": "expert",
}
COLORS = {
    "csi": "tab:blue",
    "scirl": "tab:orange",
    "scirl_mc": "tab:green",
    "classification": "tab:red",
    "abbeel_ng": "tab:purple",
    "expert": "black",
}

#: The authors' mean steps to the goal (their result files; issue 10), by expert samples.
PUBLISHED: dict[int, dict[str, float]] = {
    10: {"csi": 157.8, "scirl": 231.7, "classification": 208.0, "expert": 53.8},
    100: {"csi": 64.5, "scirl": 58.8, "classification": 119.9, "expert": 52.4},
    1000: {"csi": 57.9, "scirl": 59.7, "classification": 115.9, "expert": 52.3},
}


@dataclass(frozen=True)
class MountainCarExperiment(ExperimentConfig):
    """Fig. 6: mountain car, the SCIRL / CSI papers' experiment (issue 10, "Experiments").

    Attributes
    ----------
    expert_samples : N, the first N expert transitions in D_E (the x axis)
    runs : independent runs per point
    gamma, ridge : discount and the ridge of every LSTD system
    rbf_per_dim : RBF centres per dimension of (position, velocity): a 7 x 7 grid over the
        state box, plus a constant (50 features, 150 per state-action)
    rbf_width : the Gaussians' sigma in each dimension, as a share of its range; > 0.
        0.1 is the authors' width (their scripts; also ``benchmarks/mountaincar_irl.py``);
        1/6 would be the grid spacing of 7 centres (``RBF.from_bounds``' default). At 20
        runs SCIRL (LSTD-mu) needs 0.1 to reach the authors' means at 100 and 1000
        expert samples
    expert_start_low, expert_start_high : box of the expert episodes' start states
        (position U[-1.2, -0.9], velocity U[-0.07, 0])
    expert_horizon : step cap of an expert episode (the expert reaches the goal well
        before; an episode that does not is kept, truncated)
    batch_episodes, batch_length : the random-action batch: this many episodes of at most
        this many steps, from start states uniform over the state box
    lspi_with_expert : False: LSPI (and Abbeel & Ng's LSTD-mu) on the random batch alone,
        as the authors; True: on D_E and the batch
    lspi_eps, lspi_max_iter : LSPI's threshold on the weight change and iteration cap
    irl_eps, irl_max_iter : Abbeel & Ng's threshold on t and iteration cap (the
        defaults of ``ApprenticeshipLearner.from_problem``)
    eval_starts : evaluation start states per run (each method from the same ones)
    eval_start_low, eval_start_high : their box: uniform outside the goal
    max_steps : steps to the goal are capped here (a run that never reaches counts this)
    runs_per_task : runs grouped in one sweep task, whose policies are evaluated in one
        batched simulation (each run keeps its own seeds; the grouping is part of the
        config)

    Report only:
    match_tolerance : a method "matched or beaten" the authors' mean when its mean steps
        are at most ``published * (1 + match_tolerance)``
    """

    expert_samples: tuple[int, ...] = (10, 30, 100, 300, 1000)
    runs: int = 100
    gamma: float = 0.9
    ridge: float = 0.1
    rbf_per_dim: int = 7
    rbf_width: float = 0.1
    expert_start_low: tuple[float, ...] = (-1.2, -0.07)
    expert_start_high: tuple[float, ...] = (-0.9, 0.0)
    expert_horizon: int = 1000
    batch_episodes: int = 1000
    batch_length: int = 5
    lspi_with_expert: bool = False
    lspi_eps: float = 0.01
    lspi_max_iter: int = 20
    irl_eps: float = 0.1
    irl_max_iter: int = 40
    eval_starts: int = 10
    eval_start_low: tuple[float, ...] = (-1.2, -0.07)
    eval_start_high: tuple[float, ...] = (0.5, 0.07)
    max_steps: int = 300
    runs_per_task: int = 10
    match_tolerance: float = _report(0.1)


# ----------------------------------------------------------------------------- the setting
_MEMO_LOCK = threading.Lock()


class MemoRBF(RBF):
    """An :class:`~lstdmu.features.RBF` that remembers its features of the last few large
    observation arrays (the same values, bit for bit).

    Abbeel & Ng's loop evaluates the reward ``theta . phi(s)`` on the same batch at each of
    its LSPI calls (40 per run), and the Gaussians of 5000 states cost more than LSPI's
    products. An entry is found by content (a copy of the input, compared exactly), so a
    changed array is never served stale, and callers get a copy of the features.
    """

    #: inputs with fewer rows are computed every time (cheaper than a look-up; the
    #: batched evaluation's steps stay below)
    min_rows = 2048
    #: entries kept (most recent first)
    size = 4

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        x = np.asarray(observations)
        if x.ndim != 2 or len(x) < self.min_rows:
            return super()._dense(x)
        with _MEMO_LOCK:  # a threaded worker (Dask) may share the basis
            memo = self.__dict__.setdefault("_memo", [])
            for i, (key, value) in enumerate(memo):
                if key.shape == x.shape and key.dtype == x.dtype and np.array_equal(key, x):
                    memo.insert(0, memo.pop(i))
                    return value.copy()
        value = super()._dense(x)
        with _MEMO_LOCK:
            memo.insert(0, (x.copy(), value))
            del memo[self.size :]
        return value.copy()


@lru_cache(maxsize=4)
def mountaincar_features(n_per_dim: int = 7, width: float = 1 / 6) -> tuple[RBF, StateAction]:
    """The RBF grid plus a constant over the state box, and its 3-action StateAction.

    ``n_per_dim`` centres per dimension, sigma = ``width * (HIGH - LOW)`` per dimension.
    Cached, so every run of a process shares one basis object (a GreedyBank needs it);
    a :class:`MemoRBF`, so the batch's features are computed once per run.
    """
    if not (n_per_dim >= 1 and width > 0):
        raise DataError(
            f"rbf_per_dim, rbf_width: expected >= 1 and > 0, got {n_per_dim}, {width}"
        )
    phi = MemoRBF.from_bounds(LOW, HIGH, int(n_per_dim), sigma=float(width) * (HIGH - LOW))
    return phi, StateAction(phi, 3)


def _features(cfg: MountainCarExperiment) -> tuple[RBF, StateAction]:
    return mountaincar_features(int(cfg.rbf_per_dim), float(cfg.rbf_width))


def expert_policy(observations: np.ndarray) -> np.ndarray:
    """The expert: push in the direction of the velocity (right when it is 0); ``(n, 2)``
    observations to ``(n,)`` actions."""
    return np.where(np.asarray(observations)[:, 1] < 0, 0, 2).astype(np.int64)


def _env(low: Sequence[float] | None, high: Sequence[float] | None) -> MountainCarEnv:
    return MountainCarEnv(start_low=low, start_high=high)


def expert_episodes(cfg: MountainCarExperiment, n: int, rng: np.random.Generator) -> Transitions:
    """Whole expert episodes from the expert's start box, episode by episode, until at
    least ``n`` transitions."""
    env = _env(cfg.expert_start_low, cfg.expert_start_high)
    parts, total = [], 0
    while total < n:
        # about 100 steps per episode: one batch usually suffices
        k = max(1, math.ceil((n - total) / 80))
        ep = simulate(env, expert_policy, n_episodes=k, horizon=cfg.expert_horizon, seed=rng)
        parts.append(ep)
        total += len(ep)
    return concatenate(parts) if len(parts) > 1 else parts[0]


def first_transitions(episodes: Transitions, n: int) -> Transitions:
    """The first ``n`` transitions; the last is marked truncated when it cuts an episode."""
    if not 1 <= n <= len(episodes):
        raise DataError(f"expert samples: expected 1 to {len(episodes)}, got {n}")
    d = episodes[:n]
    if not d.terminations[-1] and not d.truncations[-1]:
        trunc = d.truncations.copy()
        trunc[-1] = True
        d = d.replace(truncations=trunc)
    return d


@lru_cache(maxsize=128)
def run_data(cfg: MountainCarExperiment, base_seed: int, run: int):
    """The expert episodes, the random batch and the evaluation start states of run ``run``.

    Independent of N and of the method (each from its own derived seed), so computed once
    per process and run.
    """
    n_max = max(cfg.expert_samples)
    episodes = expert_episodes(
        cfg, n_max, np.random.default_rng(derive_seed(base_seed, "mountaincar-expert", run))
    )
    batch = simulate(
        _env(LOW, HIGH),
        UniformPolicy(3),
        n_episodes=cfg.batch_episodes,
        horizon=cfg.batch_length,
        seed=np.random.default_rng(derive_seed(base_seed, "mountaincar-batch", run)),
    )
    starts = _env(cfg.eval_start_low, cfg.eval_start_high).reset_batch(
        cfg.eval_starts, np.random.default_rng(derive_seed(base_seed, "mountaincar-starts", run))
    )
    return episodes, batch, starts


# ----------------------------------------------------------------------------- evaluation
def steps_to_goal(
    policies: Sequence[Any], starts: np.ndarray, *, max_steps: int, env: Any = None
) -> np.ndarray:
    """Steps to the goal of every policy from every start state, capped at ``max_steps``.

    ``policies``: ``m`` policies (``obs (n, 2) -> (n,)`` actions); ``starts``: ``(m, k, 2)``
    (policy ``i`` from ``starts[i]``) or ``(k, 2)`` (the same for all). All ``m * k``
    episodes run in lock-step on the batched simulator; the greedy policies that share
    one basis act through one :class:`~lstdmu.policies.GreedyBank` (one feature
    evaluation per step for all of them). Returns an int array ``(m, k)``; an episode
    that has not reached the goal after ``max_steps`` steps counts ``max_steps``.
    """
    env = MountainCarEnv() if env is None else env
    m = len(policies)
    s = np.asarray(starts, dtype=np.float64)
    if s.ndim == 2:
        s = np.broadcast_to(s, (m, *s.shape))
    if s.ndim != 3 or s.shape[0] != m or s.shape[2] != 2:
        raise DataError(f"starts: expected shape ({m}, k, 2) or (k, 2), got {np.shape(starts)}")
    k = s.shape[1]
    greedy = [i for i, p in enumerate(policies) if isinstance(p, GreedyPolicy)]
    if greedy and any(policies[i].psi_sa is not policies[greedy[0]].psi_sa for i in greedy):
        greedy = []  # different bases: each policy acts on its own
    bank = GreedyBank([policies[i] for i in greedy]) if greedy else None
    comp = np.full(m, -1)
    comp[greedy] = np.arange(len(greedy))
    obs = s.reshape(m * k, 2).copy()
    owner = np.repeat(np.arange(m), k)
    steps = np.full(m * k, int(max_steps), dtype=np.int64)
    live = np.arange(m * k)  # sorted by policy, so each policy's rows are contiguous
    for t in range(int(max_steps)):
        if live.size == 0:
            break
        o, who = obs[live], owner[live]
        a = np.empty(live.size, dtype=np.int64)
        in_bank = comp[who] >= 0
        if in_bank.any():
            a[in_bank] = bank.act_on_features(bank.psi_sa.base(o[in_bank]), comp[who[in_bank]])
        if not in_bank.all():
            rest = np.flatnonzero(~in_bank)
            cuts = np.flatnonzero(np.diff(who[rest])) + 1
            for rows in np.split(rest, cuts):
                a[rows] = np.asarray(policies[who[rows[0]]](o[rows]), dtype=np.int64)
        nxt, _, term = env.step_batch(o, a)
        obs[live] = nxt
        steps[live[term]] = t + 1
        live = live[~term]
    return steps.reshape(m, k)


# ----------------------------------------------------------------------------- the runs
def run_seed(base_seed: int, run: int) -> int:
    """The recorded seed of run ``run`` (its data derive from it; the same for every N)."""
    return derive_seed(base_seed, "mountaincar", run)


def fit_methods(
    cfg: MountainCarExperiment, d_e: Transitions, batch: Transitions
) -> tuple[dict[str, Any], dict[str, dict[str, float]]]:
    """Every method's policy on one run's data, and each method's extra metrics.

    With a single action in D_E no classifier can be trained: CSI and classification
    then act with that action everywhere (what any classifier trained on one class
    predicts), recorded as the metric ``single_action`` = 1.
    """
    phi, sa = _features(cfg)
    data = concatenate([d_e, batch]) if cfg.lspi_with_expert else batch
    problem = BatchProblem(
        expert=d_e,
        data=data,
        phi=phi,
        psi_sa=sa,
        gamma=cfg.gamma,
        ridge=cfg.ridge,
        lspi_eps=cfg.lspi_eps,
        lspi_max_iter=cfg.lspi_max_iter,
        lspi_stop=LSPI_STOP,
    )
    policies: dict[str, Any] = {}
    extra: dict[str, dict[str, float]] = {v: {} for v in VARIANTS}
    for v, options in (("scirl", {}), ("scirl_mc", {"mu": "montecarlo"})):
        est = SCIRL.from_problem(problem, **options).fit(d_e)
        policies[v] = est.policy_
        extra[v]["training_error"] = est.training_error_
    seen = np.unique(d_e.actions)
    if seen.size >= 2:
        csi = CSI.from_problem(problem).fit(d_e)
        policies["csi"], policies["classification"] = csi.policy_, csi.classifier_policy_
    else:
        policies["csi"] = policies["classification"] = ConstantPolicy(int(seen[0]), 3)
    for v in ("csi", "classification"):
        extra[v]["single_action"] = float(seen.size < 2)
    learner = ApprenticeshipLearner.from_problem(  # the LSTD variant, the default rule
        problem,
        eps=cfg.irl_eps,
        max_iter=cfg.irl_max_iter,
        stop=IRL_STOP,
        estimator="lstd",
        record_picks=False,
    ).fit(d_e)
    policies["abbeel_ng"] = learner.policy_
    extra["abbeel_ng"]["best_iteration"] = learner.result_.picks[learner.result_.selected]
    extra["abbeel_ng"]["iterations"] = len(learner.result_.records) - 1
    policies["expert"] = expert_policy
    return policies, extra


def mountaincar_run(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """Sweep task: the runs ``params["runs"]`` at one N (``params["x"]``), every method.

    Each run's data derive from its own seed (:func:`run_seed`, :func:`run_data`); the
    policies of all the task's runs are then evaluated together in one batched
    simulation (deterministic: ``seed`` is not needed).
    """
    cfg = MountainCarExperiment.from_dict(params["config"])
    x, base = int(params["x"]), int(params["base_seed"])
    runs = [int(r) for r in params["runs"]]
    fitted, starts = [], []
    for run in runs:
        episodes, batch, run_starts = run_data(cfg, base, run)
        fitted.append(fit_methods(cfg, first_transitions(episodes, x), batch))
        starts.append(run_starts)
    policies = [pol[v] for pol, _ in fitted for v in VARIANTS]
    all_starts = np.repeat(np.stack(starts), len(VARIANTS), axis=0)
    steps = steps_to_goal(policies, all_starts, max_steps=cfg.max_steps)
    steps = steps.reshape(len(runs), len(VARIANTS), -1)
    rows = []
    for i, (run, (_, extra)) in enumerate(zip(runs, fitted, strict=True)):
        rs = run_seed(base, run)
        for j, v in enumerate(VARIANTS):
            metrics = {
                "steps": steps[i, j].mean(),
                "reached": np.mean(steps[i, j] < cfg.max_steps),
                **extra[v],
            }
            rows += [
                {
                    "figure": "fig6",
                    "variant": v,
                    "x": x,
                    "run": run,
                    "seed": rs,
                    "metric": m,
                    "value": float(val),
                }
                for m, val in metrics.items()
            ]
    return rows


# ----------------------------------------------------------------------------- verdicts
def row_verdict(
    measured: Mapping[str, float], published: Mapping[str, float], tolerance: float
) -> tuple[str, dict[str, str]]:
    """The verdict on one row of the authors' table, and one per method.

    A method matched or beat the authors when its mean steps are at most
    ``published * (1 + tolerance)`` (fewer steps is better); otherwise it is short by
    ``measured - published`` steps. The row is "matched or beaten" when every published
    method is, else "short by ..." naming each method that is not. A method without a
    measured value (NaN or absent) is "not measured".
    """
    per: dict[str, str] = {}
    short = []
    for v, pub in published.items():
        got = float(measured.get(v, float("nan")))
        if not math.isfinite(got):
            per[v] = "not measured"
            short.append(f"{LABELS.get(v, v)} (not measured)")
        elif got <= pub * (1 + tolerance):
            per[v] = "matched or beaten"
        else:
            per[v] = f"short by {got - pub:.1f}"
            short.append(f"{got - pub:.1f} steps ({LABELS.get(v, v)})")
    return ("matched or beaten" if not short else "short by " + ", ".join(short)), per


def _measured(s: Summary, x: float) -> dict[str, float]:
    return {v: s.mean("fig6", v, "steps", x) for v in VARIANTS}


def claim_row(n: int):
    """The claim function of the authors' row with ``n`` expert samples."""

    def claim(s: Summary, cfg: MountainCarExperiment) -> Claim | None:
        if float(n) not in s.xs("fig6", "csi", "steps"):
            return None
        pub = PUBLISHED[n]
        got = _measured(s, n)
        verdict, _ = row_verdict(got, pub, cfg.match_tolerance)
        numbers = "; ".join(
            f"{LABELS[v]} {got[v]:.1f} (published {p:.1f})" for v, p in pub.items()
        )
        return Claim(
            f"M{n}",
            f"mountain car, {n} expert samples: mean steps to the goal at most the authors' "
            f"(CSI, SCIRL with LSTD-mu, classification, expert), within "
            f"{cfg.match_tolerance:.0%}",
            verdict,
            f"{numbers}; {len(s.get('fig6', 'csi', 'steps', n))} runs",
            "fig6",
        )

    claim.__name__ = claim.__qualname__ = f"claim_m{n}"
    claim.__doc__ = f"M{n}: the authors' row with {n} expert samples, matched or beaten."
    return claim


claim_m10, claim_m100, claim_m1000 = (claim_row(n) for n in sorted(PUBLISHED))


# ----------------------------------------------------------------------------- figure
def plot_fig6(s: Summary, out: Path, cfg: MountainCarExperiment) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for v in VARIANTS:
        x, mean, _, lo, hi = s.curve("fig6", v, "steps", ci=True)
        if not len(x):
            continue
        ax.plot(x, mean, marker="o", ms=4, color=COLORS[v], label=LABELS[v])
        ax.fill_between(x, lo, hi, color=COLORS[v], alpha=0.2, lw=0)
        pub = [(n, row[v]) for n, row in sorted(PUBLISHED.items()) if v in row]
        if pub:
            px, py = zip(*pub, strict=True)
            ax.plot(px, py, ls="none", marker="x", ms=8, mew=2, color=COLORS[v])
    ax.plot([], [], ls="none", marker="x", ms=8, mew=2, color="grey", label="published mean")
    ax.axhline(cfg.max_steps, color="grey", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("expert samples (transitions in D_E)")
    ax.set_ylabel(f"steps to the goal (cap {cfg.max_steps}), mean over runs")
    ax.set_ylim(0, cfg.max_steps * 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(
        "Fig. 6 - mountain car: steps to the goal vs expert samples\n"
        "(mean over runs, 95% bootstrap CI band; x: the authors' published means)",
        fontsize=10,
    )
    return save_figure(fig, out, "fig6")


def _cell(a: np.ndarray) -> str:
    if not a.size:
        return ""
    lo, hi = bootstrap_ci(a) if a.size > 2 and np.ptp(a) > 0 else (a.mean(), a.mean())
    return f"{a.mean():.1f} [{lo:.1f}, {hi:.1f}]"


def fig6_table(s: Summary, cfg: MountainCarExperiment) -> list[str]:
    """Markdown: mean steps [95% CI] per expert-sample row and method, the authors' mean
    in parentheses, and the row's verdict."""
    xs = s.xs("fig6", "csi", "steps")
    if not xs:
        return []
    lines = [
        "### fig6: mean steps to the goal [95% CI] vs the authors' published means",
        "",
        f"Published in parentheses; a method matched or beat it when its mean is at most "
        f"the published mean + {cfg.match_tolerance:.0%}. Runs per point: "
        f"{len(s.get('fig6', 'csi', 'steps', xs[0]))}.",
        "",
        "| expert samples | " + " | ".join(LABELS[v] for v in VARIANTS) + " | verdict |",
        "| --- |" + " --- |" * (len(VARIANTS) + 1),
    ]
    for x in xs:
        pub = PUBLISHED.get(int(x), {})
        verdict, per = row_verdict(_measured(s, x), pub, cfg.match_tolerance) if pub else ("", {})
        cells = []
        for v in VARIANTS:
            c = _cell(s.get("fig6", v, "steps", x))
            if v in pub:
                c += f" ({pub[v]:.1f}: {per[v]})"
            cells.append(c)
        lines.append(f"| {x:g} | " + " | ".join(cells) + f" | {verdict} |")
    lines.append("")
    return lines


# ----------------------------------------------------------------------------- experiment
@register
class MountainCar(Experiment):
    """Fig. 6 on mountain car (:class:`MountainCarExperiment`)."""

    name = "mountaincar"
    figures = ("fig6",)
    config_type = MountainCarExperiment
    claims = (claim_m10, claim_m100, claim_m1000)
    notes = {
        "fig6": "SCIRL and CSI papers' mountain car: each method from the same D_E (the first "
        "N expert transitions), the same random batch for LSPI and the same start states "
        "per run. Classification is CSI's classifier rule (behaviour cloning); Abbeel & Ng "
        "is the batch LSTD variant with the default selection rule (agreement).",
    }

    def tasks(self, figures: Sequence[str], config: MountainCarExperiment, seed: int) -> list[Task]:
        """Tasks of ``runs_per_task`` runs per N (every method in each)."""
        if "fig6" not in figures:
            return []
        cfg = config.task_dict()
        size = max(1, int(config.runs_per_task))
        tasks = []
        for x in config.expert_samples:
            for lo in range(0, config.runs, size):
                runs = list(range(lo, min(lo + size, config.runs)))
                params = {"config": cfg, "x": x, "runs": runs, "base_seed": seed}
                tasks.append(
                    Task(
                        f"mountaincar/x={x}/runs={runs[0]:03d}-{runs[-1]:03d}",
                        MOUNTAINCAR_FN,
                        params,
                        derive_seed(seed, "mountaincar-task", x, lo, len(runs)),
                    )
                )
        return tasks

    def plot(self, figure: str, summary: Summary, out: Path, config: Any) -> list[Path]:
        return plot_fig6(summary, out, config)

    def tables(self, summary: Summary, figures: Sequence[str], config: Any) -> list[str]:
        return fig6_table(summary, config) if "fig6" in figures else []
