"""The pendulum with few random samples (issue 21): N = 500 / 1000, 100 expert steps.

``python -m benchmarks.pendulum21 [--seeds 10] [--sizes 500,1000] [--out DIR]
[--variants a,b]`` runs, on the quality benchmark's batches and evaluation seeds
(:mod:`benchmarks.quality.pendulum`: the reproduction's expert, ``D_E`` its first 100
steps, the first ``N`` random-walk transitions, 10 test episodes of 3000 steps), the
variants of :data:`VARIANTS`, and writes ``pendulum21.csv`` (long form: seed, N,
method, success, steps) into ``--out``, a row per seed as soon as it is done, and
prints the table (mean and 95% t interval over seeds). ``--report`` prints the table of
an earlier ``--out`` without running.

Variants: ``benchmark`` (the quality benchmark's methods and oracles), ``true`` (the
true reward re-solved), ``cli`` (``lstdmu learn``'s default, in-process), ``auto``
(``--auto``, and with ridge 0.003), ``fqi`` (fitted Q-iteration: ceiling and final
re-solve), ``settings`` (ridge 0.01 / 1, gamma 0.95 / 0.99, LSTD-mu), ``ridge`` and
``relridge`` (the ridge sweeps), ``check`` (the fix's candidates at any cell, e.g.
``--cells 3000:10``); results: ``benchmarks/PENDULUM21.md``.

The variants separate the two errors of issue 21: ``reward:true`` is LSPI (the loop's
settings) on the batch's recorded rewards (the solver's ceiling with these data); the
``...:oracle`` rows are the best candidate of a loop by the simulator (the ceiling of
every selection rule); the rest are what a user runs.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lstdmu.data import concatenate
from lstdmu.errors import DataError
from lstdmu.experiments.configs import derive_seed
from lstdmu.experiments.pendulum import pendulum_expert, pendulum_features, run_data
from lstdmu.irl import ALGORITHMS, BatchProblem
from lstdmu.irl.base import learner_from_problem

from .quality.methods import Choice, behaviour_cloning, learn_all, oracle_choices, single
from .quality.pendulum import PendulumSettings, balancing

SETTINGS = PendulumSettings()
# the CLI's problem settings (lstdmu.cli.learn.PROBLEM_OPTIONS) beside the benchmark's
CLI_LSPI = {"lspi_eps": 0.1, "lspi_max_iter": 20}


def _quiet(fn: Callable[[], Any]) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn()


def _problem(d_e: Any, walks: Any, n: int) -> BatchProblem:
    """The quality benchmark's batch and settings (``PendulumSettings``)."""
    phi, sa = pendulum_features()
    return BatchProblem(expert=d_e, data=concatenate([d_e, walks[:n]]), phi=phi, psi_sa=sa,
                        gamma=SETTINGS.gamma, ridge=SETTINGS.ridge, lspi_eps=SETTINGS.lspi_eps,
                        lspi_max_iter=SETTINGS.lspi_max_iter)  # fmt: skip


def _learner(problem: BatchProblem, **options: Any) -> Any:
    learner = learner_from_problem(ALGORITHMS["abbeel-ng"], problem, **options)
    return _quiet(lambda: learner.fit(problem.expert))


# ------------------------------------------------------------------ the variants
def v_benchmark(ctx: dict[str, Any]) -> dict[str, Choice]:
    """The quality benchmark's methods (its loop of 2 policies, no MC variant) and oracles."""
    p = ctx["problem"]
    learnt = learn_all(p, n_actions=3, irl_eps=SETTINGS.irl_eps, irl_max_iter=SETTINGS.irl_max_iter,
                       start_observations=ctx["starts"], bc=ctx["bc"],
                       algorithm_options={"mwal": {"n_iter": SETTINGS.mwal_iter}})  # fmt: skip
    out = dict(learnt.choices)
    out.update(oracle_choices(learnt, ctx["ev"], ("success", "steps")))
    ctx["learnt"] = learnt
    return out


def v_true(ctx: dict[str, Any]) -> dict[str, Choice]:
    """The solver's ceiling: LSPI on the batch's recorded rewards, benchmark and CLI settings."""
    out = {}
    for tag, p in (("", ctx["problem"]), (":cli-lspi", replace(ctx["problem"], **CLI_LSPI))):
        out["reward:true" + tag] = single(_quiet(lambda p=p: p.lspi_solver(p.prepared())
                                                 .solve(None)))  # fmt: skip
    return out


