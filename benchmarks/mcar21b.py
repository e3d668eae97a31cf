"""``python -m benchmarks.mcar21b [--seeds 10] [--first-seed 0] [--episodes 1,5]
[--parts loop,solver,variants] [--out F]``: what the default loop hands over on
MountainCar-v0 (issue 21), decomposed (``benchmarks/MCAR21B.md``).

The quality benchmark's MountainCar batches and evaluation seeds
(:func:`benchmarks.auto.control_cases`: ``D_E`` = the first scripted-expert episodes, 300
random episodes of at most 30 steps started along the track, ``rbf:7`` over the
observation space, gamma 0.99, ridge 0.1, LSPI threshold 0.1 and 20 iterations; 10
seeded evaluation episodes per policy). Per seed and number of expert episodes:

- ``loop`` (the default loop, :meth:`ApprenticeshipLearner.from_problem` with the case's
  settings, run to ``--max-iter`` policies, default 20): every iteration's policy
  evaluated (``<est>:iter<j>``: which iteration is good, a simulator's view), and every
  selection rule's pick on the first 10 iterations (``<est>:<rule>``, what the default
  ``max_iter=10`` hands over) and on all (``<est>:<rule>@<n>``); ``<est>`` is the
  averager (the vector default) and LSTD-mu;
- ``solver``: the true reward (-1 per step, the recorded one) solved by LSPI and by
  fitted Q-iteration on the same batch and features (``true:lspi``, ``true:fqi``: each
  solver's ceiling), and the learnt rewards of ``averager:agreement`` (the default) and
  ``lstd:first`` re-solved by FQI, handed over (``...+fqi``) or kept by
  :func:`lstdmu.irl.final.keep_final`'s ``estimate`` rule (``...+fqi:estimate``, as
  ``--option final_solver=fqi``);
- ``variants``: the loop (both estimators, every rule, 10 iterations) at other
  features (``rbf:K`` / ``rbf:K@W``; ``x<f>``: the case's own Gaussians ``f`` times as
  wide) and discounts: ``<features>/g<gamma>/<est>:<rule>``; ``base``: the same at the
  case's own settings (``--task cartpole`` / ``acrobot``: the check of a MountainCar
  finding on the other tasks' quality-benchmark batches).

References: ``expert``, ``bc`` (:class:`lstdmu.irl.bc.BehaviourCloning`) and
``<est>:oracle`` (the best iteration: needs a simulator). Writes ``F.csv`` (appended as
each case ends) and prints means and 95% t intervals over seeds.
"""

from __future__ import annotations

import argparse
import csv
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

FIELDS = ["case", "seed", "method", "value", "note"]
ESTIMATOR_NAMES = ("averager", "lstd")
DEFAULT_ITER = 10  # the quality benchmark's and lstdmu learn's --max-iter
VARIANTS = (("rbf:5", 0.99), ("rbf:9", 0.99), ("rbf:7@0.1", 0.99), ("rbf:7@0.25", 0.99),
            ("rbf:7", 0.95), ("rbf:7", 0.999))  # fmt: skip


def scaled(phi: Any, factor: float) -> Any:
    """``phi`` with every Gaussian ``factor`` times as wide (an :class:`RBF`, or the
    Acrobot benchmark's grid over the angles)."""
    import copy

    from lstdmu.features import RBF

    inner = getattr(phi, "rbf", phi)
    if not isinstance(inner, RBF):
        raise TypeError(f"scaled: expected an RBF grid, got {type(phi).__name__}")
    wide = RBF(inner.centers, inner.sigma * factor, bias=inner.bias)
    if inner is phi:
        return wide
    out = copy.copy(phi)
    out.rbf = wide
    return out


