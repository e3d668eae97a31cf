"""``python -m benchmarks.auto [--tasks gridworld,cartpole,acrobot,mountaincar] [--seeds 3]
[--first-seed 0] [--out F]``: ``--auto`` against today's default and behaviour cloning on
the quality benchmark's tasks.

Per task, seed and number of expert episodes, the same batch as
``benchmarks.quality`` (its data seeds; evaluation on its evaluation seeds: exact
values on the GridWorld, seeded episodes on Gymnasium tasks):

- ``default``: ``ApprenticeshipLearner.from_problem`` with the task's features,
  discount and ridge and the library's default estimator and rule for that data type;
- ``bc``: :class:`lstdmu.irl.bc.BehaviourCloning` (its defaults);
- ``main-default`` (tabular): LSTD-mu + ``agreement``, the default before
  ``TABULAR_SELECT``; ``true-reward`` (GridWorld): the true reward solved by the same
  LSPI on the same batch (the solver's error alone);
- ``auto``: :func:`lstdmu.irl.tuning.tune` (no simulator) then the winner refitted
  on all the data (its default weight of the value rank per data type);
  ``auto-agreement`` and ``auto-value``: the winners with the weight 0 and 100, and
  ``auto-0.25``: with 0.25 (is each score of use?); these four search abbeel-ng only
  (the search of ``benchmarks/AUTO.md``);
- ``auto21``: the search over every algorithm of :data:`lstdmu.irl.tuning.ALGORITHMS`
  (issue 21: abbeel-ng's grid, scirl, csi, csi-classifier, bc), the winner refitted
  on all the data (what ``lstdmu learn --auto`` hands over); ``auto21-loop``: the
  best abbeel-ng row of the same table, refitted (the algorithm dimension's worth);
- ``csi`` / ``csi-classifier``: CSI at the task's features and discount, its reward
  re-solved by LSPI or its classifier ``pi_C`` (``policy="classifier"``).

Writes ``F.csv`` (one row per method and case, appended as each case ends) and prints
means with 95% CIs (t interval over seeds) of every row in it.
"""

from __future__ import annotations

import argparse
import csv
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np


def _ci(values: list[float]) -> tuple[float, float]:
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if len(x) < 2:
        return float(x.mean()), float("nan")
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return float(x.mean()), float(half)


def _auto_policies(d_e, other, feats, n_actions, seed, **grid) -> tuple[dict[str, Any], Any]:
    from lstdmu.irl.tuning import Candidate, fit_candidate, tune

    res = tune(d_e, other, feats, n_actions, rng=np.random.default_rng(seed), **grid)
    out = {}
    for name, weight in (("auto", res.value_weight), ("auto-agreement", 0.0),
                         ("auto-value", 100.0), ("auto-0.25", 0.25)):  # fmt: skip
        row = res.winner_by(weight)
        c = Candidate(**{k: row[k] for k in Candidate.__dataclass_fields__})
        out[name] = (fit_candidate(c, d_e, other, feats[c.features], n_actions), row)
    return out, res


def gridworld_cases(seed: int, episodes: tuple[int, ...]):
    from benchmarks.quality import gridworld as gw
    from lstdmu.data import concatenate
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.features import Tabular
    from lstdmu.interaction.rollouts import simulate
    from lstdmu.irl import ExactEstimator
    from lstdmu.policies import UniformPolicy

    g, s = gw._model(), gw.GridWorldSettings()
    truth = ExactEstimator(g["P"], g["terminal"], np.eye(25), gamma=s.gamma,
                           start_distribution=g["d0"], horizon=s.horizon)  # fmt: skip
    rng = np.random.default_rng(derive_seed(seed, "quality-gridworld-data"))
    experts = simulate(g["env"], g["expert"], n_episodes=max(s.expert_episodes),
                       horizon=s.horizon, seed=rng)  # fmt: skip
    walks = simulate(g["env"], UniformPolicy(4), n_episodes=s.random_walks,
                     horizon=s.walk_length, seed=rng,
                     start_observations=np.flatnonzero(~g["terminal"]))  # fmt: skip
    starts = np.flatnonzero(experts.episode_starts)
    for n_ep in episodes:
        d_e = experts[: starts[n_ep] if n_ep < len(starts) else len(experts)]
        yield dict(
            case=f"gridworld:{n_ep}", d_e=d_e, other=walks, data=concatenate([d_e, walks]),
            phi=Tabular(25), feats={"tabular": Tabular(25)}, n_actions=4, gamma=s.gamma,
            ridge=s.ridge, lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter,
            irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
            evaluate=lambda p: float(g["reward"] @ truth.policy(p)), true_theta=g["reward"],
        )  # fmt: skip