def v_cli(ctx: dict[str, Any]) -> dict[str, Choice]:
    """``lstdmu learn --features pendulum`` as a user runs it (in-process, the same
    learner): the CLI's LSPI settings, --max-iter 10 (the issue's) and the CLI's 40."""
    p = replace(ctx["problem"], **CLI_LSPI)
    out = {}
    for it in (10, 40):
        fitted = _learner(p, max_iter=it)
        out[f"cli:max-iter-{it}"] = single(fitted.policy_)
        res = fitted.result_
        for rule, j in res.picks.items():
            if rule != "agreement":
                out[f"cli:max-iter-{it}:{rule}"] = single(res.records[j].policy)
        ctx[f"cli{it}"] = fitted
    ctx["ev"].prefetch(ctx["cli40"].result_.policies)
    keys = [(ctx["ev"](q)["success"], ctx["ev"](q)["steps"]) for q in ctx["cli40"].result_.policies]
    out["cli:max-iter-40:oracle"] = single(ctx["cli40"].result_.policies[int(np.argmax(
        [k[0] * 1e6 + k[1] for k in keys]))])  # fmt: skip
    return out


def v_auto(ctx: dict[str, Any]) -> dict[str, Choice]:
    """``lstdmu learn --auto --features pendulum`` (no --algorithm: every algorithm of
    :data:`lstdmu.irl.tuning.ALGORITHMS`; --auto-seed 0, the CLI's): one expert
    trajectory, so the folds are its two halves; the winner refitted on all the data
    (:func:`lstdmu.irl.tuning.fit_candidate`), and the best abbeel-ng row refitted."""
    from lstdmu.irl.tuning import tune

    phi, _ = pendulum_features()
    other = ctx["walks"][: ctx["n"]]
    out = {}
    for tag, grid in AUTO_GRIDS.items():
        res = _quiet(lambda g=grid: tune(ctx["d_e"], other, {"pendulum": phi}, 3,
                                         rng=np.random.default_rng(0), **g))  # fmt: skip
        _auto_rows(ctx, res, tag, phi, other, out)
    return out


# --auto's grid: the CLI's (ridges 0.1 and 1), --auto --ridge 0.003 (the only one searched),
# and the CLI's with 0.003 added at stage 2
AUTO_GRIDS: dict[str, dict[str, Any]] = {
    "": {}, ":ridge0.003": {"ridges": (0.003,)}, ":ridges+0.003": {"ridges": (0.1, 1.0, 0.003)},
}  # fmt: skip


def _auto_rows(ctx: dict[str, Any], res: Any, tag: str, phi: Any, other: Any,
               out: dict[str, Choice]) -> None:  # fmt: skip
    from lstdmu.irl.tuning import LOOP, Candidate, fit_candidate

    for name, row in ((f"auto{tag}", res.best),
                      (f"auto{tag}:abbeel-ng", res.best_by_algorithm().get(LOOP))):  # fmt: skip
        if row is None:
            continue
        cand = Candidate(**{k: row[k] for k in Candidate.__dataclass_fields__})
        fitted = fit_candidate(cand, ctx["d_e"], other, phi, 3)
        out[name] = single(fitted.policy_)
        ctx.setdefault("notes", {})[name] = (f"{row['algorithm']} g{row['gamma']} r{row['ridge']} "
                                             f"{row['estimator']}+{row['select']} "
                                             f"agreement {row['agreement']:.3f}")  # fmt: skip


def v_fqi(ctx: dict[str, Any]) -> dict[str, Choice]:
    """Fitted Q-iteration (extra trees, seeded): the true reward's ceiling with it, and the
    CLI default's reward re-solved by it (``--option final_solver=fqi``), kept by the
    default final rule and unguarded."""
    from lstdmu.irl.final import make_final_solver

    p = replace(ctx["problem"], **CLI_LSPI)
    rng = derive_seed(ctx["seed"], "pendulum21-fqi", ctx["n"])
    out = {"reward:true:fqi": single(_quiet(lambda: make_final_solver(p, "fqi", {"rng": rng})
                                            .solve(None)))}  # fmt: skip
    for rule in ("estimate", "always"):
        fitted = _learner(p, max_iter=10, final_solver="fqi",
                          final_solver_options={"rng": rng}, final_rule=rule)  # fmt: skip
        out[f"cli:max-iter-10+fqi:{rule}"] = single(fitted.policy_)
    return out


