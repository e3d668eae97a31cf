"""``python -m benchmarks.quality [--seeds 10] [--tasks all] [--out docs/quality] [--jobs 2]``.

Runs every task of ``benchmarks.quality.TASKS`` for seeds ``0 .. N-1`` (one job per
task and seed, in parallel with joblib; BLAS single-threaded in every job, which on
2 cores is several times faster than threads fighting), shows progress with rich,
and writes ``results.csv``, ``report.md`` and ``quality.png`` into ``--out``.
``--seeds 3`` for a quick look; ``--quick`` uses each task's smallest settings;
``--tasks a,b --merge`` re-runs those tasks and keeps ``--out``'s rows of the others
(one ``results.csv`` and one report for all: e.g. the transfer tasks alone,
``--tasks transfer-pendulum-reversed,transfer-grid --merge``). ``--peers FILE`` adds the
rows of ``python -m benchmarks.peers run`` (other libraries' methods, ``peer:...``) to
the report's tables and its peers section, not to ``results.csv``: e.g.
``--report-only --peers out/peers/peers.csv``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

CUTS = (
    "CartPole: a 3^4 Gaussian grid (82 features per action) instead of the example's 4^4 "
    "(257): LSPI's cost per solve falls from 0.5 s to 0.075 s; MC variant 10 rollouts of "
    "30 steps; 10 evaluation episodes per policy on every Gymnasium task.",
    "Acrobot: 10 random episodes (5000 transitions) and a 3^4 grid over the angles and "
    "velocities; no MC variant (500-step episodes).",
    "MWAL: 10 iterations (20 on the GridWorld) instead of 100, each an LSPI solve.",
    "Pendulum: the paper's loop of 2 policies after pi^(0); MC variant 300 rollouts of 60 steps.",
)


def _job(name: str, seed: int, quick: bool) -> tuple[str, int, list[dict[str, Any]], float]:
    import warnings

    from threadpoolctl import threadpool_limits

    from benchmarks.quality import TASKS

    task = TASKS[name]
    settings = task.settings.quick() if quick else task.settings
    t0 = time.perf_counter()
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = task.run(settings, seed)
    return name, seed, rows, time.perf_counter() - t0


def _write(
    rows: list[dict[str, Any]], run: dict[str, Any], out: Path,
    peers: list[dict[str, Any]] | None = None,
) -> Path:  # fmt: skip
    from benchmarks.quality import TASKS

    from . import report

    rows = rows + (peers or [])
    tasks = {n: TASKS[n] for n in run["tasks"]}
    report.figures(report.Table(rows), tasks, out)
    return report.write_report(rows, tasks, out, seeds=run["seeds"], seconds=run["seconds"],
                               command=run["command"], cuts=CUTS,
                               timing=run["timing"])  # fmt: skip


def _report_only(out: Path, peers: list[dict[str, Any]] | None = None) -> int:
    from . import report

    for f in ("results.csv", "run.json"):
        if not (out / f).is_file():
            print(f"error: --report-only: expected {out / f} from an earlier run, got none",
                  file=sys.stderr)  # fmt: skip
            return 2
    run = json.loads((out / "run.json").read_text())
    path = _write(report.read_csv(out / "results.csv"), run, out, peers)
    print(f"wrote {path}")
    return 0


def _previous(out: Path, seeds: int) -> tuple[list[dict[str, Any]], dict[str, Any]] | str:
    """``--out``'s earlier rows and run (for ``--merge``), or what is wrong with them."""
    from . import report

    if not ((out / "results.csv").is_file() and (out / "run.json").is_file()):
        return (f"expected {out / 'results.csv'} and {out / 'run.json'} from an earlier run, "
                "got none")  # fmt: skip
    run = json.loads((out / "run.json").read_text())
    if run.get("seeds") != seeds:
        return f"expected --seeds {run.get('seeds')} as the earlier run's, got {seeds}"
    return report.read_csv(out / "results.csv"), run


