"""``python -m benchmarks.cloning_advice [--tasks cartpole,acrobot,mountaincar] [--seeds 10]
[--out benchmarks/cloning_advice_results.csv]``: the threshold of ``learn``'s cloning advice.

On the batches of ``benchmarks/AUTO21.md`` (``benchmarks.auto.control_cases``, the same
data seeds), per case: the ``default`` fit of that benchmark, then
:func:`lstdmu.irl.tuning.cloning_check` on it (behaviour cloning's held-out agreement
against the default policy's in-sample agreement; folds seeded 0 as ``learn``'s). The
returns of ``default`` and ``auto21`` (what taking ``try --auto`` gives) are read from
``benchmarks/auto21_results.csv`` (not re-evaluated), so each row says, for a margin,
whether the advice would have been printed and what taking it gained.
"""

from __future__ import annotations

import argparse
import csv
import time
import warnings
from pathlib import Path

import numpy as np

AUTO21 = Path(__file__).with_name("auto21_results.csv")


def returns() -> dict[tuple[str, int, str], float]:
    with AUTO21.open() as f:
        return {(r["case"], int(r["seed"]), r["method"]): float(r["value"])
                for r in csv.DictReader(f)}  # fmt: skip


MARGINS = (0.0, 0.02, 0.05, 0.1, 0.15)


def report(path: Path, margins: tuple[float, ...] = MARGINS) -> str:
    """Per task and size and per candidate margin: the cases advised (of the seeds), the
    mean gain of taking ``--auto`` there and the mean gain where not advised; then the
    margin's range and mean per case."""
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if not r["failed"]]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    head = "| case | seeds | margin min / mean / max | " + " | ".join(
        f"> {m:g}: advised, gain there / elsewhere" for m in margins) + " |"  # fmt: skip
    lines = [head, "|" + "---|" * (3 + len(margins))]

    def mean(xs: list[float]) -> str:
        return f"{np.mean(xs):+.1f}" if xs else "-"

    for case in cases:
        mine = [r for r in rows if r["case"] == case]
        marg = np.array([float(r["margin"]) for r in mine])
        cells = []
        for m in margins:
            on = [float(r["gain"]) for r in mine if float(r["margin"]) > m]
            off = [float(r["gain"]) for r in mine if float(r["margin"]) <= m]
            cells.append(f"{len(on)}, {mean(on)} / {mean(off)}")
        lines.append(f"| {case} | {len(mine)} | {marg.min():.3f} / {marg.mean():.3f} / "
                     f"{marg.max():.3f} | " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from benchmarks.auto import control_cases
    from lstdmu.features import StateAction
    from lstdmu.irl import ApprenticeshipLearner, BatchProblem
    from lstdmu.irl.tuning import cloning_check

    p = argparse.ArgumentParser(prog="python -m benchmarks.cloning_advice")
    p.add_argument("--tasks", default="cartpole,acrobot,mountaincar")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/cloning_advice_results.csv"))
    p.add_argument("--report", action="store_true", help="only print the table of --out")
    args = p.parse_args(argv)
    if args.report:
        print(report(args.out))
        return 0
    known = returns()
    fields = ["case", "seed", "policy_agreement", "bc_agreement", "margin", "failed",
              "check_s", "default", "auto21", "gain"]  # fmt: skip
    new = not args.out.exists()
    with args.out.open("a", newline="") as f:
        out = csv.DictWriter(f, fieldnames=fields)
        if new:
            out.writeheader()
        for task in args.tasks.split(","):
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                for c in control_cases(task, seed, (1, 5, 10)):
                    problem = BatchProblem(
                        expert=c["d_e"], data=c["data"], phi=c["phi"],
                        psi_sa=StateAction(c["phi"], c["n_actions"]), gamma=c["gamma"],
                        ridge=c["ridge"], lspi_eps=c["lspi_eps"],
                        lspi_max_iter=c["lspi_max_iter"],
                    )  # fmt: skip
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        default = ApprenticeshipLearner.from_problem(
                            problem, eps=c["irl_eps"], max_iter=c["irl_max_iter"],
                            record_picks=False,
                        ).fit(c["d_e"])  # fmt: skip
                        t0 = time.perf_counter()
                        check = cloning_check(c["d_e"], c["other"], c["phi"], c["n_actions"],
                                              default.policy_, rng=np.random.default_rng(0))
                        seconds = time.perf_counter() - t0  # fmt: skip
                    d = known.get((c["case"], seed, "default"), float("nan"))
                    a = known.get((c["case"], seed, "auto21"), float("nan"))
                    row = dict(case=c["case"], seed=seed,
                               policy_agreement=round(check["policy_agreement"], 4),
                               bc_agreement=round(check["bc_agreement"], 4),
                               margin=round(check["margin"], 4), failed=check["failed"] or "",
                               check_s=round(seconds, 2), default=d, auto21=a,
                               gain=round(a - d, 1))  # fmt: skip
                    out.writerow(row)
                    f.flush()
                    print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