def v_settings(ctx: dict[str, Any]) -> dict[str, Choice]:
    """Ridge and discount: the true reward re-solved and the CLI default (--max-iter 10)
    at each (the same LSPI otherwise)."""
    out = {}
    for tag, kw in (("ridge0.01", {"ridge": 0.01}), ("ridge1", {"ridge": 1.0}),
                    ("gamma0.95", {"gamma": 0.95}), ("gamma0.99", {"gamma": 0.99})):  # fmt: skip
        p = replace(ctx["problem"], **CLI_LSPI, **kw)
        out[f"reward:true:{tag}"] = single(_quiet(lambda p=p: p.lspi_solver(p.prepared())
                                                  .solve(None)))  # fmt: skip
        out[f"cli:max-iter-10:{tag}"] = single(_learner(p, max_iter=10).policy_)
        out[f"cli:max-iter-10:lstd:{tag}"] = single(
            _learner(p, max_iter=10, estimator="lstd").policy_
        )
    p = replace(ctx["problem"], **CLI_LSPI)
    out["cli:max-iter-10:lstd"] = single(_learner(p, max_iter=10, estimator="lstd").policy_)
    return out


RIDGES = (0.001, 0.003, 0.01, 0.03)


def v_ridge(ctx: dict[str, Any]) -> dict[str, Choice]:
    """The ridge sweep: the true reward re-solved, the CLI default (--max-iter 10) and the
    quality benchmark's default (its loop of 2 policies, its LSPI) at each ridge."""
    out = {}
    for r in RIDGES:
        p = replace(ctx["problem"], **CLI_LSPI, ridge=r)
        out[f"reward:true:ridge{r:g}"] = single(_quiet(lambda p=p: p.lspi_solver(p.prepared())
                                                       .solve(None)))  # fmt: skip
        out[f"cli:max-iter-10:ridge{r:g}"] = single(_learner(p, max_iter=10).policy_)
        q = replace(ctx["problem"], ridge=r)
        out[f"benchmark-default:ridge{r:g}"] = single(
            _learner(
                q, max_iter=SETTINGS.irl_max_iter, eps=SETTINGS.irl_eps, stop="absolute"
            ).policy_
        )
    return out


REL_RIDGES = (1e-4, 3e-4)


def v_relridge(ctx: dict[str, Any]) -> dict[str, Choice]:
    """The ridge scaled to the data (:class:`lstdmu.RelativeRidge`: ``s`` times the Gram
    matrix's mean diagonal; the absolute 0.1 is about ``3e-4`` of it at N = 3000 and
    ``1.6e-3`` at N = 500): the true reward re-solved and the CLI default."""
    from lstdmu import RelativeRidge

    out = {}
    for r in REL_RIDGES:
        p = replace(ctx["problem"], **CLI_LSPI, ridge=RelativeRidge(r))
        out[f"reward:true:relridge{r:g}"] = single(_quiet(
            lambda p=p: p.lspi_solver(p.prepared()).solve(None)))  # fmt: skip
        out[f"cli:max-iter-10:relridge{r:g}"] = single(_learner(p, max_iter=10).policy_)
    return out


CHECK_RIDGES = (0.1, 0.01, 0.003, 0.001)


def v_check(ctx: dict[str, Any]) -> dict[str, Choice]:
    """The candidates of the fix at any cell (N = 3000 too: do they keep what works?):
    the CLI default (averager) and LSTD-mu (``--estimator lstd``) at each ridge of
    :data:`CHECK_RIDGES`, the true reward re-solved at each, and BC."""
    out = {} if isinstance(ctx["bc"], DataError) else {"bc": single(ctx["bc"])}
    for r in CHECK_RIDGES:
        p = replace(ctx["problem"], **CLI_LSPI, ridge=r)
        out[f"reward:true:cli-lspi:ridge{r:g}"] = single(_quiet(
            lambda p=p: p.lspi_solver(p.prepared()).solve(None)))  # fmt: skip
        out[f"cli:max-iter-10:ridge{r:g}"] = single(_learner(p, max_iter=10).policy_)
        out[f"cli:max-iter-10:lstd:ridge{r:g}"] = single(
            _learner(p, max_iter=10, estimator="lstd").policy_)  # fmt: skip
    return out


VARIANTS: dict[str, Callable[[dict[str, Any]], dict[str, Choice]]] = {
    "benchmark": v_benchmark,
    "true": v_true,
    "cli": v_cli,
    "auto": v_auto,
    "fqi": v_fqi,
    "settings": v_settings,
    "ridge": v_ridge,
    "relridge": v_relridge,
    "check": v_check,
}


