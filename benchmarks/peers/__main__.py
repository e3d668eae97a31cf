"""``python -m benchmarks.peers {build,export,run,lstdmu,table} ...`` (see the package)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from . import build as build_mod

HERE = Path(__file__).resolve().parent
DATA = build_mod.ROOT / "out" / "peers" / "data"
PEER_METHODS = ("imitation-bc", "d3rlpy-bc", "d3rlpy-cql")


class _Parser(argparse.ArgumentParser):
    """One ``error:`` line and exit code 2 for a user's mistake (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _tasks(text: str) -> list[str] | str:
    from .export import CONTROL_TASKS

    names = list(CONTROL_TASKS) if text == "all" else [t.strip() for t in text.split(",")]
    unknown = [n for n in names if n not in CONTROL_TASKS]
    if unknown or not names:
        return f"--tasks: expected names among {', '.join(CONTROL_TASKS)}, got {','.join(unknown)}"
    return names


def _counts(text: str | None) -> dict[str, tuple[int, ...]] | str:
    """``acrobot=5,cartpole=1/5/10`` -> per task the expert-episode counts."""
    out: dict[str, tuple[int, ...]] = {}
    for part in filter(None, (text or "").split(",")):
        task, _, vals = part.partition("=")
        try:
            counts = tuple(int(v) for v in vals.split("/"))
        except ValueError:
            counts = ()
        if not counts or min(counts) < 1:
            return f"--episodes: expected TASK=N/N/..., positive counts, got {part!r}"
        out[task.strip()] = counts
    return out


def _files(data: Path, tasks: list[str], counts: dict[str, tuple[int, ...]]) -> list[Path]:
    """The exported files of ``tasks`` in ``data`` (``counts``: only those expert-episode
    counts of a task), the largest expert batches first (CQL runs there: the longest)."""
    out = []
    for f in data.glob("*.npz") if data.is_dir() else []:
        task, _, rest = f.stem.partition("-seed")
        n = rest.partition("-expert")[2]
        if task in tasks and n.isdigit() and int(n) in counts.get(task, (int(n),)):
            out.append((-int(n), f.name, f))
    return [f for *_, f in sorted(out)]


def _seed_of(path: Path) -> int:
    return int(path.stem.partition("-seed")[2].partition("-")[0])


