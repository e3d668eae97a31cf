"""Check that the code reproduces a committed reproduction table, value for value.

    python -m benchmarks.check_reproduction [--all] [--sample 12] [--jobs 2] [--exact]
                                            [--reference docs/reproduction]

The reference folder holds ``results.parquet`` and ``config.json`` (seed and configs)
of a ``lstdmu reproduce`` run. The tasks are rebuilt from that config exactly as
``reproduce`` builds them: every run's seed derives from the base seed and its own
(variant, x, run), and a pendulum task is a fixed group of ``runs_per_task`` runs whose
evaluation seed derives from the group, never from how many runs were requested. So a
subset of the tasks gives the same values as in the full table.

``--sample N`` (default 12) runs N tasks spread evenly over the task list (every
experiment and variant, small and large x) plus Fig. 4's run; ``--all`` runs every task
and also compares the whole table: the same rows in the same order.

Each value is compared with its key, seed and type; a float within :data:`TOLERANCE`
of the reference (NaN with NaN), every other value exactly. The table was computed on
one machine, and another CPU runs other BLAS kernels, which round differently: a
cross-machine check cannot be bit for bit (the sizes measured are at :data:`TOLERANCE`).
``--exact`` compares bit for bit (``float.hex``) instead, and for ``--all`` also the
Parquet file that ``write_table`` writes byte for byte: what holds on the machine that
wrote the table. Exit code 0: no differences; 1: the differences are listed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "reproduction"
KEY = ("figure", "variant", "x", "run", "metric")


@dataclass(frozen=True)
class Tolerance:
    """Two floats agree when ``|a - b| <= max(rel * max(|a|, |b|), abs)`` (``math.isclose``)."""

    rel: float
    abs: float

    def close(self, a: float, b: float) -> bool:
        return math.isclose(a, b, rel_tol=self.rel, abs_tol=self.abs)


#: How far a value rerun on another machine may be from the committed table (the one
#: place it is set). Measured: on one AMD EPYC (AVX-512, OpenBLAS 0.3.31, default kernel
#: SkylakeX, which reproduces the table bit for bit) with every other kernel family of it
#: (``OPENBLAS_CORETYPE`` = Haswell, also chosen for Zen; Sandybridge; Nehalem; Prescott,
#: which runs Katmai), 41 tasks (1268 values, both experiments and variants, small and
#: large x) each: 0 differences beyond the tolerance, 126-160 values not bit for bit, the
#: largest relative difference 3.7e-14 and, for values that are 0 up to rounding
#: (``mixture_true_error``, ``estimated_error`` near 1e-15), the largest absolute one
#: 7.7e-15; with Haswell, 101 tasks (3230 values): 319 not bit for bit, at most 1.0e-14
#: relative, 4.4e-15 absolute. No discrete value (an iteration index, a balancing-step
#: count) changed; one that did (a near-tie resolved otherwise) would be listed as a
#: difference, not hidden by the tolerance.
#: ``rel`` is 27,000 times and ``abs`` 1,300 times the largest seen; any change the
#: code could make by mistake is far larger.
TOLERANCE = Tolerance(rel=1e-9, abs=1e-11)


@dataclass
class Outcome:
    """What a check compared, what differed, and by how much the agreeing values moved."""

    n_tasks: int
    n_rows: int
    differences: list[str] = field(default_factory=list)
    parquet_identical: bool | None = None  # compared only for a full check
    wall_s: float = 0.0
    exact: bool = False  # compared bit for bit
    n_inexact: int = 0  # floats within the tolerance but not bit for bit
    max_rel: float = 0.0  # largest |value - reference| / |reference| of those the rel decides
    max_abs: float = 0.0  # largest |value - reference| of those (near 0) the abs decides
    used: float = 0.0  # the largest difference as a share of what the tolerance allows
    worst: str = ""  # where that one is

    @property
    def ok(self) -> bool:
        return not self.differences and not (self.exact and self.parquet_identical is False)


def _bits(v: Any) -> Any:
    """A value in a form where equal means bit for bit (floats by their hex, NaN too)."""
    if type(v) is float:
        return ("float", "nan" if math.isnan(v) else v.hex())
    return (type(v).__name__, v)


def _agree(a: Any, b: Any, tolerance: Tolerance | None) -> bool:
    if tolerance is None or type(a) is not float or type(b) is not float:
        return _bits(a) == _bits(b)
    if math.isnan(a) or math.isnan(b) or math.isinf(a) or math.isinf(b):
        return _bits(a) == _bits(b)
    return tolerance.close(a, b)


def load_reference(folder: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    import pyarrow.parquet as pq

    rows = pq.read_table(folder / "results.parquet").to_pylist()
    meta = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    return rows, meta


def reference_tasks(meta: dict[str, Any]) -> list[Any]:
    """The tasks of the reference run, rebuilt from its config.json."""
    from lstdmu.experiments import registered
    from lstdmu.experiments.reproduce import build_tasks

    configs = {
        name: exp.config_type.from_dict(meta[name])
        for name, exp in registered().items()
        if isinstance(meta.get(name), dict)
    }
    return build_tasks(meta["figures"], seed=int(meta["seed"]), configs=configs)


def select(tasks: Sequence[Any], sample: int) -> list[Any]:
    """``sample`` tasks spread evenly over the list, plus every Fig. 4 task (one run)."""
    n = len(tasks)
    picks = {round(i * (n - 1) / max(sample - 1, 1)) for i in range(min(sample, n))}
    picks |= {i for i, t in enumerate(tasks) if "fig4" in t.key}
    return [tasks[i] for i in sorted(picks)]


def compare(
    rows: list[dict[str, Any]],
    reference: list[dict[str, Any]],
    tolerance: Tolerance | None = TOLERANCE,
    outcome: Outcome | None = None,
) -> list[str]:
    """Differences between produced rows and the reference rows of the same key.

    Floats agree within ``tolerance``, or bit for bit when it is None (NaN with NaN and
    an infinity with itself either way); every other value exactly, with its type.
    ``outcome``, when given, counts the floats that agree but not bit for bit and keeps
    the largest of their differences.
    """
    index: dict[tuple, dict[str, Any]] = {}
    for r in reference:
        index[tuple(r[k] for k in KEY)] = r
    out = []
    for r in rows:
        key = tuple(r[k] for k in KEY)
        named = dict(zip(KEY, key, strict=True))
        ref = index.get(key)
        if ref is None:
            out.append(f"{named}: not in the reference table")
            continue
        for col in sorted(set(r) | set(ref)):
            a, b = r.get(col), ref.get(col)
            if not _agree(a, b, tolerance):
                out.append(f"{named}: {col} {a!r} (reference {b!r})")
            elif outcome is not None and _bits(a) != _bits(b):
                outcome.n_inexact += 1
                diff, scale = abs(a - b), max(abs(a), abs(b))
                if TOLERANCE.rel * scale >= TOLERANCE.abs:
                    outcome.max_rel = max(outcome.max_rel, diff / scale)
                else:
                    outcome.max_abs = max(outcome.max_abs, diff)
                used = diff / max(TOLERANCE.rel * scale, TOLERANCE.abs)
                if used > outcome.used:
                    outcome.used, outcome.worst = used, f"{named}: {col} {a!r} (reference {b!r})"
    return out


def check(
    reference: Path = REFERENCE,
    *,
    sample: int | None = 12,
    keys: Sequence[str] | None = None,
    jobs: int = 1,
    progress: bool = False,
    exact: bool = False,
) -> Outcome:
    """Rerun the reference's tasks (``sample`` of them, the named ``keys``, or all when
    ``sample`` is None) through :func:`lstdmu.experiments.sweep.run_sweep` and compare, within
    :data:`TOLERANCE` or (``exact``) bit for bit."""
    from lstdmu.experiments.base import ROW_COLUMNS
    from lstdmu.experiments.sweep import run_sweep, write_table

    start = time.perf_counter()
    ref_rows, meta = load_reference(Path(reference))
    tasks = reference_tasks(meta)
    if keys:
        wanted = set(keys)
        chosen = [t for t in tasks if t.key in wanted]
        unknown = wanted - {t.key for t in chosen}
        if unknown:
            raise SystemExit(f"error: --key: no such task: {sorted(unknown)}")
    else:
        chosen = tasks if sample is None else select(tasks, sample)
    figures = set(meta["figures"])
    with tempfile.TemporaryDirectory() as tmp:
        rows = run_sweep(
            chosen, tmp, jobs=jobs, progress=progress, columns=ROW_COLUMNS, notify=print
        )
        rows = [r for r in rows if r["figure"] in figures]
        outcome = Outcome(n_tasks=len(chosen), n_rows=len(rows), exact=exact)
        outcome.differences = compare(rows, ref_rows, None if exact else TOLERANCE, outcome)
        if sample is None and not keys:
            if len(rows) != len(ref_rows):
                outcome.differences.append(
                    f"table: {len(rows)} rows, reference {len(ref_rows)} rows"
                )
            elif [_key(r) for r in rows] != [_key(r) for r in ref_rows]:
                outcome.differences.append("table: the same rows but not in the same order")
            write_table(rows, Path(tmp, "results.csv"), Path(tmp, "results.parquet"))
            outcome.parquet_identical = (
                Path(tmp, "results.parquet").read_bytes()
                == Path(reference, "results.parquet").read_bytes()
            )
    outcome.wall_s = time.perf_counter() - start
    return outcome


def _key(r: dict[str, Any]) -> tuple:
    return tuple(r[k] for k in KEY)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reference", type=Path, default=REFERENCE, help="folder of the reference")
    ap.add_argument("--all", action="store_true", help="every task, and the whole table")
    ap.add_argument("--sample", type=int, default=12, help="tasks to run (default 12)")
    ap.add_argument("--key", action="append", help="a task key to run (repeatable)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument(
        "--exact", action="store_true", help="bit for bit (on the machine that wrote the table)"
    )
    args = ap.parse_args(argv)
    out = check(
        args.reference,
        sample=None if args.all else args.sample,
        keys=args.key,
        jobs=args.jobs,
        progress=sys.stderr.isatty(),
        exact=args.exact,
    )
    how = "bit for bit" if out.exact else f"within rel {TOLERANCE.rel:g}, abs {TOLERANCE.abs:g}"
    print(
        f"{out.n_tasks} tasks, {out.n_rows} rows compared {how} with "
        f"{args.reference}/results.parquet in {out.wall_s:.0f} s: "
        f"{len(out.differences)} differences"
    )
    if not out.exact:
        print(
            f"values within the tolerance but not bit for bit: {out.n_inexact}; largest "
            f"relative difference {out.max_rel:.3g}, largest absolute one (values near 0) "
            f"{out.max_abs:.3g}; at most {out.used:.2g} of the tolerance used"
        )
        if out.worst:
            print(f"  the closest to the tolerance: {out.worst}")
    if out.parquet_identical is not None:
        same = "identical" if out.parquet_identical else "different"
        print(f"results.parquet byte for byte: {same}")
    for d in out.differences[:50]:
        print("  " + d)
    if len(out.differences) > 50:
        print(f"  ... and {len(out.differences) - 50} more")
    return 0 if out.ok else 1


if __name__ == "__main__":
    sys.exit(main())