# ------------------------------------------------------------------ the run
def run_seed(seed: int, cells: list[tuple[int, int]], variants: list[str]) -> list[dict[str, Any]]:
    cfg = SETTINGS.experiment()
    env, expert, _ = pendulum_expert(cfg, 0)
    phi, _ = pendulum_features()
    d_full, walks, starts = run_data(cfg, 0, seed)
    rows = []
    for n, k in cells:
        d_e = d_full[:k]
        try:  # a few expert steps may hold a single action: BC then fails, as in the benchmark
            bc: Any = behaviour_cloning(phi, d_e, 3)
        except DataError as exc:
            bc = exc
        # the quality benchmark's evaluator: same start states and seed for every method
        ev = balancing(env, SETTINGS, derive_seed(seed, "quality-pendulum-eval"))
        ctx = {"problem": _problem(d_e, walks, n), "starts": starts, "bc": bc, "ev": ev,
               "d_e": d_e, "walks": walks, "n": n, "seed": seed}  # fmt: skip
        choices: dict[str, Choice] = {"expert": single(expert)}
        seconds: dict[str, float] = {}
        for v in variants:
            t0 = time.perf_counter()
            got = VARIANTS[v](ctx)
            seconds.update(dict.fromkeys(got, time.perf_counter() - t0))
            choices.update(got)
        for method, choice in choices.items():
            m = ev.choice(choice)
            rows.append({"seed": seed, "N": n, "expert_steps": k, "method": method,
                         "success": m["success"], "steps": m["steps"],
                         "seconds": seconds.get(method, 0.0),
                         "note": ctx.get("notes", {}).get(method, "")})  # fmt: skip
    return rows


def t_interval(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% t interval (scipy's t quantile; a single value: the value itself)."""
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    m = float(v.mean())
    if len(v) < 2:
        return m, m, m
    h = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))
    return m, m - h, m + h


def table(rows: list[dict[str, Any]], metric: str = "success") -> str:
    for r in rows:
        r["cell"] = (int(r["N"]), int(r.get("expert_steps") or SETTINGS.full_expert_steps))
    sizes = sorted({r["cell"] for r in rows}, key=lambda c: (c[1] != 100, c))
    methods = sorted({r["method"] for r in rows})
    seeds = {n: len({r["seed"] for r in rows if r["cell"] == n}) for n in sizes}
    head = (
        "| method | "
        + " | ".join(f"N={n[0]}, {n[1]} expert steps ({seeds[n]} seeds)" for n in sizes)
        + " |"
    )
    lines = [head, "|---|" + "---:|" * len(sizes)]
    for meth in methods:
        cells = []
        for n in sizes:
            v = [float(r[metric]) for r in rows if r["method"] == meth and r["cell"] == n]
            if not v:
                cells.append("-")
                continue
            m, lo, hi = t_interval(np.array(v))
            k = 100.0 if metric == "success" else 1.0
            unit = "%" if metric == "success" else ""
            cells.append(f"{k * m:.0f}{unit} [{k * max(lo, 0):.0f}, {k * min(hi, 1):.0f}]"
                         if metric == "success" else f"{m:.0f} [{lo:.0f}, {hi:.0f}]")  # fmt: skip
        lines.append(f"| {meth} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def read(path: Path) -> list[dict[str, Any]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.pendulum21", description=__doc__)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument(
        "--cells",
        default="500:100,1000:100",
        help="N:expert_steps pairs (default 500:100,1000:100)",
    )
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--out", type=Path, action="append",
                   help="folder of pendulum21.csv (default /tmp/pendulum21); with --report, "
                        "several: their rows together")  # fmt: skip
    p.add_argument("--report", action="store_true", help="print the table of --out's CSV")
    args = p.parse_args(argv)
    outs = args.out or [Path("/tmp/pendulum21")]
    args.out = outs[0]
    path = args.out / "pendulum21.csv"
    if args.report:
        rows = [r for o in outs for r in read(o / "pendulum21.csv")]
        print(table(rows))
        print()
        print(table(rows, "steps"))
        return 0
    variants = [v.strip() for v in args.variants.split(",")]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        print(f"error: --variants: expected names among {list(VARIANTS)}, got {bad}",
              file=sys.stderr)  # fmt: skip
        return 2
    cells = [(int(c.split(":")[0]), int(c.split(":")[1])) for c in args.cells.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    fields = ["seed", "N", "expert_steps", "method", "success", "steps", "seconds", "note"]
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        if new:
            w.writeheader()
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            t0 = time.perf_counter()
            rows = run_seed(seed, cells, variants)
            w.writerows(rows)
            f.flush()
            print(f"seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    rows = read(path)
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
