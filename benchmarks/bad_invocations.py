"""Bad invocations of every ``lstdmu`` command, each in a child process, counted by outcome.

``python -m benchmarks.bad_invocations [--only TEXT] [--timeout 120] [--list]``

Every case is a user's mistake (a wrong value, a missing or damaged file, an output
that cannot be written, the file size limit, a callable that is no feature map, ...).
Each runs as ``lstdmu ARGS`` (the console entry point) in a child process, in a
scratch folder of small files written first, and is counted as

- ``clean``: exit code 2, no traceback, and one ``error:`` line (lstdmu's own), or
  Click's usage box (an unknown option, a value of the wrong type: also exit 2);
- ``traceback``: the output holds ``Traceback`` (target 0);
- ``bad exit``: no traceback, but an exit code other than 2 (target 0);
- ``hang``: no answer within the timeout (target 0).

The cases of issue 16 are marked with its item number. ``--only`` keeps the cases
whose command line contains TEXT.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

GRID = "lstdmu/GridWorld-v0"
PEND = "lstdmu/InvertedPendulum-v0"
CODE = "import sys; from lstdmu.cli import main; sys.argv[0] = 'lstdmu'; main()"
COMMANDS = ("collect", "info", "convert", "clean", "evaluate", "reproduce", "report", "learn")
NESTED = "[" * 100_000 + "]" * 100_000
NESTED_ARG = "[" * 60_000 + "]" * 60_000  # one argument holds at most 128 KiB


@dataclass(frozen=True)
class Case:
    args: tuple[str, ...]
    fsize: int | None = None  # RLIMIT_FSIZE in bytes (ulimit -f)
    item: str = ""  # the issue 16 item it checks
    env: dict[str, str] = field(default_factory=dict)

    @property
    def command(self) -> str:
        return self.args[0] if self.args and self.args[0] in COMMANDS else "(none)"

    def __str__(self) -> str:
        limit = f"ulimit -f {self.fsize}B; " if self.fsize else ""
        args = (a if len(a) < 60 else f"{a[:20]}...({len(a)} characters)" for a in self.args)
        return limit + "lstdmu " + " ".join(args)


def _c(*args: object, **kw: object) -> Case:
    return Case(tuple(str(a) for a in args), **kw)  # type: ignore[arg-type]


def cases() -> list[Case]:
    """The bad invocations, run in the scratch folder that :func:`write_files` fills."""
    d, ok = "collect", ("--episodes", 2)
    out: list[Case] = [
        # ---------------------------------------------------------------- collect
        _c(d, "nosuchmod:Env-v0", "--out", "a.npz", item="9"),
        _c(d, "NoSuchEnv-v0", "--out", "a.npz"),
        _c(d, "os:system", "--out", "a.npz"),
        _c(d, GRID, *ok, "--out", "/proc/x.npz", item="9"),
        _c(d, GRID, *ok, "--out", "minari:bad id", item="9"),
        _c(d, GRID, *ok, "--out", "minari:grid/there-v0"),
        _c(d, GRID, "--transitions", 3000, "--out", "f.parquet", fsize=2048, item="9"),
        _c(d, GRID, "--transitions", 3000, "--out", "f.npz", fsize=2048, item="9"),
        _c(d, GRID, *ok, "--out", "a.txt"),
        _c(d, GRID, *ok, "--out", "folder"),
        _c(d, GRID, *ok, "--out", "grid.npz/x.npz"),
        _c(d, GRID, "--episodes", 0, "--out", "a.npz"),
        _c(d, GRID, "--episodes", -3, "--out", "a.npz"),
        _c(d, GRID, "--transitions", 0, "--out", "a.npz"),
        _c(d, GRID, "--episodes", 2, "--transitions", 5, "--out", "a.npz"),
        _c(d, GRID, *ok, "--num-envs", 0, "--out", "a.npz"),
        _c(d, GRID, *ok, "--max-episode-steps", 0, "--out", "a.npz"),
        _c(d, GRID, *ok, "--reset-options", "{bad", "--out", "a.npz"),
        _c(d, GRID, *ok, "--reset-options", "[1, 2]", "--out", "a.npz"),
        _c(d, GRID, *ok, "--reset-options", NESTED_ARG, "--out", "a.npz", item="4"),
        _c(d, GRID, *ok, "--reset-options", "{}", "--num-envs", 2, "--out", "a.npz"),
        _c(d, GRID, *ok, "--seed", -1, "--out", "a.npz"),
        _c(d, GRID, *ok, "--policy", "nosuch.json", "--out", "a.npz"),
        _c(d, GRID, *ok, "--policy", "garbage.json", "--out", "a.npz"),
        _c(d, GRID, *ok, "--policy", "nested.json", "--out", "a.npz"),
        _c(d, GRID, *ok, "--policy", "folder", "--out", "a.npz"),
        _c(d, "CartPole-v1", *ok, "--policy", "grid_policy.json", "--out", "a.npz"),
        _c(d, "Pendulum-v1", *ok, "--out", "a.npz"),
        _c(d, GRID, *ok, "--vectorization", "bogus", "--out", "a.npz"),
        _c(d, GRID, "--episodes", "many", "--out", "a.npz"),
        _c(d, GRID, *ok),
        # ------------------------------------------------------------------- info
        _c("info", "nosuch.npz"),
        _c("info", "folder"),
        _c("info", "garbage.npz"),
        _c("info", "empty.npz"),
        _c("info", "truncated.npz"),
        _c("info", "garbage.parquet"),
        _c("info", "text.txt"),
        _c("info", "grid_policy.json"),
        _c("info", "minari:nosuch-v0"),
        _c("info", "minari:bad id"),
        _c("info", "grid.npz", "--n-states", 0),
        _c("info", "grid.npz", "--n-states", -1),
        _c("info", "grid.npz", "--chunk-size", 0),
        _c("info", "grid.npz", "--n-states", "x"),
        _c("info"),
        # ---------------------------------------------------------------- convert
        _c("convert", "nosuch.npz", "o.parquet"),
        _c("convert", "grid.npz", "o.txt"),
        _c("convert", "grid.npz", "/proc/x.parquet", item="9"),
        _c("convert", "grid.npz", "minari:bad id", item="9"),
        _c("convert", "garbage.npz", "o.npz"),
        _c("convert", "truncated.npz", "o.parquet"),
        _c("convert", "grid.npz", "folder"),
        _c("convert", "big.npz", "o.parquet", fsize=2048, item="9"),
        _c("convert", "big.npz", "o.npz", fsize=2048, item="9"),
        _c("convert", "grid.npz", "o.npz", "--chunk-size", 0),
        _c("convert", "grid.npz"),
        # ------------------------------------------------------------------ clean
        _c("clean", "nosuch"),
        _c("clean", "grid.npz"),
        _c("clean"),
        # --------------------------------------------------------------- evaluate
        _c("evaluate", "random", "NoSuchEnv-v0"),
        _c("evaluate", "random", "nosuchmod:Env-v0"),
        _c("evaluate", "random", "Pendulum-v1"),
        _c("evaluate", "nosuch.json", GRID),
        _c("evaluate", "garbage.json", GRID),
        _c("evaluate", "nested.json", GRID),
        _c("evaluate", "grid.npz", GRID),
        _c("evaluate", "grid_policy.json", "CartPole-v1"),
        _c("evaluate", "random", GRID, "--episodes", 0),
        _c("evaluate", "random", GRID, "--episodes", 1_000_000_000_000, item="9"),
        _c("evaluate", "random", GRID, "--seed", -1),
        _c("evaluate", "random", GRID, "--num-envs", 0),
        _c("evaluate", "random", GRID, "--max-steps", 0),
        _c("evaluate", "random", GRID, "--gamma", 2),
        _c("evaluate", "random", GRID, "--gamma", "nan"),
        _c("evaluate", "random", GRID, "--out", "r.txt"),
        _c("evaluate", "random", GRID, "--out", "/proc/r.json", item="9"),
        _c("evaluate", "random", GRID, "--out", "folder"),
        _c("evaluate", "random", GRID, "--figure", "f.jpg"),
        _c("evaluate", "random", GRID, "--figure", "/proc/f.png"),
        _c("evaluate", "random", GRID, "--compare", "nosuch.json"),
        _c("evaluate", "random", GRID, "--vectorization", "bogus"),
        _c("evaluate", "random"),
        # -------------------------------------------------------------- reproduce
        _c("reproduce", "nosuchfig"),
        _c("reproduce", "fig1", "--runs", 0),
        _c("reproduce", "fig1", "--jobs", 0),
        _c("reproduce", "fig1", "--seed", -1),
        _c("reproduce", "fig1", "--scheduler", " "),
        _c("reproduce", "fig1", "--runs", 1, "--scheduler", "tcp://127.0.0.1:1", "--out", "r0"),
        _c("reproduce", "fig1", "--out", "grid.npz"),
        _c("reproduce", "fig1", "--out", "/proc/r"),
        _c("reproduce", "fig1", "--runs", "many"),
        _c("reproduce"),
        # ----------------------------------------------------------------- report
        _c("report", "nosuch"),
        _c("report", "grid.npz"),
        _c("report", "folder"),
        _c("report", "rep_random_csv", item="9"),
        _c("report", "rep_nul_csv"),
        _c("report", "rep_huge_field"),
        _c("report", "rep_ragged"),
        _c("report", "rep_columns"),
        _c("report", "rep_config_garbage"),
        _c("report", "rep_config_nested", item="4"),
        _c("report", "rep_config_list"),
        _c("report", "/proc"),
        _c("report"),
        # ------------------------------------------------------------------ learn
        _c("learn", "nosuch.npz"),
        _c("learn", "garbage.npz", "--out", "l"),
        _c("learn", "grid.npz", "--other", "nosuch.npz", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "os:system", "--out", "l", item="9"),
        _c("learn", "pendulum.npz", "--features", "numpy:zeros", "--out", "l", item="9"),
        _c("learn", "grid.npz", "--features", "os:system", "--out", "l", item="9"),
        _c("learn", "pendulum.npz", "--features", "nosuchmod:f", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "os:nosuch", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "os:sep", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "rbf:0", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "rbf:x", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "rbf:3:1,2", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "rbf:2:nan,0,0,1", "--out", "l", item="10"),
        _c("learn", "pendulum.npz", "--features", "tabular", "--out", "l"),
        _c("learn", "pendulum.npz", "--features", "fourier:-1", "--out", "l"),
        _c("learn", "grid.npz", "--features", "rbf:3", "--out", "l"),
        _c("learn", "grid.npz", "--features", "bogus", "--out", "l"),
        _c("learn", "grid.npz", "--gamma", 1, "--out", "l"),
        _c("learn", "grid.npz", "--gamma", -0.1, "--out", "l"),
        _c("learn", "grid.npz", "--algorithm", "bogus", "--out", "l"),
        _c("learn", "grid.npz", "--estimator", "bogus", "--out", "l"),
        _c("learn", "grid.npz", "--select", "bogus", "--out", "l"),
        _c("learn", "grid.npz", "--algorithm", "scirl", "--select", "first", "--out", "l"),
        _c("learn", "grid.npz", "--env", "nosuchmod:Env-v0", "--out", "l"),
        _c("learn", "grid.npz", "--env", "NoSuchEnv-v0", "--out", "l"),
        _c("learn", "grid.npz", "--env", "Pendulum-v1", "--out", "l"),
        _c("learn", "grid.npz", "--env", "CartPole-v1", "--out", "l"),
        _c("learn", "grid.npz", "--n-actions", 1, "--out", "l"),
        _c("learn", "grid.npz", "--out", "grid.npz"),
        _c("learn", "grid.npz", "--out", "/proc/l"),
        _c("learn", "grid.npz", "--out", "ckpt_garbage"),
        _c("learn", "grid.npz", "--out", "ckpt_nested", item="4"),
        _c("learn", "grid.npz", "--out", "big_out", "--no-progress", fsize=2048, item="10"),
        _c("learn", "minari:bad id"),
        _c("learn", "grid.npz", "--max-iter", "x"),
        _c("learn"),
        # ------------------------------------------------------------------ other
        _c("nosuchcommand"),
        _c("--bogus"),
        _c("collect", "--bogus"),
    ]
    return out


def write_files(folder: Path) -> None:
    """The small files the cases read: datasets, policies, damaged files, report folders."""
    import numpy as np

    import lstdmu
    from lstdmu import io as lio
    from lstdmu.policies import TabularPolicy
    from lstdmu.policies.serialize import save_policy

    rng = np.random.default_rng(0)
    grid = lstdmu.collect(GRID, "random", n_episodes=5, seed=0)
    lio.save(grid, folder / "grid.npz")
    lio.save(lstdmu.collect(GRID, "random", n_transitions=3000, seed=1), folder / "big.npz")
    lio.save(lstdmu.collect(PEND, "random", n_transitions=60, seed=0), folder / "pendulum.npz")
    save_policy(TabularPolicy(np.zeros(25, dtype=np.int64), 4), folder / "grid_policy")
    (folder / "folder").mkdir()
    (folder / "garbage.npz").write_bytes(rng.bytes(2000))
    (folder / "empty.npz").write_bytes(b"")
    raw = (folder / "grid.npz").read_bytes()
    (folder / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (folder / "garbage.parquet").write_bytes(b"PAR1" + rng.bytes(2000) + b"PAR1")
    (folder / "text.txt").write_text("not a dataset\n")
    (folder / "garbage.json").write_bytes(rng.bytes(500))
    (folder / "nested.json").write_text(NESTED)
    reports = {
        "rep_random_csv": (rng.bytes(3000), b"{}"),
        "rep_nul_csv": (b"figure,variant\x00,x\nfig1,\x00a,1\n", b"{}"),
        "rep_huge_field": (b'figure,x\n"' + b"a" * 300_000 + b'",1\n', b"{}"),
        "rep_ragged": (b"figure,variant,x,metric,value\nfig1,a,1\n", b"{}"),
        "rep_columns": (b"a,b\n1,2\n", b"{}"),
        "rep_config_garbage": (b"figure,variant,x,metric,value\n", rng.bytes(300)),
        "rep_config_nested": (b"figure,variant,x,metric,value\n", NESTED.encode()),
        "rep_config_list": (b"figure,variant,x,metric,value\n", b"[1, 2]"),
    }
    for name, (table, config) in reports.items():
        (folder / name).mkdir()
        (folder / name / "results.csv").write_bytes(table)
        (folder / name / "config.json").write_bytes(config)
    for name, text in (("ckpt_garbage", "{not json"), ("ckpt_nested", NESTED)):
        (folder / name).mkdir()
        (folder / name / "checkpoint.json").write_text(text)
    minari = folder / "minari" / "grid" / "there-v0"
    minari.mkdir(parents=True)
    (folder / "minari" / "note.json").write_text(json.dumps({"what": "MINARI_DATASETS_PATH"}))


@dataclass
class Outcome:
    case: Case
    kind: str  # clean, traceback, bad exit, hang
    code: int | None
    seconds: float
    last: str  # the last line of the output


def _limit(fsize: int | None):
    if fsize is None:
        return None

    def set_limit() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return set_limit


def run_case(case: Case, folder: Path, timeout: float = 120.0) -> Outcome:
    """Run one case as ``lstdmu ARGS`` in ``folder``; classify what it printed."""
    import lstdmu

    src = Path(lstdmu.__file__).resolve().parents[1]
    path = os.pathsep.join(p for p in (str(src), os.environ.get("PYTHONPATH", "")) if p)
    env = os.environ | {
        "PYTHONPATH": path,
        "CI": "1",
        "MPLBACKEND": "Agg",
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "MINARI_DATASETS_PATH": str(folder / "minari"),
        "COLUMNS": "100",
        **case.env,
    }
    start = time.perf_counter()
    try:
        res = subprocess.run(
            [sys.executable, "-c", CODE, *case.args],
            cwd=folder,
            env=env,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=timeout,
            preexec_fn=_limit(case.fsize),
        )
    except subprocess.TimeoutExpired as exc:
        out = (exc.stdout or b"") + (exc.stderr or b"")
        text = out.decode(errors="replace") if isinstance(out, bytes) else out
        return Outcome(case, "hang", None, time.perf_counter() - start, _last(text))
    seconds = time.perf_counter() - start
    text = res.stdout + res.stderr
    if "Traceback" in text:
        kind = "traceback"
    elif res.returncode != 2:
        kind = "bad exit"
    else:
        kind = "clean"
    return Outcome(case, kind, res.returncode, seconds, _last(text))


def _last(text: str) -> str:
    errors = [line for line in text.splitlines() if line.startswith("error:")]
    lines = errors or [line for line in text.splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def run_all(selected: list[Case], timeout: float, say=print) -> list[Outcome]:
    with tempfile.TemporaryDirectory(prefix="lstdmu-bad-") as tmp:
        folder = Path(tmp)
        write_files(folder)
        outcomes = []
        for n, case in enumerate(selected, 1):
            o = run_case(case, folder, timeout)
            outcomes.append(o)
            say(f"[{n}/{len(selected)}] {o.kind:9s} {o.code!s:>4} {o.seconds:5.1f}s  {case}")
            for leftover in ("a.npz", "o.npz", "o.parquet", "f.npz", "f.parquet"):
                with contextlib.suppress(FileNotFoundError):
                    (folder / leftover).unlink()
        return outcomes


def summary(outcomes: list[Outcome]) -> str:
    kinds = ("clean", "traceback", "bad exit", "hang")
    by_command: dict[str, Counter] = {}
    for o in outcomes:
        by_command.setdefault(o.case.command, Counter())[o.kind] += 1
    lines = [f"{'command':12s} " + " ".join(f"{k:>9s}" for k in kinds) + f" {'total':>6s}"]
    total = Counter()
    for command, counts in by_command.items():
        total.update(counts)
        row = " ".join(f"{counts[k]:9d}" for k in kinds)
        lines.append(f"{command:12s} {row} {sum(counts.values()):6d}")
    row = " ".join(f"{total[k]:9d}" for k in kinds)
    lines.append(f"{'all':12s} {row} {sum(total.values()):6d}")
    bad = [o for o in outcomes if o.kind != "clean"]
    if bad:
        lines.append("not clean:")
        for o in bad:
            item = f" (issue 16 item {o.case.item})" if o.case.item else ""
            lines.append(f"  {o.kind}{item}: {o.case}\n      {o.last}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="keep the cases whose command has TEXT")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per case")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    args = parser.parse_args(argv)
    selected = [c for c in cases() if args.only in str(c)]
    if args.list:
        print("\n".join(str(c) for c in selected))
        return 0
    start = time.perf_counter()
    outcomes = run_all(selected, args.timeout)
    print(summary(outcomes))
    print(f"{len(outcomes)} cases in {time.perf_counter() - start:.0f} s")
    return 0 if all(o.kind == "clean" for o in outcomes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
