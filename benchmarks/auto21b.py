"""``python -m benchmarks.auto21b [--tasks cartpole,acrobot,mountaincar] [--seeds 10]
[--first-seed 0] [--episodes 1,5,10] [--out F]``: how ``--auto`` should choose among its
candidates (issue 21, ``benchmarks/AUTO21B.md``).

Per task, seed and number of expert episodes (the batches and evaluation seeds of
``benchmarks.auto``, hence of the quality benchmark), one search of
:func:`lstdmu.irl.tuning.tune` over every algorithm, then **every algorithm's best row**
refitted on all the data with the search's settings (:meth:`TuningResult.refit`, IRL
``max_iter`` 10 as ``lstdmu learn``'s) and evaluated. Every rule of the form "the first
algorithm of an order whose best row is within ``k`` paired standard errors of the top"
(``tune(choose="one-se")``), and the highest score itself (``choose="best"``), picks one
of those rows, so :func:`rules` scores every such rule offline from ``F.csv`` (one row
per algorithm and case: its value, held-out agreement, ``se_to_top``, whether it is the
top). ``--report`` prints the tables of ``AUTO21B.md`` from ``F.csv`` without searching.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.auto import _ci, control_cases, gridworld_cases

FIELDS = ["case", "seed", "algorithm", "value", "agreement", "se_to_top", "top", "features",
          "gamma", "constant_folds", "search_s", "refit_s"]  # fmt: skip
ORDERS = {
    "simplest": ("bc", "csi-classifier", "csi", "scirl", "abbeel-ng"),
    "reward": ("abbeel-ng", "scirl", "csi", "csi-classifier", "bc"),
    "bc-then-loop": ("bc", "abbeel-ng", "csi-classifier", "csi", "scirl"),
    "loop-then-bc": ("abbeel-ng", "bc", "csi-classifier", "csi", "scirl"),
    "bc-only": ("bc",),  # bc within k SE, else the top
    "loop-only": ("abbeel-ng",),  # abbeel-ng within k SE, else the top
}
FACTORS = (0.5, 1.0, 1.5, 2.0, 3.0)


def run_case(c: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    import warnings

    from lstdmu.irl.tuning import tune

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = tune(c["d_e"], c["other"], c["feats"], c["n_actions"],
                   rng=np.random.default_rng(seed), choose="best")  # fmt: skip
        out = []
        for name, row in res.best_by_algorithm().items():
            t0 = time.perf_counter()
            from lstdmu.irl.tuning import Candidate

            cand = Candidate(**{k: row[k] for k in Candidate.__dataclass_fields__})
            fitted = res.refit(c["d_e"], c["other"], c["feats"], c["n_actions"],
                               candidate=cand, irl_max_iter=10)  # fmt: skip
            refit = time.perf_counter() - t0
            out.append(dict(
                case=c["case"], seed=seed, algorithm=name, value=c["evaluate"](fitted.policy_),
                agreement=row["agreement"], se_to_top=row["se_to_top"], top=row is res.top,
                features=row["features"], gamma=row["gamma"],
                constant_folds="/".join(row.get("constant_folds", [])), search_s=res.seconds,
                refit_s=refit,
            ))  # fmt: skip
    return out


def _pick(rows: list[dict[str, Any]], order: tuple[str, ...] | None, k: float) -> dict:
    top = next(r for r in rows if r["top"])
    if order is None:
        return top
    by = {r["algorithm"]: r for r in rows}
    for name in order:
        r = by.get(name)
        if r is not None and np.isfinite(r["se_to_top"]) and \
                r["agreement"] >= top["agreement"] - k * r["se_to_top"] - 1e-12:  # fmt: skip
            return r
    return top


def rules() -> dict[str, tuple[tuple[str, ...] | None, float]]:
    out: dict[str, tuple[tuple[str, ...] | None, float]] = {"best": (None, 0.0)}
    for name, order in ORDERS.items():
        for k in FACTORS:
            out[f"{name}@{k:g}se"] = (order, k)
    return out


def _read(path: Path) -> list[dict[str, Any]]:
    with path.open(newline="") as fh:
        return [dict(r, value=float(r["value"]), agreement=float(r["agreement"]),
                     se_to_top=float(r["se_to_top"]), top=r["top"] == "True",
                     seed=int(r["seed"])) for r in csv.DictReader(fh)]  # fmt: skip


def report(path: Path, overrides: list[Path] = ()) -> None:
    """The tables of ``path``; a (case, seed) of a file of ``overrides`` replaces its rows."""
    rows = _read(path)
    for extra in overrides:
        new = _read(extra)
        done = {(r["case"], r["seed"]) for r in new}
        rows = [r for r in rows if (r["case"], r["seed"]) not in done] + new
    cases = list(dict.fromkeys(r["case"] for r in rows))
    print("| rule | " + " | ".join(cases) + " |")
    print("|---|" + "---|" * len(cases))
    for name, (order, k) in rules().items():
        cells = []
        for case in cases:
            seeds = sorted({r["seed"] for r in rows if r["case"] == case})
            vals, wins = [], {}
            for s in seeds:
                group = [r for r in rows if r["case"] == case and r["seed"] == s]
                r = _pick(group, order, k)
                vals.append(r["value"])
                wins[r["algorithm"]] = wins.get(r["algorithm"], 0) + 1
            m, h = _ci(vals)
            d = 3 if case.startswith("gridworld") else 1  # values in [0, 1] there
            cells.append(f"{m:.{d}f} ± {h:.{d}f} (n={len(vals)}; "
                         + ", ".join(f"{a} {n}" for a, n in sorted(wins.items(),
                                     key=lambda kv: -kv[1])) + ")")  # fmt: skip
        print(f"| {name} | " + " | ".join(cells) + " |")
    print("\nevery algorithm's best row, refitted (mean ± 95% CI; agreement; times within 1 SE "
          "of the top)\n")
    algs = list(dict.fromkeys(r["algorithm"] for r in rows))
    print("| case | " + " | ".join(algs) + " |")
    print("|---|" + "---|" * len(algs))
    for case in cases:
        cells = []
        for a in algs:
            g = [r for r in rows if r["case"] == case and r["algorithm"] == a]
            if not g:
                cells.append("-")
                continue
            m, h = _ci([r["value"] for r in g])
            d = 3 if case.startswith("gridworld") else 1
            within = sum(r["agreement"] >= next(t for t in rows if t["case"] == case and
                         t["seed"] == r["seed"] and t["top"])["agreement"] - r["se_to_top"]
                         for r in g)  # fmt: skip
            tops = sum(r["top"] for r in g)
            cells.append(f"{m:.{d}f} ± {h:.{d}f}; {np.mean([r['agreement'] for r in g]):.3f}; "
                         f"top {tops}, within {within}")  # fmt: skip
        print(f"| {case} | " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.auto21b", description=__doc__)
    p.add_argument("--tasks", default="cartpole,acrobot,mountaincar")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--episodes", default="1,5,10")
    p.add_argument("--out", type=Path, default=Path("benchmarks/auto21b_results"))
    p.add_argument("--report", action="store_true", help="print the tables of F.csv only")
    p.add_argument("--override", type=Path, action="append", default=[],
                   help="a CSV whose (case, seed) rows replace F.csv's in the tables")  # fmt: skip
    args = p.parse_args(argv)
    path = args.out.with_suffix(".csv")
    if args.report:
        report(path, args.override)
        return 0
    if not path.exists():
        with path.open("w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=FIELDS).writeheader()
    eps = tuple(int(e) for e in args.episodes.split(","))
    for n_ep in eps:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for task in args.tasks.split(","):
                if task == "gridworld":
                    cases = gridworld_cases(seed, tuple(e for e in (n_ep,) if e >= 5))
                else:
                    cases = control_cases(task, seed, (n_ep,))
                for c in cases:
                    new = run_case(c, seed)
                    with path.open("a", newline="") as fh:  # kept as each case ends
                        csv.DictWriter(fh, fieldnames=FIELDS).writerows(new)
                    print(f"{c['case']} s{seed} search {new[0]['search_s']:.0f}s: " + " ".join(
                        f"{r['algorithm']}={r['value']:.1f}({r['agreement']:.3f}"
                        f"{'*' if r['top'] else ''})" for r in new), flush=True)  # fmt: skip
    report(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
