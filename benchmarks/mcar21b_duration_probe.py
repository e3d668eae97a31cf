"""``python -m benchmarks.mcar21b_duration_probe``: a value-based pick on MountainCar
(``benchmarks/MCAR21B.md``, section 4c).

In each 10-iteration loop (averager and LSTD-mu, the default settings of
:mod:`benchmarks.mcar21b`) pick the policy of smallest averager-estimated ``mu`` of
``rbf:7``'s constant feature: the discounted steps to the goal, ``-V`` under the batch's
-1 per step. Writes ``benchmarks/mcar21b_duration.csv`` (seeds 0-9, 1 and 5 episodes).
"""

from __future__ import annotations

import csv
import time
import warnings
from pathlib import Path

import numpy as np

from benchmarks import mcar21b
from benchmarks.auto import control_cases


def main(out: Path = Path("benchmarks/mcar21b_duration.csv")) -> None:
    from lstdmu.irl import AveragerEstimator, resolve_estimator

    warnings.simplefilter("ignore")
    with out.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=mcar21b.FIELDS)
        writer.writeheader()
        for seed in range(10):
            for c in control_cases("mountaincar", seed, (1, 5)):
                t0 = time.perf_counter()
                p = mcar21b.problem_for(c)
                ret = mcar21b.Returns(c["evaluate"])
                avg = AveragerEstimator(p.phi, gamma=p.gamma, data=p.data, n_actions=3,
                                        solver="lu")  # fmt: skip
                avg = resolve_estimator(avg, c["d_e"])
                expert = float(avg.expert(c["d_e"])[0])
                pool = []
                for est in ("averager", "lstd"):
                    recs = mcar21b.fit_loop(p, est, c, 10).result_.records[1:]
                    dur = [float(avg.policy(r.policy)[0]) for r in recs]  # bias feature first
                    j = int(np.argmin(dur))
                    note = f"iter {j + 1} dur={dur[j]:.1f} expert={expert:.1f}"
                    writer.writerow(dict(case=c["case"], seed=seed, method=f"{est}:duration",
                                         value=ret(recs[j].policy), note=note))  # fmt: skip
                    pool += [(d, r.policy, f"{est} {i + 1}") for i, (d, r) in
                             enumerate(zip(dur, recs, strict=True))]  # fmt: skip
                _, policy, name = min(pool, key=lambda x: x[0])
                writer.writerow(dict(case=c["case"], seed=seed, method="both:duration",
                                     value=ret(policy), note=name))  # fmt: skip
                fh.flush()
                print(c["case"], seed, f"{time.perf_counter() - t0:.0f}s", flush=True)


if __name__ == "__main__":
    main()