def control_cases(task: str, seed: int, episodes: tuple[int, ...]):
    import lstdmu
    from benchmarks.quality import control
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.features.spec import feature_bounds
    from lstdmu.irl.tuning import rbf_candidates

    s = {"cartpole": control.CartPoleSettings(), "acrobot": control.AcrobotSettings(),
         "mountaincar": control.MountainCarSettings()}[task]  # fmt: skip
    env = control.make_env(s)
    experts = lstdmu.collect(env, control.expert_policy(s), n_episodes=max(s.expert_episodes),
                             seed=derive_seed(seed, task, "expert"))  # fmt: skip
    randoms = control.random_batch(s, derive_seed(seed, task, "random"))
    n_actions = int(env.action_space.n)
    ev = control.episode_evaluator(s, derive_seed(seed, task, "evaluation"))
    starts = np.flatnonzero(experts.episode_starts)
    for n_ep in episodes:
        d_e = experts[: starts[n_ep] if n_ep < len(starts) else len(experts)]
        data = lstdmu.concatenate([d_e, randoms])
        obs = np.concatenate([data.observations, data.next_observations])
        phi = control.features(s, obs, env)
        if task == "acrobot":
            feats = {"acrobot:2": control.AcrobotAngles(2), "acrobot:3": control.AcrobotAngles(3)}
        elif task == "mountaincar":  # the observation space's bounds, as the task's rbf:7
            lo, hi = feature_bounds(obs, env.observation_space)
            feats = rbf_candidates(obs, lo, hi, n_actions, max_sizes=1, max_features=200)
        else:
            lo, hi = feature_bounds(obs)
            feats = rbf_candidates(obs, lo, hi, n_actions, max_sizes=1, max_features=200)
        yield dict(
            case=f"{task}:{n_ep}", d_e=d_e, other=randoms, data=data, phi=phi, feats=feats,
            n_actions=n_actions, gamma=s.gamma, ridge=s.ridge, lspi_eps=s.lspi_eps,
            lspi_max_iter=s.lspi_max_iter, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
            evaluate=lambda p: ev.fn(p)["return"],
        )  # fmt: skip


METHODS = ("default", "default+fqi", "default+final", "main-default", "true-reward",
           "true-fqi", "bc", "auto", "auto+final", "auto21", "auto21-loop", "csi",
           "csi-classifier")  # fmt: skip
ISSUE21 = ("default", "bc", "auto21", "auto21-loop", "csi", "csi-classifier")


def _fqi(problem: Any, seed: int) -> Any:
    """The final solver of ``+fqi`` rows: fitted Q-iteration on the problem's batch."""
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.irl.final import make_final_solver

    return make_final_solver(problem, "fqi", {"rng": derive_seed(seed, "auto", "fqi")})


def _keep(fitted: Any, final: Any, d_e: Any) -> dict[str, Any]:
    """:func:`lstdmu.irl.final.keep_final` by the learner's default rule, as
    ``ApprenticeshipLearner.fit`` applies it (the loop's estimator and ``mu_E``)."""
    from lstdmu.irl import resolve_estimator
    from lstdmu.irl.final import DEFAULT_FINAL_RULE, keep_final

    est = resolve_estimator(fitted.estimator, d_e)
    return keep_final(fitted.policy_, final, d_e, DEFAULT_FINAL_RULE, estimator=est,
                      mu_expert=est.expert(d_e))  # fmt: skip


def _scores(kept: dict[str, Any]) -> str:
    return "/".join(f"{v:.3f}" for k, v in kept.items() if k.endswith(("_loop", "_final")))