def variant_features(c: dict[str, Any], spec: str) -> Any:
    """``x<f>``: the case's own features ``f`` times as wide; else a ``--features`` spec
    over the observation space (MountainCar's bounds)."""
    from benchmarks.quality import control
    from lstdmu.features.spec import parse_features

    if spec.startswith("x"):
        return scaled(c["phi"], float(spec[1:]))
    space = control.make_env(control.MountainCarSettings()).observation_space
    obs = np.concatenate([c["data"].observations, c["data"].next_observations])
    return parse_features(spec, obs, observation_space=space)


def problem_for(c: dict[str, Any], phi: Any = None, gamma: float | None = None) -> Any:
    from lstdmu.features import StateAction
    from lstdmu.irl import BatchProblem

    phi = c["phi"] if phi is None else phi
    return BatchProblem(expert=c["d_e"], data=c["data"], phi=phi,
                        psi_sa=StateAction(phi, c["n_actions"]),
                        gamma=c["gamma"] if gamma is None else gamma, ridge=c["ridge"],
                        lspi_eps=c["lspi_eps"], lspi_max_iter=c["lspi_max_iter"])  # fmt: skip


class Returns:
    """Each policy's mean return on the case's evaluation seeds, cached by identity."""

    def __init__(self, evaluate: Any) -> None:
        self.evaluate, self.cache, self.keep = evaluate, {}, []

    def __call__(self, policy: Any) -> float:
        if id(policy) not in self.cache:
            self.cache[id(policy)] = float(self.evaluate(policy))
            self.keep.append(policy)
        return self.cache[id(policy)]


def truncated(result: Any, n_iter: int) -> Any:
    """``result`` as a loop stopped after ``n_iter`` policies (the loop is deterministic:
    its first records are those of the shorter loop)."""
    return replace(result, records=result.records[: n_iter + 1], picks={}, pick_errors={})


def ope_context(c: dict[str, Any], problem: Any, context: Any) -> Any:
    """The ``ope`` rule's context: the averager on the raw batch. (With ``estimator="lstd"``
    :meth:`ApprenticeshipLearner.from_problem` gives LSTD-mu the prepared data, which
    ``OPERule`` refuses; the quality benchmark builds its own, as here.)"""
    from lstdmu.irl import AveragerEstimator, SelectionContext, resolve_estimator

    if isinstance(context.estimator, AveragerEstimator):
        return context
    avg = AveragerEstimator(problem.phi, gamma=problem.gamma, data=problem.data,
                            n_actions=problem.psi_sa.n_actions, solver="lu")  # fmt: skip
    return SelectionContext(c["d_e"], resolve_estimator(avg, c["d_e"]))


def rule_values(result: Any, context: Any, ret: Returns,
                ope: Any = None) -> dict[str, tuple[float, str]]:  # fmt: skip
    """Every rule's pick on ``result`` and its return (the mixture's: the expectation);
    ``ope``: the ``ope`` rule's context (default ``context``)."""
    from lstdmu.errors import DataError
    from lstdmu.irl import SELECTION_RULES

    out = {}
    for name, cls in SELECTION_RULES.items():
        try:
            if name == "mixture":
                w = result.mixture_weights()
                pairs = zip(w, result.records, strict=True)
                val = float(sum(wj * ret(r.policy) for wj, r in pairs if wj > 0))
                out[name] = (val, "w=" + "/".join(f"{x:.2f}" for x in w))
            else:
                j = int(cls().pick(result, ope if name == "ope" and ope else context))
                out[name] = (ret(result.records[j].policy), f"iter {j}")
        except DataError as exc:
            out[name] = (float("nan"), f"failed: {exc}"[:200])
    return out


def fit_loop(problem: Any, estimator: str, c: dict[str, Any], max_iter: int) -> Any:
    from lstdmu.irl import ApprenticeshipLearner

    return ApprenticeshipLearner.from_problem(
        problem, eps=c["irl_eps"], max_iter=max_iter, estimator=estimator, select="agreement",
        record_picks=False, verbose=False,
    ).fit(c["d_e"])  # fmt: skip


