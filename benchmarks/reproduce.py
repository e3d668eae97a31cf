"""Time the reproduction: ``lstdmu reproduce all`` and each figure alone, from scratch.

    python -m benchmarks.reproduce [--runs 100] [--jobs 2] [--figures fig1 fig3 ...] [--skip-all]

Each measurement runs in a fresh temporary folder (nothing resumed) and prints its wall
time; figures that share runs (1 and 5, 2 and 3) are timed alone, so their sum exceeds
``all``. Target (issue 3): ``all`` at 100 runs under 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5")


def time_reproduce(figures: list[str], runs: int, jobs: int) -> tuple[float, int]:
    """Wall time of one ``lstdmu reproduce`` in a new process and folder, and its task count."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "lstdmu.cli",
            *figures,
            "--runs",
            str(runs),
            "--jobs",
            str(jobs),
            "--out",
            out,
            "--no-progress",
        ]
        cmd.insert(3, "reproduce")
        start = time.perf_counter()
        subprocess.run(
            cmd, check=True, env={**os.environ, "MPLBACKEND": "Agg"}, stdout=subprocess.DEVNULL
        )
        wall = time.perf_counter() - start
        n_tasks = sum(len(files) for _, _, files in os.walk(os.path.join(out, "runs")))
    return wall, n_tasks


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--figures", nargs="*", default=list(FIGURES))
    ap.add_argument("--skip-all", action="store_true", help="time the figures alone only")
    args = ap.parse_args(argv)
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} cores; runs={args.runs} jobs={args.jobs}"
    )
    print(f"{'what':<10} {'tasks':>6} {'wall s':>8} {'s/task':>8}")
    rows = [(f, [f]) for f in args.figures]
    if not args.skip_all:
        rows.append(("all", ["all"]))
    results = {}
    for name, figs in rows:
        wall, n = time_reproduce(figs, args.runs, args.jobs)
        results[name] = wall
        print(f"{name:<10} {n:>6} {wall:>8.1f} {wall / max(n, 1):>8.3f}", flush=True)
    if "all" in results:
        alone = sum(v for k, v in results.items() if k != "all")
        print(
            f"all / sum of figures alone: {results['all'] / alone:.2f}; "
            f"target all < 600 s: {'met' if results['all'] < 600 else 'NOT met'}"
        )


if __name__ == "__main__":
    main()
