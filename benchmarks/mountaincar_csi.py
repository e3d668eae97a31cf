"""``python -m benchmarks.mountaincar_csi [--runs 10] [--samples 100]``: where CSI's steps to
the goal go on fig6's mountain car (issue 21), step by step.

Per run of the fig6 experiment (``run_data``, base seed 0; D_E its first ``--samples``
expert transitions; the run's 10 start states; 300-step cap), mean steps of: the
classifier's rule alone; CSI with the default ridge regressor and with ``regressor="svr"``,
each solved by LSPI on the random batch (as fig6) and by an exact solver; CSI without the
heuristic; the true reward (-1 per step) with both solvers. The exact solver, used only
to measure, is value iteration on a 181 x 141 grid of the known dynamics (bilinear
interpolation of V at the next state), acting by a one-step look-ahead with the true model.

``--fig6 10 100 1000``: instead, fig6's CSI (as ``fit_methods`` builds it) with the
default ridge and with ``regressor="svr"``, at those numbers of expert samples.

``--variants``: instead, CSI + LSPI with other models on the same runs (the classifier's
``C`` and scores, ridge strengths, robust and kernel regressors, the authors' SVC / SVR on
the raw state of ``benchmarks/mountaincar_irl.py``).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from lstdmu.envs.mountaincar import HIGH, LOW, MountainCarEnv
from lstdmu.experiments.base import LSPI_STOP
from lstdmu.experiments.mountaincar import (
    MountainCarExperiment,
    _features,
    first_transitions,
    run_data,
    steps_to_goal,
)
from lstdmu.experiments.report import bootstrap_ci
from lstdmu.irl import CSI, BatchProblem
from lstdmu.td.lspi import lspi

GRID = (181, 141)


class GridSolver:
    """Value iteration on a grid of the true dynamics for a reward ``R(s, a)``."""

    def __init__(self, gamma: float, shape: tuple[int, int] = GRID) -> None:
        self.gamma, self.shape, self.env = gamma, shape, MountainCarEnv()
        axes = [np.linspace(LOW[d], HIGH[d], shape[d]) for d in range(2)]
        self.states = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
        self.next = [self._step(self.states, a) for a in range(3)]

    def _step(self, obs: np.ndarray, a: int):
        nxt, _, term = self.env.step_batch(obs, np.full(len(obs), a))
        return self._weights(nxt), term

    def _weights(self, x: np.ndarray):
        n_p, n_v = self.shape
        f = (x - LOW) / (HIGH - LOW) * (np.array(self.shape) - 1)
        i = np.clip(np.floor(f).astype(int), 0, np.array(self.shape) - 2)
        u = np.clip(f - i, 0, 1)
        idx = np.stack(
            [i[:, 0] * n_v + i[:, 1], (i[:, 0] + 1) * n_v + i[:, 1],
             i[:, 0] * n_v + i[:, 1] + 1, (i[:, 0] + 1) * n_v + i[:, 1] + 1], 1,
        )  # fmt: skip
        w = np.stack(
            [(1 - u[:, 0]) * (1 - u[:, 1]), u[:, 0] * (1 - u[:, 1]),
             (1 - u[:, 0]) * u[:, 1], u[:, 0] * u[:, 1]], 1,
        )  # fmt: skip
        return idx, w

    def policy(self, reward, tol: float = 1e-8, max_iter: int = 5000):
        g = self.gamma
        r = np.column_stack([reward(self.states, np.full(len(self.states), a)) for a in range(3)])
        v = np.zeros(len(self.states))
        for _ in range(max_iter):
            q = [
                r[:, a] + g * ~t * (v[idx] * w).sum(1) for a, ((idx, w), t) in enumerate(self.next)
            ]
            v_new = np.max(q, axis=0)
            done = np.abs(v_new - v).max() < tol
            v = v_new
            if done:
                break

        def act(obs: np.ndarray) -> np.ndarray:
            q = []
            for a in range(3):
                (idx, w), t = self._step(obs, a)
                q.append(reward(obs, np.full(len(obs), a)) + g * ~t * (v[idx] * w).sum(1))
            return np.argmax(np.column_stack(q), axis=1)

        return act


def true_reward(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    return -np.ones(len(obs))


def _problem(cfg: MountainCarExperiment, run: int, n: int):
    """One fig6 run's batch problem on its first ``n`` expert transitions."""
    phi, sa = _features(cfg)
    episodes, batch, starts = run_data(cfg, 0, run)
    d_e = first_transitions(episodes, n)
    problem = BatchProblem(
        expert=d_e, data=batch, phi=phi, psi_sa=sa, gamma=cfg.gamma, ridge=cfg.ridge,
        lspi_eps=cfg.lspi_eps, lspi_max_iter=cfg.lspi_max_iter, lspi_stop=LSPI_STOP,
    )  # fmt: skip
    return problem, phi, sa, d_e, batch, starts