def main(argv: list[str] | None = None) -> int:
    from benchmarks.quality import TASKS

    p = argparse.ArgumentParser(prog="python -m benchmarks.quality", description=__doc__)
    p.add_argument("--seeds", type=int, default=10, help="seeds 0 .. N-1 (default 10)")
    p.add_argument("--tasks", default="all", help=f"comma-separated, of {', '.join(TASKS)}")
    p.add_argument("--out", type=Path, default=Path("docs/quality"))
    p.add_argument("--jobs", type=int, default=2, help="parallel jobs (default 2)")
    p.add_argument("--quick", action="store_true", help="each task's smallest settings")
    p.add_argument("--merge", action="store_true",
                   help="keep --out's results.csv rows (and run.json timing) of the tasks not "
                        "run now: re-run some tasks without losing the others' rows")  # fmt: skip
    p.add_argument("--report-only", action="store_true",
                   help="rewrite report.md and the figure from --out's results.csv and "
                        "run.json (no run)")  # fmt: skip
    p.add_argument("--peers", type=Path, default=None,
                   help="a CSV of python -m benchmarks.peers run: the peers' rows in the "
                        "report (not in results.csv)")  # fmt: skip
    args = p.parse_args(argv)
    names = list(TASKS) if args.tasks == "all" else [t.strip() for t in args.tasks.split(",")]
    unknown = [n for n in names if n not in TASKS]
    if unknown or args.seeds < 1 or args.jobs < 1:
        print(f"error: expected tasks among {', '.join(TASKS)}, seeds >= 1 and jobs >= 1; got "
              f"{unknown or ''} seeds={args.seeds} jobs={args.jobs}", file=sys.stderr)  # fmt: skip
        return 2
    peers = None
    if args.peers is not None:
        from . import report as _report

        peers = _report.read_peers(args.peers)
        if isinstance(peers, str):
            print(f"error: --peers: {peers}", file=sys.stderr)
            return 2
    args.out.mkdir(parents=True, exist_ok=True)
    previous = _previous(args.out, args.seeds) if args.merge and not args.report_only else None
    if isinstance(previous, str):
        print(f"error: --merge: {previous}", file=sys.stderr)
        return 2
    if args.report_only:
        return _report_only(args.out, peers)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from joblib import Parallel, delayed
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from . import report

    # the longest tasks first, so that the two workers finish together
    order = {"cartpole": 0, "mountaincar": 1, "acrobot": 2, "transfer-cartpole": 3,
             "transfer-mountaincar": 4, "transfer-mountaincar-reversed": 4, "pendulum": 5,
             "transfer-pendulum": 6, "transfer-pendulum-reversed": 6}  # fmt: skip
    jobs = sorted(((n, s) for n in names for s in range(args.seeds)),
                  key=lambda j: (order.get(j[0], 9), j[1]))  # fmt: skip
    console = Console(stderr=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    timing: dict[str, float] = {}
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console) as bar:  # fmt: skip
        overall = bar.add_task("quality benchmark", total=len(jobs))
        run = Parallel(n_jobs=args.jobs, return_as="generator_unordered")
        for name, seed, out, sec in run(delayed(_job)(n, s, args.quick) for n, s in jobs):
            rows += out
            timing[name] = timing.get(name, 0.0) + sec
            bar.update(overall, advance=1, description=f"{name} seed {seed} ({sec:.0f} s)")
    seconds = time.perf_counter() - t0
    cmd = "python -m benchmarks.quality" + "".join(
        f" {a}" for a in (argv if argv is not None else sys.argv[1:])
    )
    if previous is not None:
        old_rows, old_run = previous
        rows += [r for r in old_rows if r["task"] not in names]
        timing = {**{k: v for k, v in old_run.get("timing", {}).items() if k not in names},
                  **timing}  # fmt: skip
        names = [n for n in TASKS if n in names or n in old_run.get("tasks", [])]
        cmd = f"{old_run['command']}; then {cmd}"
        seconds += float(old_run.get("seconds", 0.0))
    rows.sort(key=lambda r: (names.index(r["task"]), r["seed"]))  # stable: settings in order
    report.write_csv(rows, args.out / "results.csv")
    run = {"command": cmd, "seeds": args.seeds, "seconds": seconds, "timing": timing,
           "tasks": names}  # fmt: skip
    (args.out / "run.json").write_text(json.dumps(run, indent=1, sort_keys=True) + "\n")
    path = _write(rows, run, args.out, peers)
    console.print(f"wrote {path}, {args.out / 'results.csv'} ({len(rows)} rows) in {seconds:.0f} s")
    for name, sec in sorted(timing.items(), key=lambda kv: -kv[1]):
        console.print(f"  {name}: {sec:.0f} s of job time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
