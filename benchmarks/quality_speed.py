"""The quality benchmark's job time, before and after, with the same numbers (issue 19).

    python -m benchmarks.quality_speed --before OLD [--tasks cartpole,acrobot] [--seed 0]
                                       [--rounds 1] [--profile DIR]

Runs one job of ``python -m benchmarks.quality`` (a task and a seed, as ``_job`` runs
it: BLAS single-threaded, warnings off) in a fresh process per side, the sides in turn:
*before* with the tree ``OLD`` (a checkout or ``git archive`` holding ``src/`` and
``benchmarks/``), *after* with this one. Prints each job's wall and CPU seconds, the
load average, and whether every row of ``results.csv`` the job makes is the same on
both sides (``fit_seconds`` rows aside: they are the time); the rows that differ are
listed. ``--profile DIR``: the after side under cProfile, its stats in ``DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

CHILD = """
import json, os, sys, time, warnings
from threadpoolctl import threadpool_limits
from benchmarks.quality import TASKS
name, seed, out, prof = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
task = TASKS[name]
t0, c0 = time.perf_counter(), time.process_time()
with threadpool_limits(1), warnings.catch_warnings():
    warnings.simplefilter("ignore")
    if prof:
        import cProfile
        pr = cProfile.Profile()
        rows = pr.runcall(task.run, task.settings, seed)
        pr.dump_stats(prof)
    else:
        rows = task.run(task.settings, seed)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
with open(out, "w") as fh:
    json.dump({"wall": wall, "cpu": cpu, "rows": rows}, fh, default=float)
"""


def run_side(root: Path, task: str, seed: int, prof: str = "") -> dict:
    env = dict(os.environ, PYTHONPATH=f"{root / 'src'}:{root}", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        load = os.getloadavg()[0]
        subprocess.run([sys.executable, "-c", CHILD, task, str(seed), str(out), prof],
                       env=env, cwd=root, check=True)  # fmt: skip
        res = json.loads(out.read_text())
    res["load"] = (load, os.getloadavg()[0])
    return res


def _key(row: dict) -> tuple:
    return (row["task"], row["setting"], row["method"], row["seed"], row["metric"])


def compare(before: list[dict], after: list[dict]) -> list[str]:
    """The rows (``fit_seconds`` aside) whose values or notes differ, or that one side lacks."""
    a = {_key(r): r for r in before if r["metric"] != "fit_seconds"}
    b = {_key(r): r for r in after if r["metric"] != "fit_seconds"}
    out = [f"only before: {k}" for k in a.keys() - b.keys()]
    out += [f"only after: {k}" for k in b.keys() - a.keys()]
    for k in a.keys() & b.keys():
        va, vb = a[k]["value"], b[k]["value"]
        same = va == vb or (va != va and vb != vb)  # NaN (a failed method) on both sides
        if not same or a[k]["note"] != b[k]["note"]:
            out.append(f"{k}: {va!r} -> {vb!r}")
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="tree with src/ and benchmarks/")
    ap.add_argument("--tasks", default="cartpole,acrobot")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--profile", type=Path, default=None, help="cProfile the after side here")
    args = ap.parse_args(argv)
    for name in ("src", "benchmarks"):
        if not (args.before / name).is_dir():
            print(f"error: --before: expected a tree with {name}/, got {args.before}",
                  file=sys.stderr)  # fmt: skip
            return 2
    for task in args.tasks.split(","):
        for r in range(args.rounds):
            sides = ("before", "after") if r % 2 == 0 else ("after", "before")
            res = {}
            for side in sides:
                prof = ""
                if side == "after" and args.profile is not None:
                    args.profile.mkdir(parents=True, exist_ok=True)
                    prof = str(args.profile / f"{task}-{args.seed}.prof")
                root = args.before.resolve() if side == "before" else HERE
                res[side] = run_side(root, task, args.seed, prof)
                x = res[side]
                print(f"{task} seed {args.seed} {side}: wall {x['wall']:.1f} s, CPU "
                      f"{x['cpu']:.1f} s, load {x['load'][0]:.1f} -> {x['load'][1]:.1f}",
                      flush=True)  # fmt: skip
            diff = compare(res["before"]["rows"], res["after"]["rows"])
            n = sum(1 for row in res["after"]["rows"] if row["metric"] != "fit_seconds")
            print(f"{task} seed {args.seed} round {r}: after / before wall "
                  f"{res['after']['wall'] / res['before']['wall']:.2f}, CPU "
                  f"{res['after']['cpu'] / res['before']['cpu']:.2f}; {n} rows, "
                  + ("every value the same" if not diff else f"{len(diff)} differ:"),
                  flush=True)  # fmt: skip
            for line in diff:
                print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
