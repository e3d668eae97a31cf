"""``python -m benchmarks.grid21 [--seeds 10] [--first-seed 0] [--episodes 1,5,10]
[--out F]``: the GridWorld's tabular default and ``--auto`` before and after the
max-margin step (issue 21; ``benchmarks/GRID21.md``).

The quality benchmark's GridWorld batches and exact values (``benchmarks.auto``'s
``gridworld_cases``: its data seeds, 10-iteration cap, eps 0.01). Per seed and number of
expert episodes:

- ``default`` / ``default-projection``: ``ApprenticeshipLearner.from_problem`` at the
  task's settings, its tabular default (LSTD-mu, ``estimate``; the max-margin step) /
  the same with ``method="projection"`` (the default before);
- ``learn-max-margin`` / ``learn-projection``: either step at ``lstdmu learn``'s own
  defaults (eps 0.1, 40 iterations, LSPI threshold 0.1) instead of the task's (the
  default step there is projection);
- ``projection-best-iter``: the best exact value among the projection loop's policies
  (what any rule could pick), ``projection-exact-opt``: the exact optimum (value
  iteration on the true model) of the reward the projection default hands over (its
  reward's error alone), ``true-reward``: the true reward by the same LSPI on the same
  batch (the solver's error alone);
- ``bc``, ``csi`` (its reward re-solved by LSPI), ``auto21`` (``tune`` over every
  algorithm, the winner refitted; tabular loops by max-margin, the ``estimate`` rule
  alone) and ``auto21-projection`` (the same search with the projection step and every
  rule of ``RULES``, as before: ``--auto`` before).

Writes ``F.csv`` (one row per method and case, appended as each case ends) and prints
means with 95% t intervals over seeds.
"""

from __future__ import annotations

import argparse
import csv
import time
import warnings
from pathlib import Path


def run_case(c: dict, seed: int) -> list[dict]:
    from benchmarks import auto
    from benchmarks.quality import gridworld as gw
    from lstdmu.features import StateAction
    from lstdmu.irl import ApprenticeshipLearner, BatchProblem, tuning
    from lstdmu.irl import abbeel_ng as an
    from lstdmu.policies import TabularPolicy
    from lstdmu.td import exact

    rows: list[dict] = []

    def add(method: str, value: float, t0: float, note: str = "") -> None:
        rows.append(dict(case=c["case"], seed=seed, method=method, value=value,
                         seconds=time.perf_counter() - t0, note=note))  # fmt: skip

    def problem(lspi_eps: float) -> BatchProblem:
        return BatchProblem(expert=c["d_e"], data=c["data"], phi=c["phi"],
                            psi_sa=StateAction(c["phi"], c["n_actions"]), gamma=c["gamma"],
                            ridge=c["ridge"], lspi_eps=lspi_eps,
                            lspi_max_iter=c["lspi_max_iter"])  # fmt: skip

    g = gw._model()
    settings = {"default": (c["lspi_eps"], c["irl_eps"], c["irl_max_iter"]),
                "learn": (0.1, 0.1, 40)}  # lstdmu learn's PROBLEM_OPTIONS and eps, max_iter
    for name, (lspi_eps, eps, max_iter) in settings.items():
        # the task's cap: the default step (max-margin below 20) against projection;
        # learn's 40 iterations: both steps named (the default there is projection)
        methods = (None, "projection") if name == "default" else ("max_margin", "projection")
        for method in methods:
            t0 = time.perf_counter()
            fitted = ApprenticeshipLearner.from_problem(
                problem(lspi_eps), eps=eps, max_iter=max_iter, method=method,
                record_picks=False,
            ).fit(c["d_e"])  # fmt: skip
            r = fitted.result_
            label = name if method is None else f"{name}-{method.replace('_', '-')}"
            add(label, c["evaluate"](fitted.policy_), t0,
                f"{fitted.method} pick {r.picks[r.selected]} of {len(r.records) - 1}")  # fmt: skip
            if name == "default" and method == "projection":
                t0 = time.perf_counter()
                best = max(c["evaluate"](rec.policy) for rec in r.records)
                add("projection-best-iter", best, t0)
                t0 = time.perf_counter()
                _, _, pi = exact.value_iteration(g["P"], fitted.reward_.theta, c["gamma"],
                                                 g["terminal"])  # fmt: skip
                add("projection-exact-opt", c["evaluate"](TabularPolicy(pi, n_actions=4)), t0)
    for r in auto.run_case(c, seed, ("true-reward", "bc", "csi", "auto21")):
        rows.append(r)
    # --auto before: the search's loops by projection, with every rule of RULES
    before = an.TABULAR_METHOD, tuning.TABULAR_RULES
    an.TABULAR_METHOD, tuning.TABULAR_RULES = "projection", tuning.RULES
    try:
        for r in auto.run_case(c, seed, ("auto21",)):
            rows.append({**r, "method": "auto21-projection"})
    finally:
        an.TABULAR_METHOD, tuning.TABULAR_RULES = before
    return rows


def main(argv: list[str] | None = None) -> int:
    from benchmarks.auto import _ci, gridworld_cases

    p = argparse.ArgumentParser(prog="python -m benchmarks.grid21", description=__doc__)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--episodes", default="1,5,10")
    p.add_argument("--out", type=Path, default=Path("benchmarks/grid21_results"))
    args = p.parse_args(argv)
    path = args.out.with_suffix(".csv")
    fields = ["case", "seed", "method", "value", "seconds", "note"]
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=fields).writeheader()
    episodes = tuple(int(e) for e in args.episodes.split(","))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for c in gridworld_cases(seed, episodes):
                rows = run_case(c, seed)
                with path.open("a", newline="") as fh:  # kept as each case ends
                    csv.DictWriter(fh, fieldnames=fields).writerows(rows)
                print(f"{c['case']} s{seed} " + " ".join(f"{r['method']}={r['value']:.3f}"
                                                         for r in rows), flush=True)  # fmt: skip
    with path.open(newline="") as fh:
        table = [dict(r, value=float(r["value"])) for r in csv.DictReader(fh)]
    print("\n| case | method | mean | 95% CI | min | seeds |\n|---|---|---:|---:|---:|---:|")
    for case in dict.fromkeys(r["case"] for r in table):
        for method in dict.fromkeys(r["method"] for r in table):
            vals = [r["value"] for r in table if r["case"] == case and r["method"] == method]
            if vals:
                m, h = _ci(vals)
                print(f"| {case} | {method} | {m:.3f} | +- {h:.3f} | {min(vals):.3f} | "
                      f"{len(vals)} |")  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