def loop_rows(c, problem, ret, tag: str, max_iter: int, per_iter: bool) -> tuple[list, dict]:
    """Rows of both estimators' loops on ``problem``; the fitted learners by estimator."""
    from lstdmu.irl import SelectionContext, resolve_estimator

    rows, fitted = [], {}
    for est in ESTIMATOR_NAMES:
        t0 = time.perf_counter()
        learner = fit_loop(problem, est, c, max_iter)
        secs = time.perf_counter() - t0
        fitted[est] = learner
        res = learner.result_
        context = SelectionContext(c["d_e"], resolve_estimator(learner.estimator, c["d_e"]),
                                   records_from_estimator=True)  # fmt: skip
        ope = ope_context(c, problem, context)
        if per_iter:
            for r in res.records:
                rows.append(dict(method=f"{tag}{est}:iter{r.iteration}", value=ret(r.policy),
                                 note=f"t={r.t:.3f} err={r.estimated_error:.3f}"))  # fmt: skip
            best = max(res.records, key=lambda r: (ret(r.policy), -r.iteration))
            rows.append(dict(method=f"{tag}{est}:oracle", value=ret(best.policy),
                             note=f"iter {best.iteration}"))  # fmt: skip
        lengths = sorted({min(DEFAULT_ITER, max_iter), max_iter})
        for n in lengths:
            suffix = "" if n == DEFAULT_ITER else f"@{n}"
            picks = rule_values(truncated(res, n), context, ret, ope)
            for rule, (val, note) in picks.items():
                note = f"{note} | {len(res.records) - 1} policies, {secs:.1f}s"
                rows.append(dict(method=f"{tag}{est}:{rule}{suffix}", value=val, note=note))
    return rows, fitted


def solver_rows(c, problem, ret, fitted, seed: int) -> list[dict[str, Any]]:
    """The solver / reward decomposition (module docstring)."""
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.irl import SelectionContext, resolve_estimator
    from lstdmu.irl.final import keep_final, make_final_solver
    from lstdmu.irl.selection import get_rule
    from lstdmu.policies.rewards import LinearReward

    rows = []
    t0 = time.perf_counter()
    rows.append(dict(method="true:lspi", value=ret(problem.lspi_solver(problem.prepared())
                                                   .solve(None)),
                     note=f"{time.perf_counter() - t0:.1f}s"))  # fmt: skip
    fqi = make_final_solver(problem, "fqi", {"rng": derive_seed(seed, "mcar21b", "fqi")})
    t0 = time.perf_counter()
    rows.append(dict(method="true:fqi", value=ret(fqi.solve(None)),
                     note=f"{time.perf_counter() - t0:.1f}s"))  # fmt: skip
    for est, rule in (("averager", "agreement"), ("lstd", "first")):
        learner = fitted[est]
        res = truncated(learner.result_, DEFAULT_ITER)
        estimator = resolve_estimator(learner.estimator, c["d_e"])
        context = SelectionContext(c["d_e"], estimator, records_from_estimator=True)
        j = int(get_rule(rule).pick(res, context))
        rec = res.records[j]
        theta = next((r.theta for r in [rec, *res.records] if r.theta is not None), None)
        t0 = time.perf_counter()
        final = fqi.solve(LinearReward(theta, problem.phi, gamma=problem.gamma))
        secs = time.perf_counter() - t0
        rows.append(dict(method=f"{est}:{rule}+fqi", value=ret(final), note=f"{secs:.1f}s"))
        kept = keep_final(rec.policy, final, c["d_e"], "estimate", estimator=estimator,
                          mu_expert=estimator.expert(c["d_e"]))  # fmt: skip
        pol = final if kept["kept"] == "final" else rec.policy
        note = f"{kept['kept']} {kept['error_loop']:.2f}/{kept['error_final']:.2f}"
        rows.append(dict(method=f"{est}:{rule}+fqi:estimate", value=ret(pol), note=note))
    return rows