def one_run(cfg: MountainCarExperiment, run: int, n: int, exact: GridSolver) -> dict[str, float]:
    problem, phi, sa, d_e, batch, starts = _problem(cfg, run, n)
    ridge = CSI.from_problem(problem).fit(d_e)
    svr = CSI.from_problem(problem, regressor="svr").fit(d_e)
    bare = CSI.from_problem(problem, heuristic=False).fit(d_e)
    true_lspi = lspi(
        batch.replace(rewards=true_reward(batch.observations, batch.actions)), None, sa,
        gamma=cfg.gamma, ridge=cfg.ridge, eps=cfg.lspi_eps, max_iter=cfg.lspi_max_iter,
        stop=LSPI_STOP,
    ).policy  # fmt: skip
    policies = {
        "classifier rule alone": ridge.classifier_policy_,
        "CSI ridge (default), LSPI": ridge.policy_,
        "CSI ridge (default), exact solver": exact.policy(ridge.reward_),
        "CSI ridge without the heuristic, LSPI": bare.policy_,
        'CSI regressor="svr", LSPI': svr.policy_,
        'CSI regressor="svr", exact solver': exact.policy(svr.reward_),
        "true reward, LSPI": true_lspi,
        "true reward, exact solver": exact.policy(true_reward),
    }
    steps = steps_to_goal(list(policies.values()), starts, max_steps=cfg.max_steps).mean(axis=1)
    return dict(zip(policies, steps, strict=True))


def variants() -> dict:
    """CSI + LSPI variants: name -> CSI options, or a callable ``(problem) -> CSI``."""
    from sklearn.linear_model import HuberRegressor, LogisticRegression, Ridge
    from sklearn.svm import SVC, SVR, LinearSVR

    from benchmarks.mountaincar_irl import authors_csi_models

    def authors(problem, classifier=True, regressor=True):
        m = authors_csi_models()
        opts = {}
        if classifier:
            opts.update(features=m["features"], classifier=m["classifier"], scores="predict_proba")
        else:
            opts["features"] = problem.phi
        if regressor:
            opts.update(regressor=m["regressor"], reward_features=m["reward_features"])
        else:
            opts["reward_features"] = problem.psi_sa
        feats = opts.pop("features")
        return CSI(feats, n_actions=3, gamma=problem.gamma, solver=problem.mdp_solver(), **opts)

    out: dict = {
        "default": {},
        "predict_proba": {"scores": "predict_proba"},
        "logistic C=100": {"classifier": LogisticRegression(C=100, max_iter=5000)},
        "ridge alpha 1e-3": {"regressor": Ridge(alpha=1e-3, fit_intercept=False)},
        "ridge alpha 1": {"regressor": Ridge(alpha=1.0, fit_intercept=False)},
        "ridge alpha 10": {"regressor": Ridge(alpha=10.0, fit_intercept=False)},
        "ridge with intercept": {"regressor": Ridge(alpha=0.1)},
        "Huber": {"regressor": HuberRegressor(alpha=0.1, fit_intercept=False, max_iter=1000)},
        "linear SVR": {"regressor": LinearSVR(epsilon=0.2, fit_intercept=False, max_iter=20000)},
        "SVC on phi + ridge": {
            "classifier": SVC(probability=True, random_state=0),
            "scores": "predict_proba",
        },  # fmt: skip
        'SVR gamma="scale"': {"regressor": SVR(epsilon=0.2)},
        "authors' SVC + SVR (raw state)": authors,
        "authors' SVC + ridge": lambda pb: authors(pb, regressor=False),
        "logistic + authors' SVR": lambda pb: authors(pb, classifier=False),
    }
    for g in (3.0, 10.0, 30.0, 100.0):
        out[f'regressor="svr", kernel_gamma={g:g}'] = {"regressor": "svr", "kernel_gamma": g}
    return out