def _seed_list(text: str | None) -> set[int] | None | str:
    """``"5-9"`` or ``"0,3"`` -> the seeds (None: all)."""
    if text is None:
        return None
    out: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            out |= set(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        return f"--only-seeds: expected seeds like 5-9 or 0,3, got {text!r}"
    return out


def _writable(path: Path) -> str | None:
    parent = path.parent if path.parent != Path("") else Path(".")
    if path.is_dir():
        return f"expected a file path, got the directory {path}"
    if not parent.is_dir():
        return f"expected an existing directory for {path}, got none at {parent}"
    if not os.access(parent, os.W_OK):
        return f"expected a writable directory for {path}, got {parent} read-only"
    return None


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="python -m benchmarks.peers", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    b = sub.add_parser("build", help="the peers' venv (imitation, d3rlpy)")
    b.add_argument("--venv", type=Path, default=build_mod.DEFAULT_VENV)
    b.add_argument("--torch", default=build_mod.TORCH,
                   help=f"torch's requirement, installed first (default {build_mod.TORCH}: "
                        "a CPU build; a plain 'torch' pulls a CUDA build)")  # fmt: skip
    b.add_argument("--lock", type=Path, default=build_mod.DEFAULT_LOCK)
    e = sub.add_parser("export", help="the control batches as npz files")
    e.add_argument("--tasks", default="all")
    e.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1 (default 5)")
    e.add_argument("--episodes", default=None,
                   help="expert-episode counts per task, e.g. acrobot=5 (default: the "
                        "quality benchmark's, 1/5/10)")  # fmt: skip
    e.add_argument("--out", type=Path, default=DATA)
    r = sub.add_parser("run", help="train and evaluate the peers (in their venv)")
    r.add_argument("--data", type=Path, default=DATA)
    r.add_argument("--out", type=Path, default=build_mod.ROOT / "out" / "peers" / "peers.csv")
    r.add_argument("--venv", type=Path, default=build_mod.DEFAULT_VENV)
    r.add_argument("--methods", default=",".join(PEER_METHODS))
    r.add_argument("--tasks", default="all")
    r.add_argument(
        "--episodes",
        default=None,
        help="only these expert-episode counts of a task, e.g. acrobot=5",
    )
    r.add_argument("--bc-steps", type=int, default=None, help="gradient steps of both BCs")
    r.add_argument("--cql-steps", type=int, default=None, help="gradient steps of CQL")
    r.add_argument(
        "--cql-episodes",
        default=None,
        help="CQL on the batches of these expert-episode counts (default 10; 'all')",
    )
    r.add_argument("--jobs", type=int, default=1, help="files trained at once (processes)")
    m = sub.add_parser("lstdmu", help="lstdmu's BC and default method on the exported files")
    m.add_argument("--data", type=Path, default=DATA)
    m.add_argument("--tasks", default="all")
    m.add_argument(
        "--episodes",
        default=None,
        help="only these expert-episode counts of a task, e.g. acrobot=5",
    )
    m.add_argument("--out", type=Path, default=build_mod.ROOT / "out" / "peers" / "lstdmu.csv")
    for x in (r, m):
        x.add_argument("--only-seeds", default=None,
                       help="only these seeds' files, e.g. 5-9 or 0,3 (default: all)")  # fmt: skip
    t = sub.add_parser("table", help="the comparison table (markdown) of the CSVs")
    t.add_argument("csv", type=Path, nargs="+")
    t.add_argument("--only-seeds", default=None, help="only these seeds' rows, e.g. 0-3")
    args = p.parse_args(argv)

    if args.command == "build":
        if (why := _writable(args.lock)) is not None:
            return _fail(f"--lock: {why}")
        return build_mod.build(args.venv, args.torch, args.lock)
    if args.command == "table":
        from .table import comparison

        missing = [str(c) for c in args.csv if not c.is_file()]
        if missing:
            return _fail(f"expected CSV files, got no file at {', '.join(missing)}")
        seeds = _seed_list(args.only_seeds)
        if isinstance(seeds, str):
            return _fail(seeds)
        print(comparison(args.csv, seeds))
        return 0
    tasks = _tasks(args.tasks)
    if isinstance(tasks, str):
        return _fail(tasks)
    if args.command == "export":
        counts = _counts(args.episodes)
        if isinstance(counts, str):
            return _fail(counts)
        if args.seeds < 1:
            return _fail(f"--seeds: expected >= 1, got {args.seeds}")
        if bad := [k for k in counts if k not in tasks]:
            return _fail(f"--episodes: expected tasks among {', '.join(tasks)}, got {bad}")
        if args.out.exists() and not args.out.is_dir():
            return _fail(f"--out: expected a directory, got the file {args.out}")
        from .export import export

        paths = export(tasks, args.seeds, args.out, counts)
        print(f"wrote {len(paths)} files to {args.out}")
        return 0
    counts = _counts(args.episodes)
    if isinstance(counts, str):
        return _fail(counts)
    seeds = _seed_list(args.only_seeds)
    if isinstance(seeds, str):
        return _fail(seeds)
    files = [f for f in _files(args.data, tasks, counts)
             if seeds is None or _seed_of(f) in seeds]  # fmt: skip
    if not files:
        return _fail(f"--data: expected exported .npz files of {','.join(tasks)} in {args.data} "
                     "(python -m benchmarks.peers export), got none")  # fmt: skip
    if (why := _writable(args.out)) is not None:
        return _fail(f"--out: {why}")
    if args.command == "lstdmu":
        from benchmarks.quality.report import write_csv

        from .export import lstdmu_rows

        rows = []
        for i, f in enumerate(files):
            rows += lstdmu_rows(f)
            print(f"[{i + 1}/{len(files)}] {f.name}", file=sys.stderr)
        write_csv(rows, args.out)
        print(f"wrote {args.out} ({len(rows)} rows)")
        return 0
    methods = [x.strip() for x in args.methods.split(",")]
    if bad := [x for x in methods if x not in PEER_METHODS]:
        return _fail(f"--methods: expected names among {', '.join(PEER_METHODS)}, got {bad}")
    numbers = {"--jobs": args.jobs, "--bc-steps": args.bc_steps, "--cql-steps": args.cql_steps}
    if bad := {k: v for k, v in numbers.items() if v is not None and v < 1}:
        return _fail(f"expected {', '.join(bad)} >= 1, got {bad}")
    py = build_mod.venv_python(args.venv)
    if not py.is_file():
        return _fail(f"--venv: expected the peers' venv at {args.venv} (python -m "
                     "benchmarks.peers build), got none")  # fmt: skip
    cmd = [str(py), str(HERE / "peer_run.py"), "--out", str(args.out), "--methods",
           ",".join(methods), "--jobs", str(args.jobs), *map(str, files)]  # fmt: skip
    if args.bc_steps is not None:
        cmd += ["--bc-steps", str(args.bc_steps)]
    if args.cql_steps is not None:
        cmd += ["--cql-steps", str(args.cql_steps)]
    if args.cql_episodes is not None:
        cmd += ["--cql-episodes", args.cql_episodes]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    log = args.out.with_suffix(".log")
    with open(log, "w") as fh:  # the peers' own logging (d3rlpy's per epoch) goes there
        code = subprocess.run(cmd, env=env, stdout=fh).returncode
    print(f"the peers' output in {log}")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