def run_case(c: dict[str, Any], seed: int, parts: tuple[str, ...], max_iter: int,
             variants: tuple[tuple[str, float], ...]) -> list[dict[str, Any]]:  # fmt: skip
    from benchmarks.quality import control
    from lstdmu.irl.bc import BehaviourCloning

    ret = Returns(c["evaluate"])
    problem = problem_for(c)
    expert = getattr(control, c["case"].split(":")[0] + "_expert")
    rows = [dict(method="expert", value=ret(expert), note=""),
            dict(method="bc", value=ret(BehaviourCloning(c["phi"], n_actions=c["n_actions"])
                                        .fit(c["d_e"]).policy_), note="")]  # fmt: skip
    fitted: dict[str, Any] = {}
    if "loop" in parts or "solver" in parts:
        new, fitted = loop_rows(c, problem, ret, "", max_iter, per_iter=True)
        rows += new if "loop" in parts else []
    if "solver" in parts:
        rows += solver_rows(c, problem, ret, fitted, seed)
    if "base" in parts:  # the case's own settings, 10 iterations, no per-iteration rows
        rows += loop_rows(c, problem, ret, "", DEFAULT_ITER, per_iter=False)[0]
    if "variants" in parts:
        for spec, gamma in variants:
            phi = variant_features(c, spec)
            new, _ = loop_rows(c, problem_for(c, phi, gamma), ret, f"{spec}/g{gamma:g}/",
                               DEFAULT_ITER, per_iter=False)  # fmt: skip
            rows += new
    for r in rows:
        r.update(case=c["case"], seed=seed)
    return rows


def ci(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of the 95% t interval."""
    from scipy import stats

    x = np.asarray([v for v in values if np.isfinite(v)], dtype=np.float64)
    if len(x) < 2:
        return (float(x.mean()) if len(x) else float("nan")), float("nan")
    return float(x.mean()), float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))


def summary(path: Path) -> str:
    with path.open(newline="") as fh:
        rows = [dict(r, value=float(r["value"])) for r in csv.DictReader(fh)]
    lines = ["| case | method | mean | 95% CI | seeds |", "|---|---|---:|---:|---:|"]
    for case in dict.fromkeys(r["case"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            vals = [r["value"] for r in rows if r["case"] == case and r["method"] == method]
            if vals:
                m, h = ci(vals)
                lines.append(f"| {case} | {method} | {m:.1f} | +- {h:.1f} | {len(vals)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from benchmarks.auto import control_cases

    p = argparse.ArgumentParser(prog="python -m benchmarks.mcar21b", description=__doc__)
    p.add_argument("--task", default="mountaincar", help="or cartpole, acrobot (their "
                   "quality-benchmark batches; features variants x<f> only)")  # fmt: skip
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--episodes", default="1,5")
    p.add_argument("--parts", default="loop,solver,variants")
    p.add_argument("--max-iter", type=int, default=20)
    p.add_argument("--variants", default="", help="e.g. rbf:5@0.99,rbf:7@0.1@0.95 "
                   "(features@gamma; default: VARIANTS)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("benchmarks/mcar21b_results"))
    p.add_argument("--summary", action="store_true", help="only print the table of --out")
    args = p.parse_args(argv)
    path = args.out.with_suffix(".csv")
    if args.summary:
        print(summary(path))
        return 0
    parts = tuple(args.parts.split(","))
    variants = VARIANTS
    if args.variants:
        variants = tuple((v.rsplit("@", 1)[0], float(v.rsplit("@", 1)[1]))
                         for v in args.variants.split(","))  # fmt: skip
    episodes = tuple(int(e) for e in args.episodes.split(","))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists():
        with path.open("w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=FIELDS).writeheader()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for c in control_cases(args.task, seed, episodes):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                new = run_case(c, seed, parts, args.max_iter, variants)
            with path.open("a", newline="") as fh:
                csv.DictWriter(fh, fieldnames=FIELDS).writerows(new)
            print(f"{c['case']} seed {seed}: {len(new)} rows, {time.perf_counter() - t0:.0f} s",
                  flush=True)  # fmt: skip
    print(summary(path))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