def _auto21(c: dict[str, Any], methods: tuple[str, ...]) -> list[dict[str, Any]]:
    """The search over every algorithm (seeded by the case's seed through the folds) and
    its winner refitted; the best abbeel-ng row of the same table, refitted."""
    from lstdmu.irl.tuning import LOOP, Candidate, fit_candidate, tune

    res = tune(c["d_e"], c["other"], c["feats"], c["n_actions"],
               rng=np.random.default_rng(c["seed"]))  # fmt: skip
    by_alg = res.best_by_algorithm()
    rivals = " ".join(f"{k}={r['agreement']:.3f}" for k, r in by_alg.items())
    cost: dict[str, float] = {}  # seconds per algorithm (a loop's once, not per rule)
    for r in res.table:
        key = (r["algorithm"], r["features"], r["gamma"], r["ridge"], r["estimator"])
        cost.setdefault(key, r["seconds"])
    per_alg: dict[str, float] = {}
    for key, sec in cost.items():
        per_alg[key[0]] = per_alg.get(key[0], 0.0) + sec
    rivals += " | seconds " + " ".join(f"{k}={v:.1f}" for k, v in per_alg.items())
    out = []
    for name, row in (("auto21", res.best), ("auto21-loop", by_alg.get(LOOP))):
        if name not in methods or row is None:
            continue
        t0 = time.perf_counter()
        cand = Candidate(**{k: row[k] for k in Candidate.__dataclass_fields__})
        fitted = fit_candidate(cand, c["d_e"], c["other"], c["feats"][cand.features],
                               c["n_actions"])  # fmt: skip
        refit = time.perf_counter() - t0
        note = (f"{row['algorithm']} {row['features']} g{row['gamma']} r{row['ridge']} "
                f"{row['estimator']}+{row['select']} | search {res.seconds:.1f}s refit "
                f"{refit:.1f}s | {rivals}")  # fmt: skip
        out.append(dict(method=name, value=c["evaluate"](fitted.policy_), seconds=res.seconds,
                        note=note))  # fmt: skip
    return out