def variant_run(cfg, run: int, n: int, table: dict) -> dict[str, float]:
    problem, phi, sa, d_e, batch, starts = _problem(cfg, run, n)
    policies = {}
    for name, how in table.items():
        est = how(problem) if callable(how) else CSI.from_problem(problem, **how)
        policies[name] = est.fit(d_e).policy_
    steps = steps_to_goal(list(policies.values()), starts, max_steps=cfg.max_steps).mean(axis=1)
    return dict(zip(policies, steps, strict=True))


def fig6_csi(cfg, runs: int, samples: list[int]) -> None:
    """fig6's CSI (one action in D_E: that action everywhere, as fit_methods), ridge vs svr."""
    from lstdmu.policies.base import ConstantPolicy

    for n in samples:
        out: dict[str, list[float]] = {"ridge (default)": [], 'regressor="svr"': []}
        for run in range(runs):
            problem, _, _, d_e, _, starts = _problem(cfg, run, n)
            for name, opts in zip(out, ({}, {"regressor": "svr"}), strict=True):
                if np.unique(d_e.actions).size < 2:
                    policy = ConstantPolicy(int(d_e.actions[0]), 3)
                else:
                    policy = CSI.from_problem(problem, **opts).fit(d_e).policy_
                steps = steps_to_goal([policy], starts, max_steps=cfg.max_steps)
                out[name].append(float(steps.mean()))
        for name, v in out.items():
            lo, hi = bootstrap_ci(np.array(v))
            print(f"| {n} | CSI {name} | {np.mean(v):.1f} [{lo:.1f}, {hi:.1f}] |", flush=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--first", type=int, default=0, help="first run (decomposition)")
    ap.add_argument("--variants", action="store_true")
    ap.add_argument("--fig6", type=int, nargs="+", default=None, metavar="N")
    args = ap.parse_args(argv)
    if args.runs < 2:
        ap.error(f"--runs: expected at least 2 (a bootstrap CI over runs), got {args.runs}")
    warnings.simplefilter("ignore")
    cfg = MountainCarExperiment()
    if args.fig6:
        print(f"fig6's CSI, runs 0-{args.runs - 1}: mean steps [95% CI]")
        print("| expert samples | method | mean steps |\n| --- | --- | --- |")
        return fig6_csi(cfg, args.runs, args.fig6)
    if args.variants:
        table = variants()
        rows = [variant_run(cfg, r, args.samples, table) for r in range(args.runs)]
    else:
        exact = GridSolver(cfg.gamma)
        runs = range(args.first, args.first + args.runs)
        rows = [one_run(cfg, r, args.samples, exact) for r in runs]
    last = args.first + args.runs - 1 if not args.variants else args.runs - 1
    first = args.first if not args.variants else 0
    print(f"fig6 data, {args.samples} expert samples, runs {first}-{last}: mean steps [95% CI]")
    print("| policy | mean steps |\n| --- | --- |")
    for name in rows[0]:
        v = np.array([r[name] for r in rows])
        lo, hi = bootstrap_ci(v)
        print(f"| {name} | {v.mean():.1f} [{lo:.1f}, {hi:.1f}] |")


if __name__ == "__main__":
    main()