def run_case(c: dict[str, Any], seed: int, methods: tuple[str, ...] = METHODS):
    import warnings

    from lstdmu.features import StateAction, Tabular
    from lstdmu.irl import ApprenticeshipLearner, BatchProblem
    from lstdmu.irl.bc import BehaviourCloning
    from lstdmu.policies.rewards import LinearReward

    rows = []
    c = {**c, "seed": seed}
    problem = BatchProblem(expert=c["d_e"], data=c["data"], phi=c["phi"],
                           psi_sa=StateAction(c["phi"], c["n_actions"]), gamma=c["gamma"],
                           ridge=c["ridge"], lspi_eps=c["lspi_eps"],
                           lspi_max_iter=c["lspi_max_iter"])  # fmt: skip

    def add(method: str, policy: Any, t0: float, note: str = "") -> None:
        rows.append(dict(method=method, value=c["evaluate"](policy),
                         seconds=time.perf_counter() - t0, note=note))  # fmt: skip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        default = ApprenticeshipLearner.from_problem(
            problem, eps=c["irl_eps"], max_iter=c["irl_max_iter"], record_picks=False
        ).fit(c["d_e"])
        note = f"{type(default.estimator).__name__}+{default.result_.selected}"
        if "default" in methods:
            add("default", default.policy_, t0, note)
        if "default+fqi" in methods or "default+final" in methods:
            t0 = time.perf_counter()  # the default loop's reward, re-solved by FQI
            fqi = _fqi(problem, seed).solve(default.reward_)
            if "default+fqi" in methods:
                add("default+fqi", fqi, t0, note + "+fqi")
            if "default+final" in methods:  # kept by the learner's default rule
                kept = _keep(default, fqi, c["d_e"])
                add("default+final", fqi if kept["kept"] == "final" else default.policy_, t0,
                    f"{note}+{kept['kept']} {_scores(kept)}")  # fmt: skip
        if "main-default" in methods and isinstance(c["phi"], Tabular):
            t0 = time.perf_counter()  # main's default for tabular: lstd + agreement
            main = ApprenticeshipLearner.from_problem(
                problem, eps=c["irl_eps"], max_iter=c["irl_max_iter"], record_picks=False,
                select="agreement",
            ).fit(c["d_e"])  # fmt: skip
            add("main-default", main.policy_, t0, "LSTDEstimator+agreement")
        # the solver's error alone: the true reward (recorded rewards on Gymnasium tasks)
        true = LinearReward(c["true_theta"], c["phi"], gamma=c["gamma"]) if "true_theta" in c \
            else None  # fmt: skip
        if "true-reward" in methods:
            t0 = time.perf_counter()
            add("true-reward", problem.lspi_solver(problem.prepared()).solve(true), t0, "LSPI")
        if "true-fqi" in methods:
            t0 = time.perf_counter()
            add("true-fqi", _fqi(problem, seed).solve(true), t0, "FQI")
        if "bc" in methods:
            t0 = time.perf_counter()
            add("bc", BehaviourCloning(c["phi"], n_actions=c["n_actions"]).fit(c["d_e"]).policy_,
                t0)  # fmt: skip
        for name in ("csi", "csi-classifier"):
            if name in methods:
                from lstdmu.irl import CSI

                t0 = time.perf_counter()
                policy = "classifier" if name == "csi-classifier" else "solve"
                fitted = CSI.from_problem(problem, policy=policy).fit(c["d_e"])
                add(name, fitted.policy_, t0, type(fitted.policy_).__name__)
        if "auto21" in methods or "auto21-loop" in methods:
            rows += _auto21(c, methods)
        if "auto" in methods or "auto+final" in methods:
            autos, res = _auto_policies(c["d_e"], c["other"], c["feats"], c["n_actions"], seed)
            for name, (fitted, row) in autos.items():
                note = (f"{row['features']} g{row['gamma']:g} r{row['ridge']:g} "
                        f"{row['estimator']}+{row['select']}")  # fmt: skip
                if "auto" in methods:
                    rows.append(dict(method=name, value=c["evaluate"](fitted.policy_),
                                     seconds=res.seconds, note=note))  # fmt: skip
                if "auto+final" in methods and name == "auto":
                    t0 = time.perf_counter()
                    won = replace(problem, phi=c["feats"][row["features"]],
                                  psi_sa=StateAction(c["feats"][row["features"]], c["n_actions"]),
                                  gamma=row["gamma"])  # fmt: skip
                    fqi = _fqi(won, seed).solve(fitted.reward_)
                    kept = _keep(fitted, fqi, c["d_e"])
                    add("auto+final", fqi if kept["kept"] == "final" else fitted.policy_, t0,
                        f"{note}+{kept['kept']}")  # fmt: skip
    for r in rows:
        r.update(case=c["case"], seed=seed)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.auto", description=__doc__)
    p.add_argument("--tasks", default="gridworld")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0, help="seeds first .. first+seeds-1")
    p.add_argument("--episodes", default="", help="e.g. 5,10 (default: the task's)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/auto_results"))
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"among {', '.join(METHODS)}; 'issue21': {', '.join(ISSUE21)}")  # fmt: skip
    args = p.parse_args(argv)
    methods = ISSUE21 if args.methods == "issue21" else tuple(args.methods.split(","))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    path = args.out.with_suffix(".csv")
    fields = ["case", "seed", "method", "value", "seconds", "note"]
    if not path.exists():
        with path.open("w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=fields).writeheader()
    defaults = {"gridworld": (5, 10), "cartpole": (1, 5, 10), "acrobot": (1, 5, 10),
                "mountaincar": (1, 5, 10)}  # fmt: skip
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for task in args.tasks.split(","):
            eps = tuple(int(e) for e in args.episodes.split(",")) if args.episodes \
                else defaults[task]  # fmt: skip
            cases = (gridworld_cases(seed, eps) if task == "gridworld"
                     else control_cases(task, seed, eps))  # fmt: skip
            for c in cases:
                new = run_case(c, seed, methods)
                with path.open("a", newline="") as fh:  # kept as each case ends
                    csv.DictWriter(fh, fieldnames=fields).writerows(new)
                print(" | ".join(f"{r['case']} s{seed} {r['method']} {r['value']:.3f} "
                                 f"({r['seconds']:.0f} s)" for r in new), flush=True)  # fmt: skip
    with path.open(newline="") as fh:
        rows = [dict(r, value=float(r["value"])) for r in csv.DictReader(fh)]
    print("\n| case | method | mean | 95% CI | seeds |\n|---|---|---:|---:|---:|")
    for case in dict.fromkeys(r["case"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            vals = [r["value"] for r in rows if r["case"] == case and r["method"] == method]
            if not vals:
                continue
            m, h = _ci(vals)
            print(f"| {case} | {method} | {m:.3f} | +- {h:.3f} | {len(vals)} |")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
